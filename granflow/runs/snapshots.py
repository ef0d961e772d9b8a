"""Particle snapshots in a run store: ``snapshots/<strain>/``, written and read.

Layout (a particle run's store, or each realisation's ``members/<k>/``)::

    snapshots/<name>/          one group per snapshot, ``name`` its strain since the step
                               (:func:`snapshot_name`: ``"0"``, ``"0.01"``, ``"50"``)
      position [particle, xy], radius [particle], species [particle] (int8), velocity,
      angular_velocity, contact_force, lubrication_force (lubricated scenes), pressure_over_Pext
                               (:data:`granflow.hooks.SNAPSHOT_FIELDS`: dimension names and
                               ``units`` on every array); attributes ``strain``, ``J_ext``,
                               ``H_over_a``, ``width_over_a``, ``n_mobile``, ``n_bottom``,
                               ``n_top``, ``stiffness``, ``wall_velocity``, ``lubrication``,
                               ``member``, ``species_names``, ``fields``, ``written`` and
                               ``complete`` (written last)

The arrays are written first and the attribute ``complete`` last (as a kept state,
:mod:`granflow.states`): a snapshot a killed writer left half-written is not listed
(:func:`snapshot_strains`) and not read. A resumed run writes its snapshots again (the same
values: a particle run resumes bit-for-bit), replacing any of the same name.

This module reads and writes zarr only.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from granflow.hooks import SNAPSHOT_FIELDS, SPECIES

SNAPSHOTS = "snapshots"


def snapshot_name(strain: float) -> str:
    """The group name of the snapshot at ``strain``: ``"0"``, ``"0.01"``, ``"50"``."""
    s = float(strain)
    if s == 0.0:
        s = 0.0  # no "-0"
    return f"{s:.10g}"


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON: {type(x).__name__}")


def write_snapshot(group, strain: float, data: dict[str, np.ndarray], meta: dict[str, Any]):
    """Write ``data`` (per-particle arrays) and ``meta`` (plain scalars) as
    ``group/snapshots/<snapshot_name(strain)>``, the attribute ``complete`` last. Returns the
    snapshot's name."""
    from granflow.runs.store import array_attrs
    from granflow.states import fresh_group

    name = snapshot_name(strain)
    g = fresh_group(group, SNAPSHOTS, name)
    for key, value in data.items():
        a = np.array(value, order="C")
        dims, units = SNAPSHOT_FIELDS.get(key, (tuple(f"{key}_{i}" for i in range(a.ndim)), ""))
        arr = g.create_array(
            key,
            shape=a.shape,
            dtype=a.dtype,
            chunks=tuple(max(1, n) for n in a.shape),
            dimension_names=dims,
            attributes=array_attrs(key, units),
        )
        arr[...] = a
    attrs = {
        **dict(meta),
        "strain": float(strain),
        "species_names": {str(k): v for k, v in SPECIES.items()},
        "fields": list(data),
        "complete": True,
    }
    g.update_attributes(json.loads(json.dumps(attrs, default=_plain)))
    return name


def snapshot_strains(group) -> list[float]:
    """The strains of the complete snapshots in ``group`` (a run's or a realisation's)."""
    if group is None or SNAPSHOTS not in group:
        return []
    out = []
    for name in group[SNAPSHOTS].group_keys():
        g = group[SNAPSHOTS][name]
        if g.attrs.get("complete"):
            out.append(float(g.attrs.get("strain", float(name))))
    return sorted(out)


def read_snapshot(group, strain: float, where: str = "<run>", members: int = 0) -> dict[str, Any]:
    """The snapshot at ``strain`` (within 1e-9 relative): its arrays by name, its attributes
    (``strain``, ``J_ext``, ``H_over_a``, ``width_over_a``, ...) and ``units`` (array name ->
    units). Raises :class:`~granflow.runs.store.StoreError` naming the stored strains when
    there is none there."""
    from granflow.runs.store import StoreError

    strains = snapshot_strains(group)
    if not strains:
        if members:
            raise StoreError(
                f"run store {where!r} holds {members} realisations: its particle snapshots are "
                "in members/<k>/ (granflow export/plot --member K, or run.members[k].snapshot)"
            )
        raise StoreError(
            f"run store {where!r} has no particle snapshots (a particle run from this granflow "
            "on keeps them at protocol.record_profiles_at, every engine.snapshot_every and the "
            "end; a continuum run has none)"
        )
    try:
        s = float(strain)
    except (TypeError, ValueError):
        s = math.nan
    near = min(strains, key=lambda x: abs(x - s)) if math.isfinite(s) else math.nan
    if not abs(near - s) <= 1e-9 * max(1.0, abs(s)):
        listed = ", ".join(f"{x:g}" for x in strains)
        raise StoreError(
            f"run store {where!r} has no particle snapshot at strain {strain}; it has "
            f"snapshots at {listed}"
        )
    g = group[SNAPSHOTS][snapshot_name(near)]
    try:
        out: dict[str, Any] = {
            k: v for k, v in g.attrs.asdict().items() if k not in ("fields", "complete")
        }
        units = {}
        for name in g.array_keys():
            a = g[name]
            out[name] = a[...]
            # (the engine unit, kept beside pint's "1"; an older store has ``units`` only)
            units[name] = str(a.attrs.get("granflow_units", a.attrs.get("units", "")))
    except Exception as exc:
        raise StoreError(f"snapshot {near:g} of {where!r} cannot be read: {exc}") from None
    out["units"] = units
    return out
