"""The zarr run store, schema ``granflow-run/1``, and :func:`open_run` to read it back.

Layout of a store (zarr v3, readable with plain ``zarr`` or ``xarray.open_zarr``)::

    RUN.zarr/                  group attrs: schema, granflow_version, solver, scene (resolved,
                               plain JSON), status, message, started, finished, n_records,
                               n_profiles, ...
      series/<name>  [record]  one entry per record: the SERIES of granflow.runs.hooks, the
                               solver's extra series, and P_ext (force per length in 2D, N/m;
                               pressure in 3D, Pa)
      profiles/strain [profile], y_over_a / phi / Pp_over_Pext [profile, cell] (NaN-padded)
      checkpoint/              two slots ``a`` and ``b``; attr ``current`` names the last
                               complete one (a kill while writing leaves the other usable)
      members/<k>/             realisations, each a run store of the same schema; the root's
                               series/ then holds their mean and series_stderr/ the standard
                               error (:func:`write_member_mean`)

Every array has ``dimension_names`` and a ``units`` attribute.

The arrays of one write (a flush of the buffered records, with a profile) are written one
after the other, so a kill in the middle of it can leave some of them longer than others (or
grown and not yet filled). The group attributes ``n_records`` and ``n_profiles`` are written
after every array of the write is complete, and :func:`open_run` reads only that many records
and profiles (plain zarr readers of a killed store should do the same).

:class:`StoreWriter` is the hook that writes a store while a solver runs: records are buffered
and flushed at least every ``flush_seconds`` of wall time and at every profile (a kill loses
at most about a second of records); ``finish`` writes the final status. Ctrl-C or SIGTERM
during a write takes effect when the write is done (zarr writes in a background thread: an
abandoned write could otherwise land after the final status and undo it).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granflow.errors import GranflowError
from granflow.runs.hooks import SERIES, SERIES_UNITS, Hook, ProfileRecord, RunInfo

SCHEMA = "granflow-run/1"
STATUSES = ("running", "complete", "failed", "interrupted")
PROFILE_FIELDS = ("y_over_a", "phi", "Pp_over_Pext")
SERIES_CHUNK = 1024


class StoreError(GranflowError):
    """A run store is missing, is not a granflow run, or cannot be written."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _version() -> str:
    from granflow import __version__

    return __version__


