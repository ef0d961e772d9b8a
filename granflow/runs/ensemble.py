"""One ensemble path: realisations of a run and parameter sweeps, on local processes or a
dask.distributed cluster, resumable, with nothing lost.

A *member* is one run of one scene: realisation ``k`` (seed ``particles.seed + k``) of point
``i`` of a sweep, or realisation ``k`` of a single run with ``particles.realizations > 1``.
Members are tasks; an *executor* runs them and reports each one's outcome as it ends:

- ``inline``: one after the other in this process (``workers=1``);
- ``threads``: threads of this process (a run's realisations with ``engine.workers``: the
  particle kernels run without the GIL; :mod:`granflow.executors`);
- ``processes``: local worker processes started here (``workers=N``);
- ``dask``: an existing dask.distributed cluster (``client=``, ``granflow sweep
  --scheduler``); the last two are :mod:`granflow.runs.workers`.

The task of a member is :func:`granflow.runs.members.run_sweep_member`; the sweep store it
writes (layout, manifest, who writes what) is :mod:`granflow.runs.sweep_store`; the mean and
standard error over a point's members are :mod:`granflow.runs.statistics`.

The driver loop (:func:`granflow.executors.drive`) is the same for all: outcomes as members
end, a progress bar over members with an ETA, Ctrl-C (or SIGTERM) asks every running member to
stop at its next step-loop return (a member then ends ``interrupted`` with everything it
recorded and its last checkpoint), members not started do not start, and what finished is kept.

Transport (what a cluster needs):

- ``store`` (the default with a store, the common case on clusters): members write their
  own groups, so the store must be on a file system that the driver and every worker see at
  the same path (NFS, Lustre, GPFS, BeeGFS; checked on every worker before anything is
  submitted). Particle members checkpoint into their group (``engine.checkpoint_every``,
  ``engine.checkpoint_wall``) and a rerun continues from the last checkpoint bit-for-bit.
- ``client``: members run in memory and are sent back through dask to the driver, which
  writes them; no shared file system is needed, and a member rerun after its worker died
  starts from its beginning (no checkpoints leave the worker).

Resume: running the same sweep again (same scene, points and realisations, checked by
``sweep_digest``) runs only the members that are not ``complete`` (missing, failed,
interrupted, or left ``running`` by a dead writer; a particle member with a checkpoint
continues from it).
"""

from __future__ import annotations

import collections
import contextlib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granflow.errors import GranflowError
from granflow.executors import STOP_GRACE_SECONDS, Task, drive
from granflow.runs.members import run_sweep_member
from granflow.runs.store import (
    PROFILE_FIELDS,
    Run,
    _json,
    _now,
    scene_digest,
)
from granflow.runs.sweep_store import (
    RUN_SCHEMA,
    SCHEMA,
    Sweep,
    SweepStore,
    grid_axes,
    new_manifest,
    open_sweep,
)
from granflow.runs.workers import DaskExecutor, make_executor


def _check_points(points) -> list[dict[str, Any]]:
    if isinstance(points, Mapping) or isinstance(points, str):
        raise GranflowError(
            f"sweep points: expected a list of {{'section.key': value}} mappings (see "
            f"granflow.runs.sweep.product), got {type(points).__name__}"
        )
    pts = []
    for n, p in enumerate(points):
        if not isinstance(p, Mapping) or not all(isinstance(k, str) for k in p):
            raise GranflowError(
                f"sweep point {n}: expected a mapping of 'section.key' to values, got {p!r}"
            )
        pts.append(dict(p))
    if not pts:
        raise GranflowError("sweep points: expected at least one point, got none")
    return pts


def _sweep_digest(scene_dict, points, realizations, transport) -> str:
    del transport  # (a sweep may be resumed with the other transport)
    return scene_digest({"scene": scene_dict, "points": points, "realizations": realizations})


def _memory_run(payload: Mapping[str, Any], status: str, message: str) -> Run:
    """A member kept in memory (a sweep without a store), as :func:`granflow.run` keeps one."""
    info = payload["info"]
    rows = payload["rows"]
    series = {}
    if rows:
        keys = list(rows[0])
        series = {k: np.array([r.get(k, np.nan) for r in rows]) for k in keys}
    if "J_ext" in series and info is not None:
        from granflow.units import external_pressure

        series["P_ext"] = external_pressure(info.scene, series["J_ext"])
    profiles = {}
    profs = payload["profiles"]
    if profs:
        n = max(p.y_over_a.size for p in profs)

        def pad(a):
            row = np.full(n, np.nan)
            row[: np.size(a)] = np.ravel(a)
            return row

        profiles = {"strain": np.array([p.strain for p in profs])}
        for field in PROFILE_FIELDS:
            profiles[field] = np.vstack([pad(getattr(p, field)) for p in profs])
    attrs_ = {
        "schema": RUN_SCHEMA,
        "solver": info.solver if info is not None else "",
        "scene": info.scene if info is not None else {},
        "status": status,
        "message": message,
    }
    units = dict.fromkeys(series, "dimensionless")
    if info is not None:
        units.update(dict(info.extra_units))
    return Run(attrs_, series, profiles, units=units)


