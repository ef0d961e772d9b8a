"""Parameter sweeps: one base scene, many ``section.key`` overrides, each point with its
realisations, on local processes or a dask.distributed cluster, into one sweep store.

::

    import granflow
    from granflow.runs.sweep import product
    points = product({"layer.height_over_a": [5, 33, 140], "protocol.J_initial": [1e-3, 1e-2]})
    result = granflow.sweep("dilation", points, "sweep.zarr", workers=2)
    for p in result:
        print(p.overrides, p.run.at_strain("Pp_bottom_over_Pext", 0.01))
    ds = result.to_dataset()          # swept keys as dimensions, means and standard errors
    ds["Pp_bottom_over_Pext"].sel(strain=0.01, method="nearest")

    granflow.sweep("particles-dilation", points, "p.zarr", realizations=10,
                   client="tcp://scheduler:8786")          # on a dask cluster

The machinery is :mod:`granflow.runs.ensemble` (the driver, resuming), with the member task
(:mod:`granflow.runs.members`), the executors (:mod:`granflow.executors`,
:mod:`granflow.runs.workers`) and the store and its manifest
(:mod:`granflow.runs.sweep_store`); this module keeps the user's side: :func:`product`,
:func:`parse_vary` (``--vary KEY=V1,V2,...``) and :func:`sweep`. Scenes travel to workers as
their resolved dicts (plain values), so any scene, including one using plugin laws, can be
swept. A point that fails (bad override, solver failure, any exception) is reported in its
:class:`SweepPoint` and in the manifest, and does not stop the others.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

from granflow.errors import GranflowError
from granflow.runs.ensemble import sweep
from granflow.runs.sweep_store import Sweep, SweepPoint, grid_axes, open_sweep


def product(axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The cartesian product of ``{"section.key": [values]}`` as a list of override dicts
    (the last key varies fastest)."""
    keys = list(axes)
    for k in keys:
        values = axes[k]
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
            raise GranflowError(
                f"sweep axis {k!r}: expected a non-empty list of values, got {values!r}"
            )
    return [dict(zip(keys, values)) for values in itertools.product(*(axes[k] for k in keys))]


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets, braces and quotes."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def parse_vary(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["KEY=V1,V2,...", ...]`` -> ``{KEY: [V1, V2, ...]}`` (each value read as ``--set``
    reads one: TOML, else a string such as ``2e-3 N/m``; commas inside ``[...]`` lists and
    quotes do not split)."""
    from granflow.scenetable import parse_override

    axes: dict[str, list[Any]] = {}
    for item in items:
        if "=" not in item:
            raise GranflowError(
                f"--vary {item!r}: expected section.key=value1,value2,... (e.g. --vary "
                "layer.height_over_a=10,33,140)"
            )
        key, _, raw = item.partition("=")
        key = key.strip()
        if not key or "." not in key:
            raise GranflowError(
                f"--vary {item!r}: expected a scene key section.key before '=', got {key!r}"
            )
        if key in axes:
            raise GranflowError(f"--vary {key}: given twice (give all its values in one --vary)")
        raws = _split_top(raw)
        if not raw.strip() or any(not r for r in raws):
            raise GranflowError(
                f"--vary {item!r}: expected a comma-separated list of values, got an empty value"
            )
        values = [parse_override(f"{key}={r}")[1] for r in raws]
        seen = set()
        for r in raws:
            if r in seen:
                raise GranflowError(f"--vary {key}: the value {r!r} is given twice")
            seen.add(r)
        axes[key] = values
    return axes


__all__ = ["Sweep", "SweepPoint", "grid_axes", "open_sweep", "parse_vary", "product", "sweep"]
