"""granflow: transient flows of dense granular suspensions.

Public API: :func:`load_scene`, :func:`run`, :func:`open_run`, :func:`sweep`,
:func:`open_sweep`, and the base classes
:class:`SteadyRheology`, :class:`Closure`, :class:`Drag`, :class:`Wall`, :class:`Solver`.

The public names are imported on first use (module ``__getattr__``): ``import granflow``
imports no numpy, pint, zarr, numba or matplotlib, so the ``granflow`` command pays only for
what it runs (``benchmarks/startup.py``).

Run as the ``granflow`` command, Ctrl-C while granflow is still importing exits at once with
status 130 and one line, not a traceback; the CLI's :func:`granflow.cli.main` then takes
Ctrl-C over (see :func:`_interrupted_while_importing`).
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

from typing import TYPE_CHECKING  # noqa: E402

from granflow.errors import GranflowError, SceneError, SolverError  # noqa: E402

if TYPE_CHECKING:  # the lazy names below, for type checkers and IDEs
    from granflow import units as units
    from granflow.laws import Closure, Drag, Law, SteadyRheology, Wall
    from granflow.runs.run import run
    from granflow.runs.store import Run, open_run
    from granflow.runs.sweep import open_sweep, sweep
    from granflow.scene import Scene, load_scene
    from granflow.solvers import Solver

    __version__: str

#: the public names imported on first use (``import granflow`` itself imports no numpy,
#: pint, zarr, numba or matplotlib: the ``granflow`` command pays only for what it runs)
_LAZY = {
    "units": ("granflow.units", None),
    "Closure": ("granflow.laws", "Closure"),
    "Drag": ("granflow.laws", "Drag"),
    "Law": ("granflow.laws", "Law"),
    "SteadyRheology": ("granflow.laws", "SteadyRheology"),
    "Wall": ("granflow.laws", "Wall"),
    "run": ("granflow.runs.run", "run"),
    "Run": ("granflow.runs.store", "Run"),
    "open_run": ("granflow.runs.store", "open_run"),
    "sweep": ("granflow.runs.sweep", "sweep"),
    "open_sweep": ("granflow.runs.sweep", "open_sweep"),
    "Scene": ("granflow.scene", "Scene"),
    "load_scene": ("granflow.scene", "load_scene"),
    "Solver": ("granflow.solvers", "Solver"),
}


def __getattr__(name: str):
    """The lazy public names (:data:`_LAZY`) and ``__version__``, imported on first use and
    then kept as ordinary module attributes."""
    if name == "__version__":
        from granflow.registry import own_version

        #: the version of the distribution that installed this package (another granflow
        #: metadata folder earlier on the path does not change it)
        value = own_version()
    elif name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = importlib.import_module(module)
        if attr is not None:
            value = getattr(value, attr)
    else:
        raise AttributeError(f"module 'granflow' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | {"__version__"})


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
    "open_sweep",
    "plot_runs",
    "run",
    "sweep",
]


def plot_runs(runs, out=None, **kwargs):
    """Figures of the paper's kinds from run stores: see :func:`granflow.plot.plot_runs`."""
    from granflow.plot import plot_runs as _plot_runs

    return _plot_runs(runs, out, **kwargs)
