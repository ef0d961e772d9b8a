"""granflow: transient flows of dense granular suspensions.

Public API: :func:`load_scene`, :func:`run`, :func:`open_run`, and the base classes
:class:`SteadyRheology`, :class:`Closure`, :class:`Drag`, :class:`Wall`, :class:`Solver`.

Run as the ``granflow`` command, Ctrl-C while granflow is still importing (numpy, pint, zarr:
most of a second) exits at once with status 130 and one line, not a traceback; the CLI's
:func:`granflow.cli.main` then takes Ctrl-C over (see :func:`_interrupted_while_importing`).
"""

import os as _os
import sys as _sys


def _started_as_command() -> bool:
    """Whether this process is the ``granflow`` console script (or ``python -m
    granflow.cli``), not a program importing granflow as a library."""
    main = _sys.modules.get("__main__")
    script = _os.path.basename(getattr(main, "__file__", None) or "")
    if script in ("granflow", "granflow.exe", "granflow-script.py"):
        return True
    argv = list(getattr(_sys, "orig_argv", ()))
    return any(a == "-m" and argv[i + 1 : i + 2] == ["granflow.cli"] for i, a in enumerate(argv))


def _interrupted_while_importing(signum, frame):  # pragma: no cover - exits the process
    """SIGINT handler of the command's start: nothing is open yet, so exit at once (130),
    with one line instead of a traceback from deep inside an import."""
    try:
        _sys.stderr.write("granflow: interrupted\n")
        _sys.stderr.flush()
    finally:
        _os._exit(130)


if _started_as_command():
    import signal as _signal

    try:
        _signal.signal(_signal.SIGINT, _interrupted_while_importing)
    except (ValueError, OSError):  # pragma: no cover - not the main thread
        pass

from granflow import units as units  # noqa: E402  (sets the pint application registry)
from granflow.errors import GranflowError, SceneError, SolverError  # noqa: E402
from granflow.laws import Closure, Drag, Law, SteadyRheology, Wall  # noqa: E402
from granflow.registry import own_version as _own_version  # noqa: E402
from granflow.runs.run import run  # noqa: E402
from granflow.runs.store import Run, open_run  # noqa: E402
from granflow.scene import Scene, load_scene  # noqa: E402
from granflow.solvers import Solver  # noqa: E402

#: the version of the distribution that installed this package (another granflow metadata
#: folder earlier on the path does not change it)
__version__ = _own_version()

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
