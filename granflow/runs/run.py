"""The runner: build the solver of a scene, attach the hooks, run it, always record the outcome.

:func:`run` is ``granflow.run``. It builds the solver named by ``engine.solver`` through the
registry, opens the run store (:class:`~granflow.runs.writer.StoreWriter`, which takes the
store's lock: a store another live process writes is refused) when ``out`` is given, adds a
progress bar for runs longer than about two seconds, calls ``solver.run(scene, hooks)`` and
then ``finish(status, message)`` on every hook: ``complete``, ``interrupted`` on Ctrl-C
(re-raised), ``failed`` with the message on any other exception (re-raised; a ``SystemExit``
raised inside the solver, a plugin calling ``sys.exit``, becomes a
:class:`~granflow.errors.SolverError`: a run never ends as a clean exit it did not make). A
writer that lost its store (another writer took it) makes the run fail with its
:class:`~granflow.runs.store.StoreError`. The wall time of the solver itself, without the time
its hooks took, is stored as the ``solver_seconds`` attribute.

A resume takes the store's lock first, then checks the store
(:func:`~granflow.runs.store.resume_point`, :func:`~granflow.runs.store.check_intact`: not
complete, a readable checkpoint, the scene unedited, every committed array readable) before
the solver starts.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from granflow import registry
from granflow.errors import GranflowError, SolverError
from granflow.hooks import Hook, Hooks, MemoryHook
from granflow.runs.progress import ProgressHook
from granflow.runs.store import Run, check_intact, open_run, resume_point
from granflow.runs.writer import StoreWriter


class _TimedHooks(Hooks):
    """Hooks called in order, with the wall time spent inside them summed in ``seconds``."""

    def __init__(self, hooks: Iterable[Hook] = ()):
        super().__init__(hooks)
        self.seconds = 0.0

    def _call(self, method: str, *args) -> None:
        t0 = time.perf_counter()
        try:
            for h in self.hooks:
                getattr(h, method)(*args)
        finally:
            self.seconds += time.perf_counter() - t0

    def start(self, info):
        self._call("start", info)

    def record(self, rec):
        self._call("record", rec)

    def profile(self, prof):
        self._call("profile", prof)

    def checkpoint(self, state):
        self._call("checkpoint", state)

    def tick(self):
        t0 = time.perf_counter()
        try:
            for h in self.hooks:
                tick = getattr(h, "tick", None)
                if tick is not None:
                    tick()
        finally:
            self.seconds += time.perf_counter() - t0

    def snapshot(self, strain, data, meta):
        t0 = time.perf_counter()
        try:
            for h in self.hooks:
                snap = getattr(h, "snapshot", None)
                if snap is not None:
                    snap(strain, data, meta)
        finally:
            self.seconds += time.perf_counter() - t0

    def keep_state(self, strain, state):
        t0 = time.perf_counter()
        try:
            for h in self.hooks:
                keep = getattr(h, "keep_state", None)
                if keep is not None:
                    keep(strain, state)
        finally:
            self.seconds += time.perf_counter() - t0

    def progress(self, phase, done, total):
        self._optional("progress", phase, done, total)

    def preshear(self, rec):
        self._optional("preshear", rec)

    def _optional(self, method: str, *args) -> None:
        """A hook method that hooks written before it may not have."""
        t0 = time.perf_counter()
        try:
            for h in self.hooks:
                fn = getattr(h, method, None)
                if fn is not None:
                    fn(*args)
        finally:
            self.seconds += time.perf_counter() - t0

    def __iter__(self):  # a solver may treat its hooks as a sequence
        return iter([self])

    def __len__(self):
        return 1


def _solver_options(solver, options: dict[str, Any]) -> dict[str, Any]:
    """The options (``resume``, ``quick`` ...) to pass to ``solver.run``: those set; a clear
    error when the solver does not honour one of them (:meth:`granflow.Solver.accepts`)."""
    given = {k: v for k, v in options.items() if v not in (None, False)}
    name = getattr(solver, "name", "") or type(solver).__name__
    for key in given:
        if not solver.accepts(key):
            flag = "--" + key.replace("_", "-")
            raise GranflowError(f"solver {name!r} does not support {key} ({flag})")
    return given


def run(
    scene=None,
    out=None,
    *,
    hooks: Sequence[Hook] = (),
    progress: bool = True,
    solver=None,
    overwrite: bool = False,
    resume: bool = False,
    quick: bool = False,
    **options: Any,
) -> Run:
    """Run a scene and return the run.

    Parameters
    ----------
    scene : Scene, str or Path
        A loaded scene, or what :func:`granflow.load_scene` takes (a TOML file or a built-in
        name). With ``resume=True`` it may be None: the store's own scene is used.
    out : str or Path, optional
        The run store to write (``*.zarr``). Without it the run is kept in memory.
    hooks : sequence of Hook
        More hooks, called after the store writer and the progress bar.
    progress : bool
        Show a progress bar (only for runs longer than about 2 s).
    solver : Solver, optional
        A solver instance to use instead of the one ``engine.solver`` names.
    overwrite : bool
        Replace an existing store at ``out`` (otherwise an existing store is an error).
    resume : bool
        Continue the run stored at ``out`` from its last checkpoint; the solver gets the
        checkpoint as ``resume=<dict>`` (a solver that cannot resume is a clear error). For a
        store with realisations the dict also holds ``members`` and ``member_status``, dicts
        by member index of each stored member's checkpoint (None if it has none) and status
        (a member not in them never started); the member writers from
        :func:`~granflow.hooks.member_hooks` then resume their members.
    quick : bool
        Passed to the solver as ``quick=True`` (a reduced size, for tests and demos).
    **options
        Further keyword options passed to ``solver.run``.

    Returns
    -------
    Run
        The store read back (:func:`granflow.open_run`) or, without ``out``, the run in memory.
    """
    from granflow.scene import Scene, load_scene

    checkpoint = None
    writer = memory = None
    if resume:
        if out is None:
            raise GranflowError("resume needs the run store to continue (-o/--resume OUT.zarr)")
        # the lock first: a live writer is named, and nobody else starts while this checks
        writer = StoreWriter(Path(out), resume=True)
    try:
        stored = None
        if resume:
            stored, checkpoint = resume_point(out)
            if scene is None:
                scene = load_scene(stored.scene, source_name=str(out))
        if scene is None:
            raise GranflowError("no scene given")
        if not isinstance(scene, Scene):
            scene = load_scene(scene)
        if solver is None:
            solver = registry.get("solver", scene.engine.solver)()
        opts = _solver_options(solver, {"resume": checkpoint, "quick": quick, **options})
        if stored is not None:
            check_intact(stored)
    except BaseException:
        if writer is not None:
            writer.close()
        raise

    all_hooks: list[Hook] = []
    if out is not None:
        if writer is None:
            writer = StoreWriter(Path(out), overwrite=overwrite)
        all_hooks.append(writer)
    else:
        memory = MemoryHook()
        all_hooks.append(memory)
    if progress:
        # the closure is a continuum law: a particle run is labelled by its solver alone
        desc = scene.engine.solver + (f", {scene.closure.name}" if scene.layer is not None else "")
        all_hooks.append(ProgressHook(scene.protocol.strain, delay=2.0, desc=desc))
    all_hooks.extend(hooks)
    timed = _TimedHooks(all_hooks)

    t0 = time.perf_counter()
    status, message = "complete", ""
    try:
        solver.run(scene, timed, **opts)
    except KeyboardInterrupt as exc:
        status = "interrupted"
        message = f"interrupted: {exc}" if str(exc) else "interrupted by the user (Ctrl-C)"
        raise
    except SystemExit as exc:
        # a plugin's sys.exit inside the solver is a failure of the run, not a clean exit
        status = "failed"
        message = (
            f"the solver {scene.engine.solver!r} raised SystemExit({exc.code!r}) inside "
            "solver.run (a plugin calling sys.exit?): the run did not finish"
        )
        raise SolverError(message) from exc
    except GranflowError as exc:
        status, message = "failed", str(exc)
        raise
    except BaseException as exc:
        status, message = "failed", f"{type(exc).__name__}: {exc}"
        raise
    finally:
        wall = time.perf_counter() - t0
        extra = {
            "solver_seconds": max(wall - timed.seconds, 0.0),
            "run_seconds": wall,
            "hook_seconds": timed.seconds,
        }
        if writer is not None:
            writer.extra_attrs.update(extra)
        timed.finish(status, message)
    if writer is not None:
        if writer.error is not None:  # the store was taken from it, or no final status
            raise writer.error
        return open_run(out)
    info = memory.info
    attrs = {
        "schema": "granflow-run/1",
        "solver": info.solver if info else scene.engine.solver,
        "scene": info.scene if info else scene.to_dict(),
        "status": status,
        "message": message,
        **extra,
    }
    series = memory.series
    if "J_ext" in series:
        from granflow.units import external_pressure

        series["P_ext"] = external_pressure(attrs["scene"], series["J_ext"])
    profiles = {}
    if memory.profiles:
        import numpy as np

        n = max(p.y_over_a.size for p in memory.profiles)

        def pad(a):
            row = np.full(n, np.nan)
            row[: np.size(a)] = np.ravel(a)
            return row

        profiles = {"strain": np.array([p.strain for p in memory.profiles])}
        for field in ("y_over_a", "phi", "Pp_over_Pext"):
            profiles[field] = np.vstack([pad(getattr(p, field)) for p in memory.profiles])
    return Run(attrs, series, profiles)
