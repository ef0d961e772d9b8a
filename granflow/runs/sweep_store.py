"""The sweep store: its layout, reading it (:func:`open_sweep`, :class:`Sweep`) and the
driver's writing of it (:class:`SweepStore`).

Sweep store (schema ``granflow-sweep/1``, zarr v3; :func:`granflow.runs.ensemble.sweep` writes
it through :class:`SweepStore`, :func:`open_sweep` reads it)::

    SWEEP.zarr/                 attrs: schema, granflow_version, scene (the base scene,
                                resolved), axes ({key: [values]} of a grid, else {}), points
                                ([{key: value}] per point), realizations, sweep_digest, status,
                                message, started, finished, manifest (below), counts
      points/<i>/               a granflow-run/1 store of point i (attrs: its resolved scene,
                                overrides, status): members/<k>/ one run store per member,
                                series/ + series_stderr/, profiles/ + profiles_stderr/ the
                                mean and standard error over its complete members
    SWEEP.zarr.lock             the driver's lock while a driver runs the sweep
    SWEEP.zarr.leases/          <i>.<k>.lease while member (i, k) is being written

The manifest is a list with one entry per member: ``point``, ``member``, ``overrides``,
``status`` (``pending``: not run yet, ``complete``, ``failed``, ``interrupted``: stopped
or its writer gone, to be continued),
``message`` (the error of a failed member), ``started``, ``finished``, ``seconds``,
``worker``, ``host``, ``pid``, ``attempts`` (starts of its task over all invocations),
``resumed`` (whether its last start continued from a checkpoint) and ``restarted_after``
(who ran it before and died). It is written by the driver alone, as members end (the root's
``zarr.json`` replaced atomically).

Who writes what: the driver holds the sweep's lock and writes everything outside the members'
groups; a member's group ``points/<i>/members/<k>/`` is written by one task at a time, the
holder of its lease (:mod:`granflow.runs.leases`), and its writer (:class:`MemberWriter`) stops
writing when the sweep's lock or its lease is no longer its own. So a member is never written
twice at once, and a member whose writer died reads ``running`` until it is run again.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import os
import secrets
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from granflow.errors import GranflowError
from granflow.runs import lock as _lock
from granflow.runs.leases import leases_dir
from granflow.runs.statistics import MemberStatistics, member_statistics
from granflow.runs.store import (
    PROFILE_FIELDS,
    Run,
    StoreError,
    _create_series,
    _json,
    _member_keys,
    _now,
    _version,
    scene_digest,
)
from granflow.runs.writer import StoreWriter
from granflow.states import remove_node

SCHEMA = "granflow-sweep/1"
RUN_SCHEMA = "granflow-run/1"
MANIFEST_STATUSES = ("pending", "complete", "failed", "interrupted")


class MemberWriter(StoreWriter):
    """The writer of member ``k`` of a sweep point: covered by the sweep's lock (its driver's
    token) and by the member's lease; it stops writing when either is no longer its own."""

    def __init__(self, point, member, *, sweep, lock_token, lease=None, resume=False):
        super().__init__(point, member=member, resume=resume, lock_token=lock_token)
        self._sweep = Path(sweep)
        self._lease = lease

    def _member_lock(self) -> _lock.StoreLock:
        lk = _lock.StoreLock.member(self._sweep, self._lock_token)
        why = lk.lost()
        if why:
            raise StoreError(
                f"sweep store {str(self._sweep)!r}: member {self.member} of point "
                f"{self.path.name} cannot be written: {why} (its driver is gone)"
            )
        return lk

    def _check(self) -> None:
        super()._check()
        why = self._lease.lost() if self._lease is not None else ""
        if why:
            self.error = StoreError(
                f"sweep store {str(self._sweep)!r}: member {self.member} of point "
                f"{self.path.name} was taken from this writer (pid {os.getpid()}): {why}"
            )
            raise self.error


