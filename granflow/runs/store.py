"""The zarr run store, schema ``granflow-run/1``, and :func:`open_run` to read it back.

Layout of a store (zarr v3, readable with plain ``zarr`` or ``xarray.open_zarr``)::

    RUN.zarr/                  group attrs: schema, granflow_version, solver, scene (resolved,
                               plain JSON), scene_digest, status, message, started, finished,
                               n_records, n_profiles, pid, host, writer_token, ...
      series/<name>  [strain]  one entry per record: the SERIES of granflow.hooks, the
                               solver's extra series, and P_ext (force per length in 2D, N/m;
                               pressure in 3D, Pa)
      profiles/strain [strain], y_over_a / phi / Pp_over_Pext [strain, cell] (NaN-padded)
      checkpoint/              two slots ``a`` and ``b``; attr ``current`` names the last
                               complete one (a kill while writing leaves the other usable)
      members/<k>/             realisations, each a run store of the same schema; the root's
                               series/ then holds their mean and series_stderr/ the standard
                               error (:func:`write_member_mean`)
    RUN.zarr.lock              while a writer has the store (:mod:`granflow.runs.lock`)

Every array has ``dimension_names``, a ``units`` attribute that pint parses (``dimensionless``,
``1``, ``N/m``, ``Pa``, ``s``; :func:`array_attrs`) and a ``long_name``. A value in engine units
(a time step in ``1/gammadot``, a velocity in ``a gammadot``) is a dimensionless number: its
``units`` is ``1`` and ``granflow_units`` names the scale (``1/shear_rate``, the scene's
quantities), which :meth:`Run.to_xarray` (``si=True``) applies. The series' dimension is
``strain`` (``series/strain`` is its coordinate for xarray), the profiles' ``strain`` and
``cell`` (older stores name them ``record`` and ``profile``).

``preshear/`` (particle runs; absent from older stores) holds the records of the pre-shear,
before the step, with strains relative to the step (negative, the last one 0): the approach
to the steady state the step starts from. :attr:`Run.series` never includes them
(:attr:`Run.preshear`, ``to_xarray(preshear=True)``).

Consolidated metadata: ``series/`` and ``profiles/`` carry their arrays' shapes in the group's
own ``zarr.json``, and the root's ``zarr.json`` carries the whole hierarchy (zarr's
``consolidated_metadata``, as ``zarr.consolidate_metadata`` writes it), rewritten by the writer
at every commit and after every checkpoint, snapshot and kept state, so ``xarray.open_zarr``
opens any group without a warning and sees whole rows; while realisations are written (by
other writers) the root has none (readers fall back to the nodes' own metadata), and it is
written when the run finishes. granflow's own readers never use the root's (they read every
node's own ``zarr.json``).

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
#: dimension names of new stores: the series' and the profiles' (strain is the coordinate)
SERIES_DIMS = ("strain",)
PROFILE_DIMS = ("strain", "cell")
#: the names of scene quantities an engine unit is made of (``units`` of older stores)
ENGINE_UNIT_NAMES = ("mean_radius", "shear_rate", "fluid_viscosity")

#: ``long_name`` of the arrays granflow writes (others: their name, underscores as spaces)
LONG_NAMES = {
    "strain": "shear strain since the step in J_ext",
    "J_ext": "imposed viscous number J_ext = eta_f gammadot / P_ext",
    "H_over_a": "layer height H / a",
    "phi_mean": "mean solid fraction of the layer",
    "Pp_bottom_over_Pext": "particle pressure at the bottom / P_ext",
    "Pp_mean_over_Pext": "depth-averaged particle pressure / P_ext",
    "tau_mean_over_Pext": "depth-averaged shear stress / P_ext",
    "P_ext": "imposed external pressure",
    "y_over_a": "height of the cell centre y / a",
    "phi": "solid fraction",
    "Pp_over_Pext": "particle pressure / P_ext",
    "dt": "time step",
    "max_overlap": "largest overlap / pair mean diameter since the last record",
    "stiffness": "normal contact stiffness",
    "Pp_top_over_Pext": "particle pressure at the top / P_ext",
    "wall_velocity": "vertical velocity of the top wall",
    "tau_virial_over_Pext": "depth-averaged stresslet shear stress / P_ext",
    "tau_top_pairs_over_Pext": "shear stress of the pair forces on the top wall / P_ext",
    "tau_bottom_over_Pext": "shear stress of the pair forces on the bottom wall / P_ext",
    "step": "step index",
    "steps": "accepted steps since the last record",
    "rejected_steps": "rejected steps since the last record",
    "newton_iterations": "Newton iterations since the last record",
    "bdf_order": "BDF order",
    "H_wall_over_a": "top-wall height / a",
    "solver_seconds": "wall time of the solver",
    "position": "particle position",
    "radius": "particle radius",
    "species": "particle species code",
    "velocity": "particle velocity",
    "angular_velocity": "particle angular velocity",
    "contact_force": "contact force per unit depth",
    "lubrication_force": "lubrication force per unit depth",
    "pressure_over_Pext": "particle pressure / P_ext",
}


def engine_units(units: str) -> bool:
    """Whether a units text is made of the scene's quantities (``1/shear_rate``,
    ``fluid_viscosity*shear_rate*mean_radius``): an engine unit, not a pint unit."""
    import re

    names = set(re.findall(r"[A-Za-z_]\w*", str(units)))
    return bool(names) and names <= set(ENGINE_UNIT_NAMES)


def array_attrs(name: str, units: str) -> dict[str, str]:
    """The attributes of a stored array: ``units`` that pint parses with its default registry
    (pint-xarray's ``quantify`` reads them), a ``long_name`` and, for a value in engine units,
    ``granflow_units`` (the scale, in the scene's quantities; ``units`` is then ``1``: the
    stored number is the value divided by that scale)."""
    u = str(units or "dimensionless").strip() or "dimensionless"
    long_name = LONG_NAMES.get(name, name.replace("_", " "))
    if engine_units(u):
        return {"units": "1", "granflow_units": u, "long_name": f"{long_name}, in {u}"}
    return {"units": u, "long_name": long_name}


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


# the writer's names (defined in granflow.runs.writer), also importable from here
_WRITER_NAMES = (
    "StoreWriter",
    "write_member_mean",
    "_write_all",
    "_write_data",
    "_signals_deferred",
    "_uninterrupted",
    "_timed",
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


# ----------------------------------------------------------------------------- writing


def _open_root(path, mode: str):
    """The store's root group, read from its own metadata (never the root's consolidated
    metadata, which may be behind the hierarchy while a run is written)."""
    import zarr

    try:
        return zarr.open_group(str(path), mode=mode, zarr_format=3, use_consolidated=False)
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


def _create_series(group, name: str, units: str, dtype: str = "f8", dims=SERIES_DIMS):
    """A ``series/`` array: chunks of :data:`SERIES_CHUNK` records, stored uncompressed (a
    chunk is the raw values, so a flush writes its new rows into the chunk file in place);
    ``dims``: its dimension name (an older store's ``("record",)`` when one is resumed)."""
    return group.create_array(
        name,
        shape=(0,),
        chunks=(SERIES_CHUNK,),
        dtype=dtype,
        fill_value=np.nan,
        compressors=None,
        dimension_names=tuple(dims),
        attributes=array_attrs(name, units),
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


_COUNTS = {"series": "n_records", "profiles": "n_profiles", "preshear": "n_preshear"}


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
        self._preshear: dict[str, np.ndarray] | None = None if group is not None else {}
        self._units = dict(units) if units is not None else None
        self._array_attrs: dict[str, dict[str, dict]] = {}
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
    def preshear(self) -> dict[str, np.ndarray]:
        """The records of the pre-shear (``preshear/``; particle runs, not older stores): the
        same names as :attr:`series`, ``strain`` relative to the step (negative, the last one
        0, at ``J_initial``). Empty for a run without one. Never part of :attr:`series`."""
        if self._preshear is None:
            self._preshear = self._read_group("preshear")
        return self._preshear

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

    # -- xarray, pandas, notebooks
    def attrs_of(self, group: str) -> dict[str, dict]:
        """The attributes of every array of ``group`` (``units``, ``long_name``, ...; for a
        run in memory: what the writer would store)."""
        if group not in self._array_attrs:
            out: dict[str, dict] = {}
            try:
                if self._group is not None and group in self._group:
                    g = self._group[group]
                    out = {k: dict(g[k].attrs.asdict()) for k in g.array_keys()}
            except Exception as exc:
                raise _unreadable(self._where, f"group {group}/", exc) from None
            if not out:
                names = (
                    getattr(self, group, {}) if group in _COUNTS or group == "series_stderr" else {}
                )
                units = self.units if group != "profiles" else {}
                out = {k: array_attrs(k, units.get(k, "dimensionless")) for k in names}
            self._array_attrs[group] = out
        return self._array_attrs[group]

    def to_xarray(self, *, preshear: bool = False, si: bool = False):
        """The run as an :class:`xarray.Dataset`.

        The series on the dimension coordinate ``strain`` (since the step), their standard
        errors as ``<name>_stderr`` (a realisations store), the profiles on
        ``profile_strain`` and ``cell``; every variable with its stored ``units`` (pint
        parses them: ``ds.pint.quantify()``) and ``long_name``; the run's metadata as
        attributes (``scene`` as JSON text).

        Parameters
        ----------
        preshear : bool
            Put the pre-shear records (negative strains, :attr:`preshear`) before the series
            on ``strain``; the variable ``preshear`` is then True on them.
        si : bool
            Turn values in engine units (``granflow_units``: ``dt`` in ``1/shear_rate``, ...)
            into SI units of the scene (``units`` then says which); others are unchanged.
        """
        import xarray as xr

        series = dict(self.series)
        attrs_s = self.attrs_of("series")
        strain = series.pop("strain", np.zeros(0))
        data_vars: dict[str, Any] = {}
        if preshear and self.preshear:
            pre = dict(self.preshear)
            pre_strain = pre.pop("strain")
            n_pre = pre_strain.size
            names = list(dict.fromkeys([*series, *pre]))

            def both(name):
                a = pre.get(name, np.full(n_pre, np.nan))
                b = series.get(name, np.full(strain.size, np.nan))
                return np.concatenate([a, b])

            series = {k: both(k) for k in names}
            strain = np.concatenate([pre_strain, strain])
            data_vars["preshear"] = (
                "strain",
                np.arange(strain.size) < n_pre,
                {"long_name": "a record of the pre-shear (before the step)"},
            )
        for name, values in series.items():
            data_vars[name] = self._var("strain", values, attrs_s.get(name, {}), si, name)
        stderr = self.series_stderr
        if stderr and not preshear:
            attrs_e = self.attrs_of("series_stderr")
            for name, values in stderr.items():
                if name == "strain" or values.shape != strain.shape:
                    continue
                var = self._var(
                    "strain", values, attrs_e.get(name, attrs_s.get(name, {})), si, name
                )
                var[2]["long_name"] = f"standard error of {var[2].get('long_name', name)}"
                data_vars[f"{name}_stderr"] = var
        coords: dict[str, Any] = {
            "strain": self._var("strain", strain, attrs_s.get("strain", {}), si, "strain")
        }
        prof = self.profiles
        if prof and "strain" in prof:
            attrs_p = self.attrs_of("profiles")
            coords["profile_strain"] = (
                "profile_strain",
                prof["strain"],
                {"units": "1", "long_name": "shear strain of the profile since the step"},
            )
            for name, values in prof.items():
                if name != "strain":
                    dims = ("profile_strain", "cell")
                    data_vars[f"profile_{name}"] = self._var(
                        dims, values, attrs_p.get(name, {}), si, name
                    )
        meta = {
            k: v
            for k, v in self.attrs.items()
            if k != "scene" and isinstance(v, (str, int, float, bool)) and not isinstance(v, dict)
        }
        meta["scene"] = json.dumps(self.scene)
        meta["status"] = self.status
        if self.path is not None:
            meta["source"] = str(self.path)
        return xr.Dataset(data_vars, coords=coords, attrs=meta)

    def _var(self, dims, values, stored: Mapping[str, Any], si: bool, name: str):
        """``(dims, values, attrs)`` of a variable of :meth:`to_xarray` (scaled to SI)."""
        a = {k: v for k, v in stored.items() if isinstance(v, (str, int, float))}
        if not a:
            a = array_attrs(name, "dimensionless")
        if si and a.get("granflow_units"):
            factor, unit = si_scale(str(a["granflow_units"]), self.scene)
            values = np.asarray(values) * factor
            a["units"] = unit
            a["long_name"] = str(a.get("long_name", name)).split(", in ")[0]
        return dims, values, a

    def to_dataframe(self, *, preshear: bool = False, si: bool = False):
        """The series (and standard errors) as a :class:`pandas.DataFrame` indexed by
        ``strain`` (:meth:`to_xarray`'s variables on ``strain``; the profiles are left out).
        Units are in ``df.attrs["units"]``."""
        ds = self.to_xarray(preshear=preshear, si=si)
        ds = ds.drop_dims([d for d in ("profile_strain", "cell") if d in ds.dims])
        df = ds.to_dataframe()
        df.attrs["units"] = {k: str(ds[k].attrs.get("units", "")) for k in ds.variables}
        return df

    def _repr_html_(self) -> str:
        """A summary table for notebooks: status, progress, records, timings, the series."""
        import html

        rows = [(k, v) for k, v in summary_rows(self)]
        head = "".join(
            f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
            f"<td style='text-align:left'>{html.escape(v)}</td></tr>"
            for k, v in rows
        )
        attrs_s = self.attrs_of("series") if self._group is not None else {}
        names = "".join(
            f"<tr><td style='text-align:left'><code>{html.escape(k)}</code></td>"
            f"<td style='text-align:left'>{html.escape(str(a.get('long_name', '')))}</td>"
            f"<td style='text-align:left'>"
            f"{html.escape(str(a.get('granflow_units') or a.get('units', '')))}</td></tr>"
            for k, a in attrs_s.items()
        )
        where = html.escape(str(self.path) if self.path is not None else "<memory>")
        return (
            f"<div><strong>granflow Run</strong> <code>{where}</code>"
            f"<table>{head}</table>"
            + (
                "<details><summary>series</summary><table><tr><th>name</th><th>long name</th>"
                f"<th>units</th></tr>{names}</table></details>"
                if names
                else ""
            )
            + "</div>"
        )


#: SI units a value in engine units is given in by ``to_xarray(si=True)``, by dimensionality
_SI_UNITS = ("s", "1/s", "m", "m/s", "Pa", "N/m", "N/m**2", "Pa*s", "N", "kg/s")


def si_scale(expr: str, scene: Mapping[str, Any]) -> tuple[float, str]:
    """``(factor, units)``: a value in the engine unit ``expr`` (``1/shear_rate``,
    ``fluid_viscosity*shear_rate*mean_radius``) times ``factor`` is in ``units`` (SI), the
    scene's ``suspension.mean_radius``, ``suspension.fluid_viscosity`` and
    ``protocol.shear_rate`` giving the scale."""
    from granflow import units

    sus = scene.get("suspension", {}) if isinstance(scene, Mapping) else {}
    prot = scene.get("protocol", {}) if isinstance(scene, Mapping) else {}
    values = {
        "mean_radius": units.Q_(str(sus.get("mean_radius"))),
        "fluid_viscosity": units.Q_(str(sus.get("fluid_viscosity"))),
        "shear_rate": units.Q_(str(prot.get("shear_rate"))),
    }
    q = units.ureg.parse_expression(expr, **values)
    for u in _SI_UNITS:
        if q.check(units.ureg.parse_units(u).dimensionality):
            return float(q.to(u).magnitude), u
    q = q.to_base_units()
    return float(q.magnitude), f"{q.units:~C}"


def summary_rows(run: Run) -> list[tuple[str, str]]:
    """``(label, value)`` rows describing a run: status, progress, records, timings (what
    ``granflow info`` prints and the notebook repr shows)."""
    import time

    a = run.attrs
    rows = [("solver", run.label), ("status", run.status)]
    if run.message:
        rows.append(("message", run.message))
    prot = run.scene.get("protocol", {})
    end = prot.get("strain") if isinstance(prot, Mapping) else None
    s = run.series.get("strain", np.zeros(0))
    phase = a.get("phase")
    if isinstance(phase, Mapping) and run.stored_status == "running":
        done, total = phase.get("done", 0.0), phase.get("total", 0.0)
        share = f" ({100.0 * done / total:.0f} %)" if total else ""
        rows.append(("phase", f"{phase.get('name', '')}{share}"))
    if isinstance(end, (int, float)) and end > 0:
        last = float(s[-1]) if s.size else 0.0
        rows.append(("progress", f"strain {last:.4g} of {end:.4g} ({100.0 * last / end:.0f} %)"))
    rows.append(("records", f"{s.size} (strain {_span(s)})"))
    pre = run.preshear.get("strain", np.zeros(0))
    if pre.size:
        rows.append(("pre-shear records", f"{pre.size} (strain {_span(pre)})"))
    rows.append(("profiles", str(len(run.profiles.get("strain", ())))))
    if run.members:
        each = [f"{m.status} ({len(m.series.get('strain', ()))} records)" for m in run.members]
        rows.append(("members", f"{len(run.members)}: " + ", ".join(each)))
    if a.get("started"):
        rows.append(("started", str(a["started"])))
    if a.get("finished"):
        rows.append(("finished", str(a["finished"])))
    elif a.get("started") and run.stored_status == "running":
        try:
            t0 = _dt.datetime.fromisoformat(str(a["started"]))
            wall = time.time() - t0.timestamp()
            rows.append(("running for", f"{wall:.0f} s"))
        except ValueError:
            pass
    times = [(k, a.get(k)) for k in ("run_seconds", "solver_seconds", "store_seconds")]
    text = ", ".join(
        f"{k.split('_')[0]} {v:.3g} s" for k, v in times if isinstance(v, (int, float))
    )
    if text:
        rows.append(("timings", text))
    if run.stored_status == "running" and a.get("pid"):
        rows.append(("writer", f"pid {a.get('pid')} on {a.get('host', '?')}"))
    return rows


def _span(s: np.ndarray) -> str:
    return f"{float(s[0]):.4g} .. {float(s[-1]):.4g}" if s.size else "none"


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
        # (the nodes' own metadata: the root's consolidated copy may be behind a live writer)
        g = zarr.open_group(str(p), mode="r", use_consolidated=False)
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
