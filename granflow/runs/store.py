"""The zarr run store, schema ``granflow-run/1``, and :func:`open_run` to read it back.

Layout of a store (zarr v3, readable with plain ``zarr`` or ``xarray.open_zarr``)::

    RUN.zarr/                  group attrs: schema, granflow_version, solver, scene (resolved,
                               plain JSON), scene_digest, status, message, started, finished,
                               n_records, n_profiles, pid, host, writer_token, ...
      series/<name>  [record]  one entry per record: the SERIES of granflow.runs.hooks, the
                               solver's extra series, and P_ext (force per length in 2D, N/m;
                               pressure in 3D, Pa)
      profiles/strain [profile], y_over_a / phi / Pp_over_Pext [profile, cell] (NaN-padded)
      checkpoint/              two slots ``a`` and ``b``; attr ``current`` names the last
                               complete one (a kill while writing leaves the other usable)
      members/<k>/             realisations, each a run store of the same schema; the root's
                               series/ then holds their mean and series_stderr/ the standard
                               error (:func:`write_member_mean`)
    RUN.zarr.lock              while a writer has the store (:mod:`granflow.runs.lock`)

Every array has ``dimension_names`` and a ``units`` attribute. ``series/`` and ``profiles/``
carry zarr's consolidated metadata (their arrays' shapes in the group's own ``zarr.json``),
so a reader sees all their shapes at once.

What a reader sees while a store is written, or after its writer was killed, is set by the
commit protocol of :mod:`granflow.runs.writer`: every row a reader can see is whole, and the
root attributes ``n_records`` / ``n_profiles`` are the rows every array has
(:func:`open_run` reads only those).

Status: the stored ``status`` is one of ``running``, ``complete``, ``failed``,
``interrupted``. :attr:`Run.status` tells a live writer from a dead one: a store whose stored
status is ``running`` reads ``killed`` when its writer is known to be gone (its process is
dead, on this host) and ``stale`` when it is presumed gone (another host's writer without a
heartbeat for an hour, or a writer without a lock); :attr:`Run.stored_status` is what the
store says.

Writing is :class:`~granflow.runs.writer.StoreWriter` (importable from here too).
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granflow.errors import GranflowError

SCHEMA = "granflow-run/1"
STATUSES = ("running", "complete", "failed", "interrupted")
PROFILE_FIELDS = ("y_over_a", "phi", "Pp_over_Pext")
SERIES_CHUNK = 1024


class StoreError(GranflowError):
    """A run store is missing, is not a granflow run, or cannot be written."""


#: what :attr:`Run.status` says of a stored ``running`` whose writer is gone (never stored)
DERIVED_STATUSES = ("killed", "stale")


def scene_digest(scene: Any) -> str:
    """``sha256:<hex>`` of the resolved scene as stored (canonical JSON): written when a run
    starts, checked before it is resumed (an edited scene does not resume)."""
    text = json.dumps(_json(scene), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _count(attrs: Mapping[str, Any], key: str, where: str) -> int:
    """A committed count attribute (``n_records``, ``n_profiles``; 0 when absent)."""
    value = attrs.get(key, 0)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise StoreError(
            f"run store {where!r}: attribute {key!r} should be a count (an integer >= 0), "
            f"found {value!r}"
        )
    return value


def _unreadable(where: str, name: str, exc: BaseException) -> StoreError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return StoreError(
        f"run store {where!r}: {name} cannot be read (a truncated or corrupt chunk or "
        f"metadata file?): {type(exc).__name__}: {text}"
    )


# the writer's names, importable from here as before the writer had its own module
_WRITER_NAMES = (
    "StoreWriter",
    "write_member_mean",
    "_write_all",
    "_write_data",
    "_signals_deferred",
    "_uninterrupted",
    "_timed",
    "_aligned",
    "_mean_stderr",
    "_write_profile_mean",
)


def __getattr__(name: str):
    if name in _WRITER_NAMES:
        from granflow.runs import writer

        return getattr(writer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    """A ``series/`` array: chunks of :data:`SERIES_CHUNK` records, stored uncompressed (a
    chunk is the raw values, so a flush writes its new rows into the chunk file in place)."""
    return group.create_array(
        name,
        shape=(0,),
        chunks=(SERIES_CHUNK,),
        dtype=dtype,
        fill_value=np.nan,
        compressors=None,
        dimension_names=("record",),
        attributes={"units": units},
        overwrite=True,
    )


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


def _where(group) -> str:
    try:
        sp = group.store_path
        root = getattr(sp.store, "root", None)
        return str(Path(root) / sp.path) if root is not None else str(sp)
    except AttributeError:
        return "<store>"


def read_checkpoint(group, where: str | None = None) -> dict[str, Any] | None:
    """The last complete checkpoint of a store group: arrays and scalars, or None.

    Raises :class:`StoreError` (one line) when the checkpoint cannot be read."""
    try:
        slot = _current_slot(group)
        if slot is None:
            return None
        scalars = slot.attrs.get("scalars", {})
        out: dict[str, Any] = dict(scalars) if isinstance(scalars, Mapping) else {}
        for name in slot.array_keys():
            a = slot[name]
            out[name] = a[()] if a.ndim == 0 else a[...]
    except Exception as exc:
        raise _unreadable(where or _where(group), "its checkpoint", exc) from None
    return out


def _member_keys(g) -> list[str]:
    if "members" not in g:
        return []
    keys = list(g["members"].group_keys())
    return sorted(keys, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))


# ----------------------------------------------------------------------------- reading


_COUNTS = {"series": "n_records", "profiles": "n_profiles"}


def _check_attrs(attrs: Mapping[str, Any], where: str) -> None:
    """The attributes a reader relies on have the types the schema gives them."""
    scene = attrs.get("scene", {})
    if not isinstance(scene, Mapping):
        from granflow.errors import shorten

        raise StoreError(
            f"run store {where!r}: attribute 'scene' should be a table (the resolved scene), "
            f"found {type(scene).__name__} {shorten(scene, 60)}"
        )
    status = attrs.get("status", "")
    if status != "" and status not in STATUSES:
        raise StoreError(
            f"run store {where!r}: attribute 'status' should be one of {', '.join(STATUSES)}, "
            f"found {status!r}"
        )
    for key in _COUNTS.values():
        if key in attrs:
            _count(attrs, key, where)


class Run:
    """A run read back from a store (:func:`open_run`) or kept in memory by the runner.

    Attributes
    ----------
    path : Path or None
        Where the store is (None for a run kept in memory).
    attrs : dict
        The store's group attributes (``schema``, ``solver``, ``scene``, ``status`` ...).
    status : str
        ``running``, ``complete``, ``failed``, ``interrupted`` as stored, or, for a stored
        ``running`` whose writer is gone, ``killed`` or ``stale`` (see :attr:`status`).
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

    Reading an array that cannot be decoded (a truncated or corrupt chunk) raises
    :class:`StoreError` naming the store and the array.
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
        root=None,
    ):
        self.path = Path(path) if path is not None else None
        self.attrs = dict(attrs)
        self._series = dict(series) if series is not None else None
        self._profiles = dict(profiles) if profiles is not None else None
        self._stderr = dict(series_stderr) if series_stderr is not None else None
        self._units = dict(units) if units is not None else None
        self._group = group
        self._members: list[Run] | None = None
        # the store whose lock covers this run (a realisation's is its root's)
        self._root = Path(root) if root is not None else self.path

    @classmethod
    def from_group(cls, group, path=None, root=None) -> Run:
        return cls(group.attrs.asdict(), path=path, group=group, root=root)

    @property
    def _where(self) -> str:
        return str(self.path) if self.path is not None else "<memory>"

    # -- metadata
    @property
    def scene(self) -> dict[str, Any]:
        scene = self.attrs.get("scene", {})
        return dict(scene) if isinstance(scene, Mapping) else {}

    @property
    def stored_status(self) -> str:
        """The status the store holds: ``running``, ``complete``, ``failed``, ``interrupted``."""
        return str(self.attrs.get("status", ""))

    @property
    def status(self) -> str:
        """The stored status, except that a stored ``running`` whose writer is gone reads
        ``killed`` (its process is known to be dead: on this host, or this very process's
        writer that went away) or ``stale`` (presumed dead: another host's writer whose
        heartbeat is older than :data:`granflow.runs.lock.STALE_SECONDS`, or a store left
        ``running`` without the lock of its writer)."""
        stored = self.stored_status
        if stored != "running" or self._root is None or self._group is None:
            return stored
        return self._writer_status()

    def _writer_status(self) -> str:
        from granflow.runs import lock

        state, _ = lock.writer_state(self._root)
        if state == lock.LIVE:
            return "running"
        now = self._status_on_disk()  # the writer may have finished since attrs were read
        if now not in ("", "running"):
            return now
        if state == lock.DEAD:
            return "killed"
        if state == lock.STALE:
            return "stale"
        attrs = self.attrs
        pid, host = attrs.get("pid"), attrs.get("host")
        here = host in (None, lock.host_name())
        if attrs.get("writer_token"):
            # written by a granflow that locks its stores: running without a lock means its
            # writer went away without writing a final status
            return "killed" if here and not lock.pid_alive(pid) else "stale"
        # a store of a granflow before locks: from its writer's pid and host
        if here:
            alive = lock.pid_alive(pid) and pid != os.getpid()
            return "running" if alive else "killed"
        age = self._age_on_disk()
        return "stale" if age is not None and age > lock.STALE_SECONDS else "running"

    def _status_on_disk(self) -> str:
        try:
            with open(self.path / "zarr.json", "rb") as f:
                status = json.load(f).get("attributes", {}).get("status", "")
            return status if isinstance(status, str) else ""
        except (OSError, ValueError, AttributeError, TypeError):
            return ""

    def _age_on_disk(self) -> float | None:
        import time

        try:
            return time.time() - os.stat(self.path / "zarr.json").st_mtime
        except OSError:
            return None

    @property
    def message(self) -> str:
        return str(self.attrs.get("message", ""))

    @property
    def solver(self) -> str:
        return str(self.attrs.get("solver", ""))

    @property
    def closure(self) -> str:
        closure = self.scene.get("closure", {})
        return str(closure.get("law", "")) if isinstance(closure, Mapping) else ""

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
        ``n_profiles``): the rows of a write that was not committed are not read."""
        if self._group is None:
            return {}
        try:
            if name not in self._group:
                return {}
            g = self._group[name]
            arrays = {k: g[k] for k in sorted(g.array_keys())}
        except Exception as exc:
            raise _unreadable(self._where, f"group {name}/", exc) from None
        if not arrays:
            return {}
        n = min((a.shape[0] for a in arrays.values() if a.ndim), default=0)
        committed = self.attrs.get(_COUNTS.get(name, ""))
        if isinstance(committed, int) and committed >= 0:
            n = min(n, committed)
        out = {}
        for k, a in arrays.items():
            try:
                out[k] = a[:n] if a.ndim else a[...]
            except Exception as exc:
                raise _unreadable(self._where, f"{name}/{k}", exc) from None
        return out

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
            try:
                if self._group is not None and "series" in self._group:
                    g = self._group["series"]
                    self._units = {k: str(g[k].attrs.get("units", "")) for k in g.array_keys()}
                else:
                    self._units = {}
            except Exception as exc:
                raise _unreadable(self._where, "group series/", exc) from None
        return self._units

    @property
    def members(self) -> list[Run]:
        """The realisations of a realisations store (empty for a single run)."""
        if self._members is None:
            if self._group is None:
                self._members = []
            else:
                members = []
                try:
                    keys = _member_keys(self._group)
                    groups = [(k, self._group["members"][k]) for k in keys]
                except Exception as exc:
                    raise _unreadable(self._where, "group members/", exc) from None
                for k, mg in groups:
                    path = None if self.path is None else self.path / "members" / k
                    attrs = mg.attrs.asdict()
                    _check_attrs(attrs, f"{self._where}/members/{k}")
                    members.append(Run(attrs, path=path, group=mg, root=self._root))
                self._members = members
        return self._members

    def checkpoint(self) -> dict[str, Any] | None:
        """The last complete checkpoint (arrays and scalars), or None."""
        if self._group is None:
            return None
        return read_checkpoint(self._group, self._where)

    @property
    def snapshot_strains(self) -> list[float]:
        """Strains of the particle snapshots this run keeps (``snapshots/``; a realisations
        store keeps them per member: ``run.members[k].snapshot_strains``)."""
        from granflow.runs.snapshots import snapshot_strains

        return snapshot_strains(self._group)

    def snapshot(self, strain: float) -> dict[str, Any]:
        """The particle snapshot at ``strain``: its arrays (``position``, ``radius``,
        ``species``, ``velocity``, ...), attributes and ``units``
        (:func:`granflow.runs.snapshots.read_snapshot`)."""
        from granflow.runs.snapshots import read_snapshot

        members = len(self.members) if self._group is not None else 0
        return read_snapshot(self._group, strain, self._where, members)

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
    not exist or is not a granflow run store, or when its attributes are not those of the
    schema (a ``scene`` that is not a table, an unknown ``status``).
    """
    import zarr

    p = Path(path)
    if not p.exists():
        raise StoreError(f"run store {str(path)!r} does not exist")
    if not is_store(p):
        raise StoreError(f"{str(path)!r} is not a granflow run store (not a zarr group)")
    try:
        g = zarr.open_group(str(p), mode="r")
        attrs = g.attrs.asdict()
    except Exception as exc:
        text = " ".join(str(exc).split())
        raise StoreError(f"{str(path)!r} cannot be opened as a zarr group: {text}") from None
    schema = attrs.get("schema")
    if schema is None:
        raise StoreError(f"{str(path)!r} is a zarr group but not a granflow run (no 'schema')")
    if not str(schema).startswith("granflow-run/"):
        raise StoreError(f"{str(path)!r} has schema {schema!r}, not a granflow run store")
    if str(schema) != SCHEMA:
        raise StoreError(f"{str(path)!r} has schema {schema!r}; this granflow reads {SCHEMA}")
    _check_attrs(attrs, str(path))
    return Run(attrs, path=p, group=g)