def _write_statistics(g, stats: MemberStatistics) -> None:
    """Write ``series/``, ``series_stderr/``, ``profiles/``, ``profiles_stderr/`` of a point
    group (the layout of a realisations store, :func:`granflow.runs.writer.write_member_mean`)."""
    from granflow.runs.store import PROFILE_DIMS, array_attrs
    from granflow.runs.writer import _consolidate

    for name in ("series", "series_stderr", "profiles", "profiles_stderr"):
        remove_node(g, name)  # (or what a driver killed while deleting it left of it)
    for group_name, values in (("series", stats.series), ("series_stderr", stats.series_stderr)):
        sg = g.create_group(group_name)
        for name, v in values.items():
            if group_name == "series_stderr" and name == "strain":
                continue
            arr = _create_series(sg, name, stats.units.get(name, "dimensionless"))
            arr.resize(v.shape)
            arr[:] = v
        _consolidate(sg)
    for group_name, values in (
        ("profiles", stats.profiles),
        ("profiles_stderr", stats.profiles_stderr),
    ):
        if not values:
            continue
        pg = g.create_group(group_name)
        for name, v in values.items():
            arr = pg.create_array(
                name,
                shape=v.shape,
                dtype="f8",
                fill_value=np.nan,
                dimension_names=PROFILE_DIMS[: v.ndim],
                attributes=array_attrs(name, "dimensionless"),
            )
            arr[...] = v
        _consolidate(pg)


def _atomic_attrs(directory: Path, updates: Mapping[str, Any]) -> None:
    """Update the attributes of the zarr group at ``directory`` by replacing its
    ``zarr.json`` in one rename (a kill leaves the old or the new file, never half)."""
    f = Path(directory) / "zarr.json"
    doc = json.loads(f.read_bytes())
    doc.setdefault("attributes", {}).update(_json(dict(updates)))
    tmp = f.with_name(f".granflow-{secrets.token_hex(6)}.partial")
    tmp.write_bytes(json.dumps(doc).encode())
    os.replace(tmp, f)


def _value_key(value: Any) -> str:
    return json.dumps(_json(value), sort_keys=True)


def grid_axes(points: Sequence[Mapping[str, Any]]) -> dict[str, list[Any]]:
    """``{key: [values]}`` when ``points`` are exactly the cartesian product of these values
    (each combination once, the same keys in every point); else ``{}``."""
    if not points:
        return {}
    keys = list(points[0])
    if not keys or any(list(p) != keys for p in points):
        return {}
    axes: dict[str, list[Any]] = {}
    for key in keys:
        seen: dict[str, Any] = {}
        for p in points:
            seen.setdefault(_value_key(p[key]), p[key])
        axes[key] = list(seen.values())
    combos = {tuple(_value_key(p[k]) for k in keys) for p in points}
    if len(combos) != len(points) or len(points) != math.prod(len(v) for v in axes.values()):
        return {}
    return axes


@attrs.frozen
class SweepPoint:
    """One point of a sweep: its overrides, its run (the mean over its complete members for
    a point with realisations; None if no member completed), the error of a failed point
    (or of its first failed member), and its status."""

    overrides: dict[str, Any]
    run: Any = None
    error: str = ""
    index: int = 0
    status: str = ""

    @property
    def ok(self) -> bool:
        return self.run is not None and not self.error