def _json(value: Any) -> Any:
    """Plain JSON values (numpy scalars and arrays become Python numbers and lists)."""
    if isinstance(value, Mapping):
        return {str(k): _json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no inf/nan
    return value


# ----------------------------------------------------------------------------- P_ext


def pressure_units(dimension: int) -> str:
    """Units of ``P_ext`` in a store: force per length in 2D, pressure in 3D."""
    return "N/m" if int(dimension) == 2 else "Pa"


@functools.lru_cache(maxsize=64)
def _stress_unit(radius: str, viscosity: str, shear_rate: str, dimension: int) -> float:
    """``eta_f gammadot a`` in N/m (2D) or ``eta_f gammadot`` in Pa (3D)."""
    from granflow import units

    scales = units.Scales(
        length=units.Q_(radius),
        viscosity=units.Q_(viscosity),
        shear_rate=units.Q_(shear_rate),
        dimension=dimension,
    )
    return float(scales.stress.to(pressure_units(dimension)).magnitude)


def external_pressure(scene: Mapping[str, Any], J_ext: np.ndarray) -> np.ndarray:
    """The imposed pressure ``P_ext`` (N/m in 2D, Pa in 3D) at each record.

    ``P_ext = eta_f * gammadot * a / J_ext`` in 2D (without ``a`` in 3D). When the steps are
    made by the shear rate (``protocol.step_by = "shear_rate"``) the pressure stays at its
    initial value ``eta_f gammadot_i a / J_i`` and ``gammadot`` follows ``J_ext``; otherwise
    ``gammadot`` stays at ``protocol.shear_rate`` and the pressure changes.
    """
    J = np.asarray(J_ext, dtype=float)
    try:
        sus = scene["suspension"]
        prot = scene["protocol"]
        stress = _stress_unit(
            str(sus["mean_radius"]),
            str(sus["fluid_viscosity"]),
            str(prot["shear_rate"]),
            int(scene.get("dimension", 2)),
        )
    except (KeyError, TypeError, ValueError, AttributeError):
        return np.full(J.shape, np.nan)
    # the resolved J_i (the protocol may give the step as pressures or shear rates)
    J_i = float((scene.get("derived") or prot).get("J_initial", 0.0) or 0.0)
    if prot.get("step_by", "pressure") == "shear_rate" and J_i > 0:
        return np.full(J.shape, stress / J_i)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(J > 0, stress / np.where(J > 0, J, 1.0), np.nan)


# ----------------------------------------------------------------------------- writing


def _open_root(path, mode: str):
    import zarr

    try:
        return zarr.open_group(str(path), mode=mode, zarr_format=3)
    except FileNotFoundError:
        raise StoreError(f"run store {str(path)!r} does not exist") from None


def is_store(path) -> bool:
    """Whether ``path`` holds a zarr group (granflow run or not)."""
    p = Path(path)
    return p.is_dir() and ((p / "zarr.json").exists() or (p / ".zgroup").exists())


def _require_group(parent, name: str):
    """``parent[name]``, created if it is not there, when other writers (the realisations of
    a run, in threads or processes) may create it at the same moment: ``require_group`` looks
    and then creates, and the creation fails if another writer created it in between."""
    from zarr.errors import ContainsGroupError

    try:
        return parent.require_group(name)
    except ContainsGroupError:  # created by another writer since this one looked
        return parent.require_group(name)


def _create_series(group, name: str, units: str, dtype: str = "f8"):
    return group.create_array(
        name,
        shape=(0,),
        chunks=(SERIES_CHUNK,),
        dtype=dtype,
        fill_value=np.nan,
        dimension_names=("record",),
        attributes={"units": units},
        overwrite=True,
    )


_DEFERRED = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _signals_deferred():
    """Hold Ctrl-C and SIGTERM while the block runs, then act on the first one that came.

    Only Python-level handlers (``default_int_handler``, the CLI's SIGTERM handler) are
    deferred; an ignored or default (process-killing) disposition is left as it is. Outside
    the main thread there is nothing to do (signals interrupt the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list = []
    previous = {}
    for sig in _DEFERRED:
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = signal.signal(sig, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            signum, frame = caught[0]
            previous[signum](signum, frame)


def _uninterrupted(fn):
    """Run a writer method with :func:`_signals_deferred`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _signals_deferred():
            return fn(*args, **kwargs)

    return wrapper


def _timed(fn):
    """Add the wall time of a writer method to ``self.seconds``."""

    def wrapper(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(self, *args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


class StoreWriter(Hook):
    """The hook that writes a ``granflow-run/1`` store while a solver runs.

    Parameters
    ----------
    path : str or Path
        The store (a directory, conventionally ``*.zarr``).
    overwrite : bool
        Replace an existing store; otherwise an existing store is an error.
    member : int, optional
        Write realisation ``member`` as ``members/<member>/`` inside ``path`` (a complete run
        store of the same schema; the root is not touched).
    resume : bool
        Continue the store from its last checkpoint: records and profiles written after it
        are dropped, the status goes back to ``running``.
    flush_seconds : float
        Longest wall time between two writes of buffered records.
    """

    def __init__(
        self,
        path,
        *,
        overwrite: bool = False,
        member: int | None = None,
        resume: bool = False,
        flush_seconds: float = 1.0,
    ):
        self.path = Path(path)
        self.overwrite = overwrite
        self.member = member
        self.resume = resume
        self.flush_seconds = float(flush_seconds)
        #: extra root attributes written at ``finish`` (the runner puts ``solver_seconds`` here)
        self.extra_attrs: dict[str, Any] = {}
        self.info: RunInfo | None = None
        self.seconds = 0.0  # wall time spent writing
        self._group = None
        self._series: dict[str, Any] = {}
        self._profile_arrays: dict[str, Any] = {}
        self._buffer: list[dict[str, float]] = []
        self._n_written = 0
        self._n_profiles = 0
        self._last_flush = 0.0
        self._warned: set[str] = set()
        self._finished = False
        if member is None and not resume and self.path.exists():
            if not overwrite:
                raise StoreError(
                    f"run store {str(self.path)!r} already exists (choose another output or "
                    "overwrite it)"
                )
            if not is_store(self.path):
                raise StoreError(
                    f"{str(self.path)!r} exists and is not a zarr store; refusing to replace it"
                )

    # -- helpers
    def for_member(self, k: int) -> StoreWriter:
        """A writer for realisation ``k`` of this store (picklable: path and index only).

        When this writer resumes, the member writer resumes that member from its own
        checkpoint (or starts it afresh if it has none)."""
        return StoreWriter(
            self.path, member=int(k), resume=self.resume, flush_seconds=self.flush_seconds
        )

    @property
    def group(self):
        return self._group

    # -- hook methods
    @_timed
    def start(self, info: RunInfo) -> None:
        try:
            self._start(info)
        except OSError as exc:
            raise StoreError(f"cannot write run store {str(self.path)!r}: {exc}") from exc

    @_uninterrupted
    def _start(self, info: RunInfo) -> None:
        import zarr

        self.info = info
        resume = self.resume
        if self.member is not None:
            root = zarr.open_group(str(self.path), mode="a", zarr_format=3)
            members = _require_group(root, "members")  # realisations start it at once
            name = str(self.member)
            if resume and name in members and _current_slot(members[name]) is not None:
                g = members[name]
            else:
                resume = False
                if name in members:
                    del members[name]
                g = members.create_group(name)
        elif resume:
            g = _open_root(self.path, "r+")
        else:
            g = zarr.open_group(str(self.path), mode="w", zarr_format=3)
        self._group = g
        if resume:
            self._start_resumed(g, info)
            return
        scene = _json(info.scene)
        g.update_attributes(
            {
                "schema": SCHEMA,
                "granflow_version": _version(),
                "solver": info.solver,
                "scene": scene,
                "status": "running",
                "message": "",
                "started": _now(),
                "finished": "",
                "profile_strains": _json(list(info.profile_strains)),
                "extra_series": list(info.extra_series),
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "n_records": 0,
                "n_profiles": 0,
            }
        )
        sg = g.create_group("series")
        units = {**SERIES_UNITS, **dict(info.extra_units)}
        for name in (*SERIES, *info.extra_series):
            self._series[name] = _create_series(sg, name, units.get(name, "dimensionless"))
        dim = int(info.scene.get("dimension", 2)) if isinstance(info.scene, Mapping) else 2
        self._series["P_ext"] = _create_series(sg, "P_ext", pressure_units(dim))
        pg = g.create_group("profiles")
        n = int(info.profile_length)
        self._profile_arrays["strain"] = pg.create_array(
            "strain",
            shape=(0,),
            chunks=(64,),
            dtype="f8",
            fill_value=np.nan,
            dimension_names=("profile",),
            attributes={"units": "dimensionless"},
        )
        for field in PROFILE_FIELDS:
            self._profile_arrays[field] = pg.create_array(
                field,
                shape=(0, n),
                chunks=(1, max(n, 1)),
                dtype="f8",
                fill_value=np.nan,
                dimension_names=("profile", "cell"),
                attributes={"units": "dimensionless"},
            )
        self._last_flush = time.perf_counter()

    def _start_resumed(self, g, info: RunInfo) -> None:
        self.info = info
        ck = _current_slot(g)
        if ck is None and "members" not in g:
            raise StoreError(f"run store {str(self.path)!r} has no checkpoint to resume from")
        # a realisations root without its own checkpoint: its series are the members' mean
        n_rec = int(ck.attrs.get("n_records", 0)) if ck is not None else 0
        n_prof = int(ck.attrs.get("n_profiles", 0)) if ck is not None else 0
        # the counts first (a kill during the resizes leaves the store read as resumed)
        g.update_attributes({"n_records": n_rec, "n_profiles": n_prof})
        sg = g.require_group("series")
        pg = g.require_group("profiles")
        for name in sg.array_keys():
            arr = sg[name]
            arr.resize((n_rec,))
            self._series[name] = arr
        for name in pg.array_keys():
            arr = pg[name]
            arr.resize((n_prof, *arr.shape[1:]))
            self._profile_arrays[name] = arr
        self._n_written = n_rec
        self._n_profiles = n_prof
        attrs = dict(g.attrs)
        g.update_attributes(
            {
                "status": "running",
                "message": "",
                "finished": "",
                "resumed": int(attrs.get("resumed", 0)) + 1,
                "pid": os.getpid(),
                "host": socket.gethostname(),
            }
        )
        self._last_flush = time.perf_counter()

    @_timed
    def record(self, rec: Mapping[str, float]) -> None:
        self._buffer.append(rec)
        if time.perf_counter() - self._last_flush >= self.flush_seconds:
            self._flush()

    @_timed
    def profile(self, prof: ProfileRecord) -> None:
        pa = self._profile_arrays
        k = self._n_profiles
        n = pa["phi"].shape[1]
        writes = [(pa["strain"], (k + 1,), slice(k, k + 1), np.array([float(prof.strain)]))]
        for field in PROFILE_FIELDS:
            row = np.asarray(getattr(prof, field), dtype=float).ravel()
            if row.size > n:
                raise StoreError(
                    f"profile '{field}' has {row.size} points, more than the "
                    f"profile_length {n} the solver announced"
                )
            padded = np.full((1, n), np.nan)
            padded[0, : row.size] = row
            writes.append((pa[field], (k + 1, n), (slice(k, k + 1), slice(None)), padded))
        self._flush(writes, n_profiles=k + 1)  # the records so far and the profile, in one batch

    @_timed
    @_uninterrupted
    def checkpoint(self, state: Mapping[str, Any]) -> None:
        """Replace the checkpoint with ``state`` (arrays and scalars), safely.

        The new state goes to the slot not in use; only when it is complete does the
        ``checkpoint`` group's ``current`` attribute switch to it, so a kill at any moment
        leaves the previous checkpoint readable. The numbers of records and profiles written
        so far are kept with it (a resumed run drops what came after).
        """
        self._flush()
        ck = self._group.require_group("checkpoint")
        cur = ck.attrs.get("current")
        slot = "b" if cur == "a" else "a"
        if slot in ck:
            del ck[slot]
        sg = ck.create_group(slot)
        scalars: dict[str, Any] = {}
        for key, value in state.items():
            if isinstance(value, (np.ndarray, np.generic)):
                a = np.asarray(value)
                arr = sg.create_array(
                    key,
                    shape=a.shape,
                    dtype=a.dtype,
                    chunks=tuple(max(1, n) for n in a.shape),
                    dimension_names=tuple(f"{key}_{i}" for i in range(a.ndim)),
                    attributes={"units": "engine units"},
                )
                arr[...] = a
            else:
                try:
                    import json

                    json.dumps(value, allow_nan=False)
                except (TypeError, ValueError):
                    raise StoreError(
                        f"checkpoint value {key!r} is neither a numpy array nor a plain JSON "
                        f"value: {type(value).__name__}"
                    ) from None
                scalars[key] = value
        seq = int(ck.attrs.get("sequence", 0)) + 1
        sg.update_attributes(
            {
                "scalars": scalars,
                "sequence": seq,
                "n_records": self._n_written,
                "n_profiles": self._n_profiles,
                "written": _now(),
                "complete": True,
            }
        )
        ck.update_attributes({"current": slot, "sequence": seq})

    @_timed
    @_uninterrupted
    def keep_state(self, strain: float, state: Mapping[str, Any]) -> None:
        """Keep a restart state for good in ``states/`` (:func:`granflow.states.write_state`;
        never replaced by later checkpoints): what ``particles.start_from`` branches from."""
        from granflow import states

        states.write_state(self._group, strain, dict(state), {"written": _now()})

    @_uninterrupted
    def finish(self, status: str, message: str = "") -> None:
        if self._group is None or self._finished:
            return
        t0 = time.perf_counter()
        try:
            self._flush()
        except Exception as exc:  # keep going: the status must be written
            message = f"{message}; the last records could not be written: {exc}".lstrip("; ")
        self.seconds += time.perf_counter() - t0
        attrs = {
            "status": status if status in STATUSES else "failed",
            "message": str(message),
            "finished": _now(),
            "store_seconds": self.seconds,
            **_json(self.extra_attrs),
        }
        self._group.update_attributes(attrs)
        if self.member is None and "members" in self._group:
            write_member_mean(self.path)
        self._finished = True

    def flush(self) -> None:
        """Write the buffered records now."""
        self._flush()

    @_uninterrupted
    def _flush(self, more: list | None = None, n_profiles: int | None = None) -> None:
        """Write the buffered records (and the profile writes ``more``), then the counts
        ``n_records`` / ``n_profiles`` that make them visible to :func:`open_run`."""
        self._last_flush = time.perf_counter()
        if self._group is None or (not self._buffer and not more):
            return
        rows = self._buffer
        n0 = self._n_written
        n1 = n0 + len(rows)
        writes = list(more or [])
        if rows:
            for name in rows[0]:
                if name not in self._series and name not in self._warned:
                    import warnings

                    self._warned.add(name)
                    warnings.warn(
                        f"granflow: series {name!r} was not announced in RunInfo.extra_series "
                        "and is not stored",
                        UserWarning,
                        stacklevel=3,
                    )
            cols = {
                name: np.array([float(r.get(name, np.nan)) for r in rows])
                for name in self._series
                if name != "P_ext"
            }
            if "P_ext" in self._series:
                cols["P_ext"] = external_pressure(self.info.scene, cols.get("J_ext", np.nan))
            writes += [
                (self._series[name], (n1,), slice(n0, n1), values) for name, values in cols.items()
            ]
        _write_all(writes)
        counts = {"n_records": n1} if rows else {}
        if n_profiles is not None:
            counts["n_profiles"] = n_profiles
        self._group.update_attributes(counts)  # now the write is visible to open_run
        self._n_written = n1
        self._buffer = []
        if n_profiles is not None:
            self._n_profiles = n_profiles


def _write_all(writes) -> None:
    """Grow each array to its new shape and write its block: ``(array, shape, sel, values)``.

    Resize-then-write is idempotent, so an interrupted batch can simply be repeated. The
    writes go concurrently through zarr's asynchronous API (about 5x faster than one after
    the other for a dozen small arrays); the plain synchronous calls are the fallback.
    """
    try:
        import asyncio

        from zarr.core.sync import sync

        async_arrays = [w[0]._async_array for w in writes]
    except (ImportError, AttributeError):  # pragma: no cover - another zarr 3 layout
        async_arrays = None
    if async_arrays is not None:

        async def one(a, shape, sel, values):
            if tuple(a.shape) != tuple(shape):
                await a.resize(shape)
            await a.setitem(sel, values)

        async def every():
            await asyncio.gather(
                *(one(a, *w[1:]) for a, w in zip(async_arrays, writes, strict=True))
            )

        sync(every())
        return
    for arr, shape, sel, values in writes:  # pragma: no cover
        if tuple(arr.shape) != tuple(shape):
            arr.resize(shape)
        arr[sel] = values


# ----------------------------------------------------------------------------- checkpoints


def _current_slot(group):
    if "checkpoint" not in group:
        return None
    ck = group["checkpoint"]
    cur = ck.attrs.get("current")
    if cur in ("a", "b") and cur in ck:
        slot = ck[cur]
        if slot.attrs.get("complete"):
            return slot
    # fall back to the newest complete slot
    best = None
    for name in ("a", "b"):
        if name in ck:
            slot = ck[name]
            if slot.attrs.get("complete") and (
                best is None or slot.attrs.get("sequence", 0) > best.attrs.get("sequence", 0)
            ):
                best = slot
    return best


def read_checkpoint(group) -> dict[str, Any] | None:
    """The last complete checkpoint of a store group: arrays and scalars, or None."""
    slot = _current_slot(group)
    if slot is None:
        return None
    out: dict[str, Any] = dict(slot.attrs.get("scalars", {}))
    for name in slot.array_keys():
        a = slot[name]
        out[name] = a[()] if a.ndim == 0 else a[...]
    return out


# ----------------------------------------------------------------------------- realisations


def _aligned(members: list[dict[str, np.ndarray]], names) -> dict[str, np.ndarray] | None:
    """Member series stacked on a common strain axis: the shortest member's strains.

    Members whose strains agree with it (to 1e-9 relative) are taken as they are; others are
    interpolated linearly in strain (they must be increasing).
    """
    lengths = [len(m.get("strain", ())) for m in members]
    if not members or min(lengths) == 0:
        return None
    ref_k = int(np.argmin(lengths))
    ref = members[ref_k]["strain"]
    n = ref.size
    stacked = {}
    for name in names:
        rows = []
        for m in members:
            values = m.get(name)
            if values is None:
                rows.append(np.full(n, np.nan))
                continue
            s = m["strain"]
            if np.allclose(s[:n], ref, rtol=1e-9, atol=1e-12):
                rows.append(values[:n])
            elif np.all(np.diff(s) >= 0):
                rows.append(np.interp(ref, s, values))
            else:
                rows.append(np.full(n, np.nan))
        stacked[name] = np.vstack(rows)
    return stacked


def _mean_stderr(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over axis 0, ignoring NaN (NaN where undefined)."""
    ok = np.isfinite(x)
    n = ok.sum(axis=0)
    filled = np.where(ok, x, 0.0)
    mean = np.full(x.shape[1:], np.nan)
    np.divide(filled.sum(axis=0), n, out=mean, where=n > 0)
    dev = np.where(ok, x - np.where(np.isfinite(mean), mean, 0.0), 0.0)
    var = np.full(x.shape[1:], np.nan)
    np.divide((dev**2).sum(axis=0), n - 1, out=var, where=n > 1)
    stderr = np.full(x.shape[1:], np.nan)
    np.divide(np.sqrt(np.where(n > 1, var, 0.0)), np.sqrt(n), out=stderr, where=n > 1)
    return mean, stderr


def write_member_mean(path) -> int:
    """Write (or refresh) the root ``series/`` and ``series_stderr/`` of a realisations store.

    The mean and the standard error (``std(ddof=1)/sqrt(n)``) over the members in
    ``members/<k>/``, on the strains of the shortest member (so it can be called while the
    members are still running); profiles are averaged too (``profiles/`` and
    ``profiles_stderr/``) at the profile strains every member has, each member's profile
    interpolated onto the first member's ``y_over_a``. Returns the number of members.
    """
    g = _open_root(path, "r+")
    if "members" not in g:
        raise StoreError(f"run store {str(path)!r} has no members/ to average")
    runs = [Run.from_group(g["members"][k], f"{path}/members/{k}") for k in _member_keys(g)]
    runs = [r for r in runs if r.series]
    if not runs:
        return 0
    names = [n for n in runs[0].series if n != "strain"]
    units = runs[0].units
    stacked = _aligned([r.series for r in runs], names)
    if stacked is None:
        return len(runs)
    ref = min((r.series["strain"] for r in runs), key=len)
    for group_name in ("series", "series_stderr"):
        if group_name in g:
            del g[group_name]
    sg = g.create_group("series")
    eg = g.create_group("series_stderr")
    a = _create_series(sg, "strain", "dimensionless")
    a.resize(ref.shape)
    a[:] = ref
    for name in names:
        mean, err = _mean_stderr(stacked[name])
        u = units.get(name, "dimensionless")
        for grp, values in ((sg, mean), (eg, err)):
            arr = _create_series(grp, name, u)
            arr.resize(values.shape)
            arr[:] = values
    _write_profile_mean(g, runs)
    attrs = dict(runs[0].attrs)
    statuses = [r.status for r in runs]
    n_profiles = g["profiles"]["strain"].shape[0] if "profiles" in g else 0
    root_update = {
        "members": len(runs),
        "member_statuses": statuses,
        "n_records": int(ref.size),
        "n_profiles": int(n_profiles),
    }
    if "schema" not in g.attrs:
        for key in ("schema", "granflow_version", "solver", "scene", "started"):
            root_update[key] = attrs.get(key, "")
        root_update["status"] = "running"
        root_update["message"] = ""
        root_update["finished"] = ""
    g.update_attributes(root_update)
    return len(runs)


def _write_profile_mean(g, runs: list[Run]) -> None:
    for name in ("profiles", "profiles_stderr"):
        if name in g:
            del g[name]
    profs = [r.profiles for r in runs]
    if any(not p or p["strain"].size == 0 for p in profs):
        return
    common = [
        s for s in profs[0]["strain"] if all(np.any(np.isclose(p["strain"], s)) for p in profs)
    ]
    if not common:
        return
    y0 = profs[0]["y_over_a"]
    rows = {"y_over_a": [], "phi": [], "Pp_over_Pext": []}
    errs = {"phi": [], "Pp_over_Pext": []}
    for s in common:
        k0 = int(np.argmin(np.abs(profs[0]["strain"] - s)))
        y = y0[k0]
        stack = {f: [] for f in ("phi", "Pp_over_Pext")}
        for p in profs:
            k = int(np.argmin(np.abs(p["strain"] - s)))
            yk = p["y_over_a"][k]
            ok = np.isfinite(yk)
            for f in stack:
                vals = p[f][k]
                if ok.sum() < 2:
                    stack[f].append(np.full(y.shape, np.nan))
                    continue
                yy, vv = yk[ok], vals[ok]
                order = np.argsort(yy)
                interp = np.interp(y, yy[order], vv[order], left=np.nan, right=np.nan)
                stack[f].append(np.where(np.isfinite(y), interp, np.nan))
        rows["y_over_a"].append(y)
        for f in stack:
            m, e = _mean_stderr(np.vstack(stack[f]))
            rows[f].append(m)
            errs[f].append(e)
    pg = g.create_group("profiles")
    eg = g.create_group("profiles_stderr")
    n = y0.shape[1]
    for grp, fields in ((pg, rows), (eg, errs)):
        st = grp.create_array(
            "strain",
            shape=(len(common),),
            dtype="f8",
            dimension_names=("profile",),
            attributes={"units": "dimensionless"},
        )
        st[:] = np.asarray(common, dtype=float)
        for f, values in fields.items():
            arr = grp.create_array(
                f,
                shape=(len(common), n),
                dtype="f8",
                fill_value=np.nan,
                dimension_names=("profile", "cell"),
                attributes={"units": "dimensionless"},
            )
            arr[...] = np.vstack(values)


def _member_keys(g) -> list[str]:
    if "members" not in g:
        return []
    keys = list(g["members"].group_keys())
    return sorted(keys, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))


# ----------------------------------------------------------------------------- reading


_COUNTS = {"series": "n_records", "profiles": "n_profiles"}


class Run:
    """A run read back from a store (:func:`open_run`) or kept in memory by the runner.

    Attributes
    ----------
    path : Path or None
        Where the store is (None for a run kept in memory).
    attrs : dict
        The store's group attributes (``schema``, ``solver``, ``scene``, ``status`` ...).
    series : dict of str to ndarray
        The ``series/`` arrays, one entry per record (``strain`` since the step, ``J_ext``,
        ``H_over_a``, ... and ``P_ext`` in N/m (2D) or Pa (3D)).
    series_stderr : dict of str to ndarray
        Standard errors of the series of a realisations store (empty otherwise).
    profiles : dict of str to ndarray
        ``strain [k]``, ``y_over_a [k, i]``, ``phi [k, i]``, ``Pp_over_Pext [k, i]``,
        NaN-padded rows (empty if none were recorded).
    units : dict of str to str
        The ``units`` attribute of each series.
    """

    def __init__(
        self,
        attrs: Mapping[str, Any],
        series: Mapping[str, np.ndarray] | None = None,
        profiles: Mapping[str, np.ndarray] | None = None,
        *,
        path=None,
        units: Mapping[str, str] | None = None,
        series_stderr: Mapping[str, np.ndarray] | None = None,
        group=None,
    ):
        self.path = Path(path) if path is not None else None
        self.attrs = dict(attrs)
        self._series = dict(series) if series is not None else None
        self._profiles = dict(profiles) if profiles is not None else None
        self._stderr = dict(series_stderr) if series_stderr is not None else None
        self._units = dict(units) if units is not None else None
        self._group = group
        self._members: list[Run] | None = None

    @classmethod
    def from_group(cls, group, path=None) -> Run:
        return cls(group.attrs.asdict(), path=path, group=group)

    # -- metadata
    @property
    def scene(self) -> dict[str, Any]:
        return dict(self.attrs.get("scene", {}))

    @property
    def status(self) -> str:
        return str(self.attrs.get("status", ""))

    @property
    def message(self) -> str:
        return str(self.attrs.get("message", ""))

    @property
    def solver(self) -> str:
        return str(self.attrs.get("solver", ""))

    @property
    def closure(self) -> str:
        return str(self.scene.get("closure", {}).get("law", ""))

    @property
    def label(self) -> str:
        """``"<solver>, <closure>"`` for a continuum run, ``"<solver>"`` for a particle run
        (its scene has a ``particles`` section; particles need no closure), plus the number
        of members of a realisations store."""
        particles = bool(self.scene.get("particles"))
        lab = f"{self.solver}, {self.closure}" if self.closure and not particles else self.solver
        n = self.attrs.get("members")
        return f"{lab} (mean of {n})" if n else lab

    # -- data
    def _read_group(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of group ``name``, cut to the rows every one of them has and, for
        ``series`` and ``profiles``, to the committed count (attributes ``n_records`` and
        ``n_profiles``): a kill in the middle of a write leaves some arrays longer than the
        others."""
        if self._group is None or name not in self._group:
            return {}
        g = self._group[name]
        arrays = {k: g[k] for k in sorted(g.array_keys())}
        if not arrays:
            return {}
        n = min((a.shape[0] for a in arrays.values() if a.ndim), default=0)
        committed = self.attrs.get(_COUNTS.get(name, ""))
        if isinstance(committed, int) and committed >= 0:
            n = min(n, committed)
        return {k: a[:n] if a.ndim else a[...] for k, a in arrays.items()}

    @property
    def series(self) -> dict[str, np.ndarray]:
        if self._series is None:
            self._series = self._read_group("series")
        return self._series

    @property
    def series_stderr(self) -> dict[str, np.ndarray]:
        if self._stderr is None:
            self._stderr = self._read_group("series_stderr")
        return self._stderr

    @property
    def profiles(self) -> dict[str, np.ndarray]:
        if self._profiles is None:
            self._profiles = self._read_group("profiles")
        return self._profiles

    @property
    def units(self) -> dict[str, str]:
        if self._units is None:
            if self._group is not None and "series" in self._group:
                g = self._group["series"]
                self._units = {k: str(g[k].attrs.get("units", "")) for k in g.array_keys()}
            else:
                self._units = {}
        return self._units

    @property
    def members(self) -> list[Run]:
        """The realisations of a realisations store (empty for a single run)."""
        if self._members is None:
            if self._group is None:
                self._members = []
            else:
                self._members = [
                    Run.from_group(
                        self._group["members"][k],
                        None if self.path is None else self.path / "members" / k,
                    )
                    for k in _member_keys(self._group)
                ]
        return self._members

    def checkpoint(self) -> dict[str, Any] | None:
        """The last complete checkpoint (arrays and scalars), or None."""
        if self._group is None:
            return None
        return read_checkpoint(self._group)

    def at_strain(self, name: str, strain: float) -> float:
        """Series ``name`` at ``strain``: the record there, else linear interpolation
        (NaN outside the recorded range)."""
        s = self.series.get("strain")
        v = self.series.get(name)
        if s is None or v is None or s.size == 0:
            return math.nan
        hit = np.flatnonzero(s == strain)
        if hit.size:
            return float(v[hit[-1]])
        if not s.min() <= strain <= s.max():
            return math.nan
        order = np.argsort(s, kind="stable")
        return float(np.interp(strain, s[order], v[order]))

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "<memory>"
        n = len(self.series.get("strain", ()))
        return f"<granflow Run {where}: {self.label}, {self.status}, {n} records>"


def open_run(path) -> Run:
    """Open a granflow run store for reading.

    Raises :class:`StoreError` (a :class:`~granflow.errors.GranflowError`) when ``path`` does
    not exist or is not a granflow run store.
    """
    import zarr

    p = Path(path)
    if not p.exists():
        raise StoreError(f"run store {str(path)!r} does not exist")
    if not is_store(p):
        raise StoreError(f"{str(path)!r} is not a granflow run store (not a zarr group)")
    try:
        g = zarr.open_group(str(p), mode="r")
    except Exception as exc:
        raise StoreError(f"{str(path)!r} cannot be opened as a zarr group: {exc}") from None
    schema = g.attrs.get("schema")
    if schema is None:
        raise StoreError(f"{str(path)!r} is a zarr group but not a granflow run (no 'schema')")
    if not str(schema).startswith("granflow-run/"):
        raise StoreError(f"{str(path)!r} has schema {schema!r}, not a granflow run store")
    if str(schema) != SCHEMA:
        raise StoreError(f"{str(path)!r} has schema {schema!r}; this granflow reads {SCHEMA}")
    return Run.from_group(g, p)
