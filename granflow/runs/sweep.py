"""Parameter sweeps: one base scene, many ``section.key`` overrides, runs in parallel processes.

::

    from granflow.runs.sweep import sweep, product
    points = product({"layer.height_over_a": [5, 33, 140], "protocol.J_initial": [1e-3, 1e-2]})
    results = sweep("dilation", points, workers=2)
    for p in results:
        print(p.overrides, p.run.at_strain("Pp_bottom_over_Pext", 0.01))

Scenes travel to worker processes as their resolved dicts (plain values), so any scene,
including one using plugin laws, can be swept. A point that fails (bad override, solver
failure) is reported in its :class:`SweepPoint` and does not stop the others.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import attrs

from granflow.errors import GranflowError


@attrs.frozen
class SweepPoint:
    """One point of a sweep: its overrides, its run (None if it failed) and the error."""

    overrides: dict[str, Any]
    run: Any = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.run is not None and not self.error


def product(axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The cartesian product of ``{"section.key": [values]}`` as a list of override dicts."""
    keys = list(axes)
    return [dict(zip(keys, values)) for values in itertools.product(*(axes[k] for k in keys))]


def _run_point(scene_dict, overrides, out):
    from granflow.runs.run import run
    from granflow.scene import load_scene

    try:
        scene = load_scene(scene_dict, overrides)
        result = run(scene, out, progress=False, overwrite=out is not None)
    except GranflowError as exc:
        return None, str(exc)
    if out is not None:
        return str(out), ""
    return (result.attrs, result.series, result.profiles), ""


def sweep(
    base,
    points: Iterable[Mapping[str, Any]],
    *,
    out_dir: str | Path | None = None,
    workers: int | None = 1,
    progress: bool = True,
    derive: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
) -> list[SweepPoint]:
    """Run ``base`` (a Scene, a TOML path or a built-in name) once per override dict.

    Parameters
    ----------
    points : iterable of mappings
        ``{"section.key": value}`` per run (see :func:`product`).
    out_dir : path, optional
        Write each run to ``out_dir/point-<k>.zarr``; otherwise runs are kept in memory.
    workers : int or None
        Worker processes (None: one per CPU; 1: run in this process).
    derive : callable, optional
        ``derive(overrides) -> more overrides``, applied to each point before loading (to set
        keys that depend on others, e.g. a height from a target H/ell).
    """
    from granflow.runs.run import Run
    from granflow.runs.store import open_run
    from granflow.scene import Scene, load_scene

    scene = base if isinstance(base, Scene) else load_scene(base)
    scene_dict = scene.to_dict()
    pts = [dict(p) for p in points]
    full = [dict(p, **(derive(p) if derive else {})) for p in pts]
    outs: list[Path | None] = [None] * len(pts)
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        outs = [Path(out_dir) / f"point-{k:04d}.zarr" for k in range(len(pts))]
    if workers is None:
        workers = os.cpu_count() or 1

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(pts), desc="sweep", unit="run", delay=2.0, leave=False)
    results: list[tuple] = []
    try:
        if workers <= 1 or len(pts) <= 1:
            for ov, out in zip(full, outs):
                results.append(_run_point(scene_dict, ov, out))
                if bar is not None:
                    bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [
                    pool.submit(_run_point, scene_dict, ov, out) for ov, out in zip(full, outs)
                ]
                for fut in futures:
                    results.append(fut.result())
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    points_out = []
    for ov, (payload, error) in zip(full, results):
        if payload is None:
            points_out.append(SweepPoint(ov, None, error))
        elif isinstance(payload, str):
            points_out.append(SweepPoint(ov, open_run(payload), ""))
        else:
            a, s, p = payload
            points_out.append(SweepPoint(ov, Run(a, s, p), ""))
    return points_out