class _Progress:
    """A tqdm bar over members (rate and ETA), with the failures in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self.bar = None
        self.failed = 0
        if enabled and total:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=total, initial=initial, desc="sweep", unit="member", dynamic_ncols=True
            )

    def __call__(self, out: Mapping[str, Any]) -> None:
        if self.bar is None:
            return
        if out.get("status") == "failed":
            self.failed += 1
            self.bar.set_postfix(failed=self.failed, refresh=False)
        if out.get("status") in ("complete", "failed"):
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(
    base,
    points: Iterable[Mapping[str, Any]],
    out=None,
    *,
    client=None,
    workers: int | None = None,
    realizations: int | None = None,
    transport: str | None = None,
    progress: bool = True,
    derive: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
    overwrite: bool = False,
    solver=None,
    grace: float = STOP_GRACE_SECONDS,
) -> Sweep:
    """Run ``base`` once per point (and realisation) and return the :class:`Sweep`.

    Parameters
    ----------
    base : Scene, str or Path
        The scene every point starts from (a loaded scene, a TOML file or a built-in name).
    points : iterable of mappings
        ``{"section.key": value}`` per point (:func:`granflow.runs.sweep.product` makes a
        grid). A point whose overrides do not make a valid scene fails alone.
    out : path, optional
        The sweep store (``SWEEP.zarr``). An existing store of the same sweep is resumed:
        only members that are not complete run. Without it the sweep is kept in memory.
    client : dask.distributed.Client or str, optional
        Run on this dask cluster (a client, a scheduler address or a scheduler file).
    workers : int, optional
        Without ``client``: local worker processes (None: one per CPU; 1: in this process).
    realizations : int, optional
        Members per point (sets ``particles.realizations``; 1 for a continuum scene).
    transport : {"store", "client"}, optional
        ``store`` (default with ``out``): members write into the store themselves (a shared
        file system); ``client`` (default without ``out``): members come back through the
        executor and the driver writes them.
    derive : callable, optional
        ``derive(overrides) -> more overrides``, applied to each point before loading.
    overwrite : bool
        Replace an existing store (of this sweep or another) instead of resuming it.
    solver : Solver, optional
        A solver instance (picklable) to use instead of the one ``engine.solver`` names.
    grace : float
        After Ctrl-C, seconds to wait for the running members to stop.
    """
    from granflow.scene import Scene, load_scene

    scene = base if isinstance(base, Scene) else load_scene(base)
    if realizations is not None:
        if isinstance(realizations, bool) or not isinstance(realizations, int) or realizations < 1:
            raise GranflowError(
                f"--realizations: expected a number of realisations >= 1, got {realizations!r}"
            )
        if scene.particles is not None:
            scene = scene.with_overrides({"particles.realizations": realizations})
        elif realizations != 1:
            raise GranflowError(
                f"--realizations: expected 1 for a scene without [particles] (the "
                f"{scene.engine.solver!r} solver is deterministic), got {realizations}"
            )
    pts = _check_points(points)
    if derive is not None:
        pts = [dict(p, **dict(derive(p))) for p in pts]
    if transport is None:
        transport = "store" if out is not None else "client"
    if transport not in ("store", "client"):
        raise GranflowError(f"transport: expected 'store' or 'client', got {transport!r}")
    if transport == "store" and out is None:
        raise GranflowError("transport 'store': expected a sweep store (-o SWEEP.zarr), got none")
    base_dict = scene.to_dict()
    n_default = scene.particles.realizations if scene.particles is not None else 1

    # every point's scene, checked here (a bad point fails alone, with its error)
    scenes: list[dict[str, Any] | None] = []
    errors: list[str] = []
    sizes: list[int] = []
    for p in pts:
        try:
            sc = load_scene(base_dict, p, source_name=scene.source)
            scenes.append(sc.to_dict())
            errors.append("")
            sizes.append(sc.particles.realizations if sc.particles is not None else 1)
        except GranflowError as exc:
            scenes.append(None)
            errors.append(" ".join(str(exc).split()))
            sizes.append(n_default)
    if solver is not None or any(s > 1 for s in sizes):
        probe = solver
        if probe is None:
            from granflow import registry

            probe = registry.get("solver", scene.engine.solver)()
        if any(s > 1 for s in sizes) and not probe.accepts("member"):
            raise GranflowError(
                f"--realizations: the solver {scene.engine.solver!r} cannot run one "
                "realisation at a time (its run() takes no member=); expected 1 realisation"
            )

    axes = grid_axes(pts)
    digest = _sweep_digest(base_dict, _json(pts), n_default, transport)
    executor = make_executor(client, workers)
    owned = isinstance(executor, DaskExecutor) and executor.client is not client
    store = None
    try:
        if out is not None:
            store = SweepStore(Path(out), overwrite=overwrite)
            store.open(base_dict, pts, axes, n_default, digest, scenes, sizes, errors)
            if isinstance(executor, DaskExecutor) and transport == "store":
                store.check_visible(executor.client)
        manifest = store.manifest if store is not None else new_manifest(pts, sizes)
        member_runs: dict[int, dict[int, Run]] = collections.defaultdict(dict)
        tasks = []
        for i, (sc, err) in enumerate(zip(scenes, errors)):
            for k in range(sizes[i]):
                e = manifest[(i, k)]
                if e["status"] == "complete":
                    continue
                if sc is None:
                    e.update(status="failed", message=err, finished=_now())
                    continue
                spec = {
                    "point": i,
                    "member": k,
                    "members": sizes[i],
                    "scene": sc,
                    "transport": transport,
                    "sweep": str(store.path) if store is not None else "",
                    "token": store.token if store is not None else "",
                }
                if solver is not None:
                    spec["solver"] = solver
                e.update(status="pending", message="")
                tasks.append(Task((i, k), run_sweep_member, spec))
        if store is not None:
            store.write_manifest(force=True)
        bar = _Progress(len(manifest), len(manifest) - len(tasks), progress)

        def on_outcome(key, out_):
            i, k = key
            e = manifest[key]
            status = out_.get("status", "failed")
            message = str(out_.get("message", ""))
            payload = out_.pop("payload", None)
            if payload is not None and status in ("complete", "failed", "interrupted"):
                if store is not None:
                    try:
                        store.write_member(i, k, payload, status, message)
                    except GranflowError as exc:
                        status, message = "failed", f"{message}; not stored: {exc}".lstrip("; ")
                else:
                    member_runs[i][k] = _memory_run(payload, status, message)
            if out_.get("started"):  # (and the starts that died before it)
                deaths = int(out_.get("deaths", 1 if out_.get("restarted_after") else 0))
                e["attempts"] = int(e.get("attempts", 0)) + 1 + deaths
            for field in ("started", "finished", "seconds", "worker", "host", "pid"):
                if out_.get(field) not in (None, ""):
                    e[field] = out_[field]
            e.update(status=status, message=message, resumed=bool(out_.get("resumed")))
            if out_.get("restarted_after"):
                e["restarted_after"] = str(out_["restarted_after"])
            if out_.get("traceback"):
                e["traceback"] = str(out_["traceback"])
            if store is not None:
                store.write_manifest()
                if all(manifest[(i, m)]["status"] in ("complete", "failed", "interrupted")
                       for m in range(sizes[i])):  # fmt: skip
                    store.write_point(i, sizes[i])

        status, message = "complete", ""
        try:
            if store is not None:
                store.running()
            drive(executor, tasks, on_outcome, progress=bar, grace=grace)
        except KeyboardInterrupt:
            status, message = "interrupted", "interrupted by the user (Ctrl-C)"
            raise
        finally:
            bar.close()
            failed = [e for e in manifest.values() if e["status"] == "failed"]
            if status == "complete" and failed:
                status = "failed"
                message = f"{len(failed)} of {len(manifest)} members failed"
            if status == "complete" and any(e["status"] != "complete" for e in manifest.values()):
                status, message = "interrupted", "some members did not finish"
            if store is not None:
                store.finish(status, message, sizes)
        if store is not None:
            return open_sweep(store.path)
        return Sweep(
            {
                "schema": SCHEMA,
                "scene": base_dict,
                "axes": axes,
                "points": pts,
                "realizations": n_default,
                "status": status,
                "message": message,
                "manifest": [manifest[k] for k in sorted(manifest)],
            },
            member_runs=dict(member_runs),
        )
    finally:
        executor.close()  # (drive closed it already, unless the store could not be opened)
        if owned:
            with contextlib.suppress(Exception):
                executor.client.close()
        if store is not None:
            store.close()


__all__ = ["sweep"]