class Sweep(Sequence):
    """A sweep: a sequence of :class:`SweepPoint`, its ``manifest`` (one dict per member)
    and the combined result as one xarray Dataset (:meth:`to_dataset`).

    Read from a store with :func:`open_sweep` (or returned by :func:`sweep`), or kept in
    memory by a sweep without a store."""

    def __init__(self, attrs_: Mapping[str, Any], *, path=None, member_runs=None):
        self.path = Path(path) if path is not None else None
        self.attrs = dict(attrs_)
        self._member_runs = member_runs  # memory: {point: {member: Run}}
        self._points: list[SweepPoint] | None = None

    # -- metadata
    @property
    def manifest(self) -> list[dict[str, Any]]:
        return [dict(e) for e in self.attrs.get("manifest", [])]

    @property
    def overrides(self) -> list[dict[str, Any]]:
        return [dict(p) for p in self.attrs.get("points", [])]

    @property
    def axes(self) -> dict[str, list[Any]]:
        return {k: list(v) for k, v in (self.attrs.get("axes") or {}).items()}

    @property
    def stored_status(self) -> str:
        return str(self.attrs.get("status", ""))

    @property
    def status(self) -> str:
        """The stored status; a stored ``running`` whose driver is gone reads ``killed``
        (this host) or ``stale`` (another host's driver without a heartbeat for an hour)."""
        stored = self.stored_status
        if stored != "running" or self.path is None:
            return stored
        state, _ = _lock.writer_state(self.path)
        if state == _lock.LIVE:
            return "running"
        return "stale" if state == _lock.STALE else "killed"

    def counts(self) -> dict[str, int]:
        c = collections.Counter(e.get("status", "") for e in self.attrs.get("manifest", []))
        return {s: c.get(s, 0) for s in MANIFEST_STATUSES}

    def failures(self) -> list[dict[str, Any]]:
        return [e for e in self.manifest if e.get("status") == "failed"]

    # -- points
    def member_runs(self, i: int, complete_only: bool = True) -> list[Run]:
        """The members of point ``i`` (complete ones only, by default), in member order."""
        if self._member_runs is not None:
            runs = [r for _, r in sorted(self._member_runs.get(i, {}).items())]
        else:
            runs = []
            point = self._point_run(i)
            if point is not None:
                runs = point.members
        if complete_only:
            runs = [r for r in runs if r.stored_status == "complete"]
        return runs

    def _point_run(self, i: int) -> Run | None:
        from granflow.runs.store import open_run

        if self.path is None:
            return None
        p = self.path / "points" / str(i)
        if not (p / "zarr.json").exists():
            return None
        return open_run(p)

    @property
    def points(self) -> list[SweepPoint]:
        if self._points is None:
            entries = collections.defaultdict(list)
            for e in self.attrs.get("manifest", []):
                entries[int(e["point"])].append(e)
            pts = []
            for i, ov in enumerate(self.overrides):
                es = entries.get(i, [])
                statuses = [e.get("status", "") for e in es]
                if statuses and all(s == "complete" for s in statuses):
                    status = "complete"
                elif "failed" in statuses:
                    status = "failed"
                elif "interrupted" in statuses or "running" in statuses:
                    status = "interrupted"
                else:
                    status = "pending"
                error = next((e.get("message", "") for e in es if e.get("status") == "failed"), "")
                run = None
                if any(s == "complete" for s in statuses):
                    run = self._memory_point(i) if self.path is None else self._point_run(i)
                pts.append(SweepPoint(ov, run, error, i, status))
            self._points = pts
        return self._points

    def _memory_point(self, i: int) -> Run | None:
        runs = self.member_runs(i)
        if len(runs) == 1 and self.attrs.get("realizations", 1) == 1:
            return runs[0]
        stats = member_statistics(runs)
        if stats is None:
            return None
        run = Run(
            {**runs[0].attrs, "members": stats.n},
            stats.series,
            stats.profiles,
            units=stats.units,
            series_stderr=stats.series_stderr,
        )
        run._members = list(runs)
        return run

    def __len__(self) -> int:
        return len(self.attrs.get("points", []))

    def __getitem__(self, item):
        return self.points[item]

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "<memory>"
        c = self.counts()
        done = ", ".join(f"{n} {s}" for s, n in c.items() if n)
        return f"<granflow Sweep {where}: {len(self)} points, {done or 'no member'}, {self.status}>"

    # -- the combined result
    def to_dataset(self):
        """The sweep as one ``xarray.Dataset``: the swept keys as dimensions (a grid; else a
        ``point`` dimension with the keys as its coordinates), ``strain``: every series as
        its mean over a point's complete members (``<name>``) and its standard error
        (``<name>_stderr``, NaN with one member), ``n_members`` (complete members per point),
        ``status``; the profiles as ``<field>_profile`` on ``profile_strain`` and ``cell``.
        Points whose strains differ are interpolated onto the union of the strains (NaN
        outside a point's range)."""
        import xarray as xr

        n = len(self)
        stats = [member_statistics(self.member_runs(i)) for i in range(n)]
        have = [s for s in stats if s is not None]
        strains = np.unique(np.concatenate([s.series["strain"] for s in have])) if have else []
        strains = np.asarray(strains, dtype=float)
        names = sorted({k for s in have for k in s.series if k != "strain"})
        units = {k: v for s in have for k, v in s.units.items()}

        def on_strains(s: MemberStatistics | None, values_of) -> np.ndarray:
            out = np.full(strains.size, np.nan)
            if s is None:
                return out
            st = s.series["strain"]
            v = values_of(s)
            if v is None:
                return out
            if st.size == strains.size and np.array_equal(st, strains):
                return np.asarray(v, dtype=float)
            idx = np.searchsorted(strains, st)
            out[idx] = v
            inside = (strains >= st.min()) & (strains <= st.max()) & ~np.isin(strains, st)
            if st.size > 1:
                out[inside] = np.interp(strains[inside], st, v)
            return out

        data: dict[str, np.ndarray] = {}
        for name in names:
            data[name] = np.vstack(
                [on_strains(s, lambda s, nm=name: s.series.get(nm)) for s in stats]
            ) if n else np.empty((0, strains.size))  # fmt: skip
            data[name + "_stderr"] = np.vstack(
                [on_strains(s, lambda s, nm=name: s.series_stderr.get(nm)) for s in stats]
            ) if n else np.empty((0, strains.size))  # fmt: skip
        # profiles: NaN-padded on the union of the profile strains
        pstrains = sorted({float(x) for s in have for x in s.profiles.get("strain", [])})
        ncell = max((s.profiles["y_over_a"].shape[1] for s in have if s.profiles), default=0)
        prof: dict[str, np.ndarray] = {}
        for field in PROFILE_FIELDS:
            for suffix, src in (("", "profiles"), ("_stderr", "profiles_stderr")):
                if field == "y_over_a" and suffix:
                    continue
                a = np.full((n, len(pstrains), ncell), np.nan)
                for i, s in enumerate(stats):
                    table = getattr(s, src) if s is not None else {}
                    if not table or field not in table:
                        continue
                    for j, ps in enumerate(table["strain"]):
                        row = table[field][j]
                        a[i, pstrains.index(float(ps)), : row.size] = row
                prof[f"{field}_profile{suffix}"] = a
        statuses = np.array([p.status for p in self.points], dtype=object)
        counts = np.array([s.n if s is not None else 0 for s in stats])

        axes = self.axes
        if axes:
            keys = list(axes)
            shape = tuple(len(axes[k]) for k in keys)
            index = {k: {_value_key(v): j for j, v in enumerate(axes[k])} for k in keys}
            order = [
                tuple(index[k][_value_key(ov[k])] for k in keys) for ov in self.overrides
            ]  # fmt: skip

            def grid(values: np.ndarray) -> np.ndarray:
                out = np.empty(shape + values.shape[1:], dtype=values.dtype)
                if values.dtype == object:
                    out[...] = ""
                else:
                    out[...] = np.nan if values.dtype.kind == "f" else 0
                for i, pos in enumerate(order):
                    out[pos] = values[i]
                return out

            dims = tuple(keys)
            coords: dict[str, Any] = {k: _coord(axes[k]) for k in keys}
        else:

            def grid(values: np.ndarray) -> np.ndarray:
                return values

            dims = ("point",)
            coords = {"point": np.arange(n)}
            for k in sorted({k for ov in self.overrides for k in ov}):
                coords[k] = ("point", _coord([ov.get(k, "") for ov in self.overrides]))
        coords["strain"] = strains
        coords["profile_strain"] = np.asarray(pstrains, dtype=float)
        variables = {}
        for name, v in data.items():
            base = name.removesuffix("_stderr")
            variables[name] = xr.Variable(
                (*dims, "strain"), grid(v), {"units": units.get(base, "dimensionless")}
            )
        for name, v in prof.items():
            variables[name] = xr.Variable(
                (*dims, "profile_strain", "cell"), grid(v), {"units": "dimensionless"}
            )
        variables["n_members"] = xr.Variable(dims, grid(counts))
        variables["status"] = xr.Variable(dims, grid(statuses).astype(str))
        title = (self.attrs.get("scene") or {}).get("title", "")
        return xr.Dataset(
            variables,
            coords=coords,
            attrs={
                "schema": SCHEMA,
                "title": str(title),
                "realizations": int(self.attrs.get("realizations", 1)),
                "source": str(self.path) if self.path is not None else "<memory>",
                "description": "means over each point's complete members (<name>) and their "
                "standard errors std(ddof=1)/sqrt(n) (<name>_stderr)",
            },
        )