# ----------------------------------------------------------------------------- resuming


def resume_point(path) -> tuple[Run, dict[str, Any]]:
    """The stored run at ``path`` and the checkpoint to resume it from (for a store with
    realisations also ``members`` and ``member_status``, dicts by member index of each
    stored member's checkpoint and stored status). Raises :class:`StoreError` for a complete
    run or one without a checkpoint."""
    stored = open_run(path)
    where = str(path)
    if stored.stored_status == "complete":
        raise StoreError(f"run store {where!r} is complete: there is nothing to resume")
    checkpoint = stored.checkpoint()
    if stored.members:
        # realisations: each member resumes from its own checkpoint (None: from the start)
        checkpoint = dict(checkpoint or {})
        index = [int(m.path.name) for m in stored.members if m.path.name.isdigit()]
        members = [m for m in stored.members if m.path.name.isdigit()]
        checkpoint["members"] = {k: m.checkpoint() for k, m in zip(index, members)}
        checkpoint["member_status"] = {k: m.stored_status for k, m in zip(index, members)}
        if len(checkpoint) == 2 and all(c is None for c in checkpoint["members"].values()):
            checkpoint = None
    if checkpoint is None:
        raise StoreError(f"run store {where!r} has no checkpoint to resume from")
    return stored, checkpoint


