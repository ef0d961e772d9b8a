"""granflow: transient flows of dense granular suspensions.

Public API: :func:`load_scene`, :func:`run`, :func:`open_run`, and the base classes
:class:`SteadyRheology`, :class:`Closure`, :class:`Drag`, :class:`Wall`, :class:`Solver`.
"""

from importlib.metadata import PackageNotFoundError, version

from granflow import units as units  # sets the pint application registry
from granflow.errors import GranflowError, SceneError, SolverError
from granflow.laws import Closure, Drag, Law, SteadyRheology, Wall
from granflow.runs.run import run
from granflow.runs.store import Run, open_run
from granflow.scene import Scene, load_scene
from granflow.solvers import Solver

try:
    __version__ = version("granflow")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = [
    "Closure",
    "Drag",
    "GranflowError",
    "Law",
    "Run",
    "Scene",
    "SceneError",
    "Solver",
    "SolverError",
    "SteadyRheology",
    "Wall",
    "__version__",
    "load_scene",
    "open_run",
    "plot_runs",
    "run",
]


def plot_runs(runs, out=None, **kwargs):
    """Figures of the paper's kinds from run stores: see :func:`granflow.plot.plot_runs`."""
    from granflow.plot import plot_runs as _plot_runs

    return _plot_runs(runs, out, **kwargs)