def _coord(values: Sequence[Any]) -> np.ndarray:
    """A coordinate array of swept values: numbers stay numbers, others become strings."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float)
    return np.asarray(
        [v if isinstance(v, str) else json.dumps(_json(v)) for v in values], dtype=str
    )


def open_sweep(path) -> Sweep:
    """Read a sweep store (:class:`Sweep`). Raises :class:`StoreError` when ``path`` is not
    one."""
    import zarr

    p = Path(path)
    if not (p / "zarr.json").exists():
        raise StoreError(f"sweep store {str(path)!r} does not exist (no zarr group there)")
    try:
        attrs_ = zarr.open_group(str(p), mode="r").attrs.asdict()
    except Exception as exc:
        raise StoreError(f"{str(path)!r} cannot be opened as a zarr group: {exc}") from None
    schema = attrs_.get("schema")
    if schema != SCHEMA:
        what = "a granflow run store, not a sweep" if schema == RUN_SCHEMA else f"schema {schema!r}"
        raise StoreError(f"{str(path)!r} is {what}; expected a {SCHEMA} store")
    return Sweep(attrs_, path=p)


def replay_member(
    writer: StoreWriter, payload: Mapping[str, Any], status: str, message: str
) -> None:
    """Write a member sent back through dask (the ``client`` transport) into its group."""
    writer.start(payload["info"])
    for rec in payload["rows"]:
        writer.record(rec)
    for prof in payload["profiles"]:
        writer.profile(prof)
    writer.finish(status, message)
    if writer.error is not None:
        raise writer.error


def _entry(i: int, k: int, overrides: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "point": i,
        "member": k,
        "overrides": _json(dict(overrides)),
        "status": "pending",
        "message": "",
        "started": "",
        "finished": "",
        "seconds": 0.0,
        "worker": "",
        "host": "",
        "pid": 0,
        "attempts": 0,
        "resumed": False,
    }


def new_manifest(pts, sizes) -> dict[tuple[int, int], dict[str, Any]]:
    return {(i, k): _entry(i, k, p) for i, p in enumerate(pts) for k in range(sizes[i])}


class SweepStore:
    """The driver's side of a sweep store: its lock, the points' groups, the manifest."""

    def __init__(self, path: Path, overwrite: bool = False):
        self.path = Path(path)
        self.overwrite = overwrite
        self.lock = _lock.StoreLock.acquire(
            self.path, busy="cannot be resumed" if not overwrite else "cannot be overwritten"
        )
        self.token = self.lock.token
        self.manifest: dict[tuple[int, int], dict[str, Any]] = {}
        self._last_write = 0.0

    def open(self, base_dict, pts, axes, n, digest, scenes, sizes, errors) -> None:
        import zarr

        p = self.path
        fresh = True
        if p.exists():
            if not (p / "zarr.json").exists():
                raise StoreError(f"{str(p)!r} exists and is not a zarr store; refusing to use it")
            old = zarr.open_group(str(p), mode="r").attrs.asdict()
            if old.get("schema") != SCHEMA:
                raise StoreError(
                    f"{str(p)!r} is not a sweep store (schema {old.get('schema')!r}); choose "
                    "another output"
                )
            if not self.overwrite:
                if old.get("sweep_digest") != digest:
                    raise StoreError(
                        f"sweep store {str(p)!r} holds another sweep (its scene, points or "
                        "realisations differ from these): choose another output, or replace "
                        "it with --overwrite"
                    )
                fresh = False
        if fresh:
            g = zarr.open_group(str(p), mode="w", zarr_format=3)
            g.update_attributes(
                _json(
                    {
                        "schema": SCHEMA,
                        "granflow_version": _version(),
                        "scene": base_dict,
                        "axes": axes,
                        "points": pts,
                        "realizations": n,
                        "sweep_digest": digest,
                        "status": "running",
                        "message": "",
                        "started": _now(),
                        "finished": "",
                        "manifest": [],
                    }
                )
            )
            g.create_group("points")
        g = zarr.open_group(str(p), mode="r")
        old_manifest = {
            (int(e["point"]), int(e["member"])): dict(e) for e in g.attrs.get("manifest", [])
        }
        points = zarr.open_group(str(p / "points"), mode="a")
        for i, ov in enumerate(pts):
            name = str(i)
            if scenes[i] is not None and name not in points:
                pg = points.create_group(name)
                pg.create_group("members")
                pg.update_attributes(
                    _json(
                        {
                            "schema": RUN_SCHEMA,
                            "granflow_version": _version(),
                            "solver": scenes[i]["engine"]["solver"],
                            "scene": scenes[i],
                            "scene_digest": scene_digest(_json(scenes[i])),
                            "status": "running",
                            "message": "",
                            "started": _now(),
                            "finished": "",
                            "point": i,
                            "overrides": ov,
                            "n_records": 0,
                            "n_profiles": 0,
                        }
                    )
                )
            members = {}
            if name in points and "members" in points[name]:
                mg = points[name]["members"]
                members = {
                    int(k): mg[k].attrs.get("status", "")
                    for k in _member_keys(points[name])
                    if k.isdigit()
                }
            for k in range(sizes[i]):
                e = old_manifest.get((i, k)) or _entry(i, k, ov)
                stored = members.get(k)
                # the members' own status is the truth (the manifest may be one write behind;
                # a member left "running" lost its writer)
                if stored == "complete":
                    e["status"] = "complete"
                elif stored is None:
                    e["status"] = "failed" if e.get("status") == "failed" else "pending"
                else:
                    e["status"] = "failed" if stored == "failed" else "interrupted"
                self.manifest[(i, k)] = e

    def check_visible(self, client) -> None:
        """Every dask worker must see the store (a shared file system)."""
        try:
            seen = client.run(os.path.isfile, str(self.path / "zarr.json"))
        except Exception as exc:
            raise GranflowError(f"cannot ask the dask workers for the sweep store: {exc}") from None
        blind = sorted(w for w, ok in seen.items() if not ok)
        if blind:
            raise StoreError(
                f"sweep store {str(self.path)!r} is not visible on dask worker(s) "
                f"{', '.join(blind)}: the 'store' transport needs a file system shared by the "
                "driver and every worker, at the same path; use a shared directory, or "
                "--transport client (members sent back through dask, no checkpoints)"
            )

    def running(self) -> None:
        """The sweep (and its unfinished points) ``running``, by this driver: readers tell a
        dead driver from a live one by its pid and host (a point reads ``killed`` once the
        driver that was writing it is gone)."""
        me = {"pid": os.getpid(), "host": _lock.host_name()}
        _atomic_attrs(self.path, {"status": "running", "message": "", "finished": "", **me})
        todo = {i for (i, _), e in self.manifest.items() if e["status"] != "complete"}
        for i in sorted(todo):
            d = self.path / "points" / str(i)
            if (d / "zarr.json").exists():
                _atomic_attrs(d, {"status": "running", "finished": "", **me})

    def write_manifest(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_write < 0.25:
            return
        self._last_write = now
        self.lock.check()
        entries = [self.manifest[k] for k in sorted(self.manifest)]
        counts = collections.Counter(e["status"] for e in entries)
        _atomic_attrs(self.path, {"manifest": entries, "counts": dict(counts)})

    def write_member(self, i: int, k: int, payload, status: str, message: str) -> None:
        w = MemberWriter(self.path / "points" / str(i), k, sweep=self.path, lock_token=self.token)
        replay_member(w, payload, status, message)

    def write_point(self, i: int, n: int) -> None:
        """The mean over point ``i``'s complete members, and its status."""
        import zarr

        d = self.path / "points" / str(i)
        if not (d / "zarr.json").exists():
            return
        g = zarr.open_group(str(d), mode="r+")
        runs = [
            Run.from_group(g["members"][key], d / "members" / key, root=d)
            for key in _member_keys(g)
            if key.isdigit()
        ]
        complete = [r for r in runs if r.stored_status == "complete"]
        stats = member_statistics(complete)
        if stats is not None:
            _write_statistics(g, stats)
        statuses = [self.manifest[(i, k)]["status"] for k in range(n)]
        status = (
            "complete" if all(s == "complete" for s in statuses)
            else "failed" if "failed" in statuses
            else "interrupted"
        )  # fmt: skip
        failed = [self.manifest[(i, k)] for k in range(n) if statuses[k] == "failed"]
        message = "; ".join(f"member {e['member']}: {e['message']}" for e in failed)[:2000]
        _atomic_attrs(
            d,
            {
                "status": status,
                "message": message,
                "finished": _now(),
                **({"members": len(runs)} if n > 1 else {}),  # (one member: a plain run)
                "member_statuses": [r.stored_status for r in runs],
                "mean_of": [int(r.path.name) for r in complete],
                "n_records": int(stats.series["strain"].size) if stats else 0,
                "n_profiles": int(stats.profiles["strain"].size) if stats and stats.profiles
                else 0,
            },
        )  # fmt: skip

    def finish(self, status: str, message: str, sizes) -> None:
        try:
            for i, n in enumerate(sizes):
                done = all(
                    self.manifest[(i, k)]["status"] in ("complete", "failed", "interrupted")
                    for k in range(n)
                )
                d = self.path / "points" / str(i)
                if done and (d / "zarr.json").exists():
                    attrs_ = json.loads((d / "zarr.json").read_bytes()).get("attributes", {})
                    want = [k for k in range(n) if self.manifest[(i, k)]["status"] == "complete"]
                    if attrs_.get("mean_of") != want or attrs_.get("status") == "running":
                        self.write_point(i, n)
            self.write_manifest(force=True)
            _atomic_attrs(self.path, {"status": status, "message": message, "finished": _now()})
        except Exception as exc:  # (never hide the sweep's own outcome)
            import warnings

            warnings.warn(f"granflow: the sweep store's final status: {exc}", stacklevel=2)

    def close(self) -> None:
        self.lock.release()
        with contextlib.suppress(OSError):
            leases_dir(self.path).rmdir()  # (only when empty)


__all__ = [
    "MANIFEST_STATUSES",
    "RUN_SCHEMA",
    "SCHEMA",
    "MemberWriter",
    "Sweep",
    "SweepPoint",
    "SweepStore",
    "grid_axes",
    "new_manifest",
    "open_sweep",
    "replay_member",
]