def check_intact(run: Run) -> None:
    """Refuse (:class:`StoreError`, one line) to resume a store that is not as its writer
    left it: a scene that does not match the digest written when the run started, a missing
    ``series/`` or ``profiles/``, arrays shorter than the committed counts, or an array or
    checkpoint that cannot be read."""
    checks = [(run, run._where)]
    for m in run.members:
        checks.append((m, f"{run._where}/members/{m.path.name}"))
    for r, where in checks:
        digest = r.attrs.get("scene_digest")
        if digest and digest != scene_digest(r.attrs.get("scene")):
            raise StoreError(
                f"cannot resume run store {where!r}: its scene does not match the digest "
                "written when the run started (the scene was edited since); start a new run "
                "with the edited scene instead"
            )
        g = r._group
        member_not_started = r is not run and "series" not in g and _current_slot(g) is None
        if member_not_started:
            continue  # (written again from its start)
        missing = [name for name in ("series", "profiles") if name not in g]
        if missing:
            raise StoreError(
                f"cannot resume run store {where!r}: expected the group "
                f"{', '.join(m + '/' for m in missing)} of its records, found none"
            )
        try:
            for name, key in _COUNTS.items():
                committed = _count(r.attrs, key, where)
                values = r._read_group(name)
                short = {k: v.shape[0] for k, v in values.items() if v.shape[0] < committed}
                if short or (committed and not values):
                    got = ", ".join(f"{name}/{k} {n}" for k, n in short.items()) or "no array"
                    raise StoreError(
                        f"cannot resume run store {where!r}: expected {committed} rows in "
                        f"every {name}/ array ({key}), found {got}"
                    )
            if "strain" not in r.series and (r is not run or not run.members):
                raise StoreError(
                    f"cannot resume run store {where!r}: expected the array series/strain, "
                    f"found {', '.join(sorted(r.series)) or 'none'}"
                )
            r.checkpoint()
        except StoreError as exc:
            text = str(exc)
            if text.startswith("cannot resume"):
                raise
            raise StoreError(f"cannot resume: {text}") from None
