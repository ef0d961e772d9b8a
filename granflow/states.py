"""Named restart states kept in a zarr group: what ``particles.start_from`` branches from.

A run store (or any zarr group) may hold ``states/<name>/``: one group per kept state, its
arrays the solver's state (:meth:`granflow.particles.solver.Simulation.state_dict`) and its
attributes ``strain`` (relative to the step: negative during the pre-shear, 0 at the step),
``phase`` and the solver's scalars. Unlike the two ``checkpoint/`` slots, which are replaced
as a run goes on, kept states are never overwritten: one pre-shear then serves many steps,
final viscous numbers and stiffnesses.

A state is named by its strain relative to the step (:func:`state_name`). A *state spec* is
``PATH`` or ``PATH:STRAIN`` (``PATH:step`` and ``PATH:0`` are the state at the step, the
default; ``PATH:-6`` the state 6 strain before it); for a store with realisations,
``PATH`` means member ``k``'s own state for member ``k`` of the branch, and
``PATH/members/<k>:STRAIN`` names one member explicitly.

This module reads and writes zarr only; it imports neither engine nor the run store.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from granflow.errors import GranflowError

STATES = "states"


class StateError(GranflowError):
    """A state spec names no store, no kept state, or a state that cannot be read."""


def state_name(strain: float) -> str:
    """The name of the state kept at ``strain`` (relative to the step): ``"-20"``, ``"0"``."""
    s = float(strain)
    if s == 0.0:
        s = 0.0  # no "-0"
    return f"{s:.10g}"


def write_state(group, strain: float, state: dict[str, Any], meta: dict[str, Any] | None = None):
    """Keep ``state`` (arrays and plain scalars) in ``group/states/<state_name(strain)>``.

    The arrays are written first and the attribute ``complete`` last, so a kill in between
    leaves a state that :func:`read_state` refuses rather than a torn one. An existing state of
    the same name is replaced (a resumed run keeps its states again at the same strains).
    """
    name = state_name(strain)
    g = fresh_group(group, STATES, name)
    scalars = write_arrays(g, state)
    attrs = {"strain": float(strain), "scalars": scalars, **dict(meta or {}), "complete": True}
    g.update_attributes(json.loads(json.dumps(attrs, default=_plain)))
    return name


def fresh_group(group, parent: str, name: str):
    """An empty ``group/parent/name`` (``parent`` created if missing, even by another writer in
    between; an existing ``name`` replaced, or what a killed writer left of it): where a kept
    state or a snapshot is written, its ``complete`` attribute last."""
    try:
        pg = group.require_group(parent)
    except Exception:  # created by another writer in between
        pg = group[parent]
    remove_node(pg, name)
    return pg.create_group(name)


def remove_node(group, name: str) -> None:
    """Remove ``group/name`` and everything below it, whether or not zarr still sees a node
    there.

    A local store deletes a node file by file (``shutil.rmtree``), which takes tens of
    milliseconds for a checkpoint slot: a writer killed in the middle leaves arrays below a
    directory whose own ``zarr.json`` may already be gone. ``name in group`` does not see
    that remnant, and a new node of the same name would collide with its arrays
    (``ContainsArrayError``); so the whole prefix is removed every time (nothing there: a
    no-op). ``name`` is one node's name below ``group``: empty, absolute or dotted names are
    refused (``ValueError``), so that nothing above or beside it can be removed."""
    parts = str(name).split("/")
    if not name or str(name).startswith("/") or any(v in ("", ".", "..") for v in parts):
        raise ValueError(f"remove_node: a node name below the group, got {name!r}")
    with contextlib.suppress(Exception):  # (what zarr cannot read is removed below)
        if name in group:
            del group[name]  # (zarr's way: the parent's consolidated metadata follows)
    from zarr.core.sync import sync

    sync((group.store_path / name).delete_dir())


def write_arrays(group, state, error=StateError, what: str = "state") -> dict[str, Any]:
    """Write the numpy values of ``state`` as arrays of ``group`` (one chunk each, dimension
    names and ``units``) and return the other values, which must be plain JSON (else
    ``error`` naming the key): the layout of a kept state and of a checkpoint slot."""
    scalars: dict[str, Any] = {}
    for key, value in state.items():
        if isinstance(value, (np.ndarray, np.generic)):
            a = np.array(value, order="C")  # (ascontiguousarray makes 0-d arrays 1-d)
            arr = group.create_array(
                key,
                shape=a.shape,
                dtype=a.dtype,
                chunks=tuple(max(1, n) for n in a.shape),
                dimension_names=tuple(f"{key}_{i}" for i in range(a.ndim)),
                attributes={"units": "engine units"},
            )
            arr[...] = a
            continue
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            raise error(
                f"{what} value {key!r} is neither a numpy array nor a plain JSON value: "
                f"{type(value).__name__}"
            ) from None
        scalars[key] = value
    return scalars


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON: {type(x).__name__}")


def parse_spec(spec: str) -> tuple[Path, float]:
    """``(path, strain)`` of ``PATH[:STRAIN]`` (strain relative to the step; default 0)."""
    text = str(spec).strip()
    if not text:
        raise StateError("a state spec is empty: expected PATH or PATH:STRAIN")
    path, strain = text, 0.0
    head, sep, tail = text.rpartition(":")
    if sep and head and "/" not in tail:
        if tail in ("step", ""):
            path, strain = head, 0.0
        else:
            try:
                strain = float(tail)
            except ValueError:
                raise StateError(
                    f"state spec {text!r}: expected PATH:STRAIN with STRAIN a number relative "
                    f"to the step (or 'step'), got {tail!r}"
                ) from None
            if not math.isfinite(strain):
                raise StateError(f"state spec {text!r}: the strain must be finite")
            path = head
    return Path(path), strain


def _open(path: Path):
    import zarr

    if not path.exists():
        raise StateError(f"state store {str(path)!r} does not exist")
    try:
        return zarr.open_group(str(path), mode="r")
    except Exception as exc:
        raise StateError(f"{str(path)!r} cannot be opened as a zarr group: {exc}") from None


def kept_strains(group) -> list[float]:
    """The strains (relative to the step) of the complete states kept in ``group``."""
    if STATES not in group:
        return []
    out = []
    for name in group[STATES].group_keys():
        g = group[STATES][name]
        if g.attrs.get("complete"):
            out.append(float(g.attrs.get("strain", float(name))))
    return sorted(out)


def member_count(path) -> int:
    """Number of realisations in the store at ``path`` (0 for a single run)."""
    g = _open(Path(path))
    return len(list(g["members"].group_keys())) if "members" in g else 0


def read_state(spec: str, member: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(state, info)`` of the kept state ``spec`` (see the module docstring).

    ``member``: for a store with realisations, read member ``member``'s state. ``info`` has
    ``source`` (the resolved spec), ``strain``, the state's attributes and the source's scene
    (``scene``) when the group has one.
    """
    path, strain = parse_spec(spec)
    root = _open(path)
    group, where = root, str(path)
    if "members" in root and STATES not in root:
        if member is None:
            raise StateError(
                f"state store {str(path)!r} holds realisations: name one as "
                f"{path!s}/members/<k>:STRAIN, or branch a run with as many realisations"
            )
        key = str(int(member))
        if key not in root["members"]:
            n = len(list(root["members"].group_keys()))
            raise StateError(
                f"state store {str(path)!r} has {n} realisations; member {key} is not among them"
            )
        group, where = root["members"][key], f"{path}/members/{key}"
    strains = kept_strains(group)
    if not strains:
        raise StateError(
            f"{where!r} keeps no restart state (a particle run keeps one at the step, at the end "
            "of its preparation and every particles.keep_states_every strain of its pre-shear)"
        )
    near = min(strains, key=lambda s: abs(s - strain))
    if abs(near - strain) > 1e-9 * max(1.0, abs(strain)):
        listed = ", ".join(f"{s:g}" for s in strains)
        raise StateError(
            f"{where!r} keeps no state at strain {strain:g} (relative to the step); it keeps "
            f"states at {listed}"
        )
    g = group[STATES][state_name(near)]
    try:
        state: dict[str, Any] = dict(g.attrs.get("scalars", {}))
        for name in g.array_keys():
            a = g[name]
            state[name] = a[()] if a.ndim == 0 else a[...]
    except Exception as exc:
        raise StateError(f"state {where}:{near:g} cannot be read: {exc}") from None
    scene = group.attrs.get("scene") or root.attrs.get("scene")
    info = {
        "source": f"{where}:{near:g}",
        "strain": near,
        "attrs": dict(g.attrs),
        "scene": scene if isinstance(scene, dict) else None,
    }
    return state, info
