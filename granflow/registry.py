"""Entry-point discovery of granflow's laws and solvers.

Built-in laws are registered exactly like plugins, in granflow's own ``pyproject.toml``, under
the groups below. Discovery is cached per group; a plugin that fails to import warns and is
skipped; a duplicate name warns and granflow's built-in (else the first found) wins.
:func:`refresh` clears the cache
(tests, or after ``pip install`` in a running session).
"""

from __future__ import annotations

import difflib
import functools
import warnings
from importlib.metadata import EntryPoint, entry_points
from typing import Any

import attrs

from granflow.errors import LawNotFoundError, SceneError

GROUPS = {
    "rheology": "granflow.rheologies",
    "closure": "granflow.closures",
    "drag": "granflow.drags",
    "wall": "granflow.walls",
    "solver": "granflow.solvers",
}


@attrs.frozen
class Entry:
    """One registered law or solver."""

    name: str
    group: str
    value: str  # "module:attr"
    distribution: str
    version: str
    _ep: EntryPoint = attrs.field(repr=False, eq=False)

    def load(self):
        obj = self._ep.load()
        if getattr(obj, "name", None) != self.name:
            # the entry-point name is the law's scene name
            try:
                obj.name = self.name
            except (AttributeError, TypeError):
                pass
        return obj


def _group(kind_or_group: str) -> str:
    return GROUPS.get(kind_or_group, kind_or_group)


@functools.cache
def _entries(kind: str) -> dict[str, list[Entry]]:
    """Every entry point of a group, by name, granflow's own first, then in discovery order."""
    group = _group(kind)
    found: dict[str, list[Entry]] = {}
    for ep in entry_points(group=group):
        dist = getattr(ep, "dist", None)
        dname = dist.metadata["Name"] if dist is not None else "?"
        dver = dist.version if dist is not None else "?"
        found.setdefault(ep.name, []).append(Entry(ep.name, group, ep.value, dname, dver, ep))
    for entries in found.values():
        entries.sort(key=lambda e: e.distribution != "granflow")  # stable: built-ins first
    return found


@functools.cache
def available(kind: str) -> dict[str, Entry]:
    """Registered entries of a group (``"closure"`` or ``"granflow.closures"``), by name.

    When two distributions register the same name, granflow's built-in wins (then the first
    found) and a warning names both: a plugin cannot shadow a built-in law.
    """
    out: dict[str, Entry] = {}
    for name, entries in _entries(kind).items():
        if len(entries) > 1:
            others = ", ".join(e.distribution for e in entries[1:])
            warnings.warn(
                f"granflow: '{name}' in {entries[0].group} is registered twice "
                f"({entries[0].distribution} and {others}); using {entries[0].distribution}'s",
                RuntimeWarning,
                stacklevel=2,
            )
        out[name] = entries[0]
    return out


def shadowed(kind: str) -> list[Entry]:
    """Entries hidden by another registration of the same name (see :func:`available`)."""
    return [e for entries in _entries(kind).values() for e in entries[1:]]


@functools.cache
def get(kind: str, name: str):
    """The class registered as ``name`` in ``kind``'s group.

    Raises :class:`LawNotFoundError` listing the known names and the nearest one; a plugin
    that fails to import raises it too, with the import error, instead of a traceback.
    """
    group = _group(kind)
    entries = available(kind)
    if name not in entries:
        known = sorted(entries)
        near = difflib.get_close_matches(str(name), known, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        raise LawNotFoundError(
            f"no {kind} named {name!r} in {group} (known: {', '.join(known) or 'none'}){hint}"
        )
    entry = entries[name]
    try:
        return entry.load()
    except Exception as exc:
        raise LawNotFoundError(
            f"{kind} {name!r} from {entry.distribution} {entry.version} failed to import: "
            f"{type(exc).__name__}: {exc}"
        ) from exc


def loadable(kind: str) -> dict[str, Any]:
    """Every entry of a group that imports; a broken plugin warns and is left out."""
    out = {}
    for name, entry in available(kind).items():
        try:
            out[name] = entry.load()
        except Exception as exc:
            warnings.warn(
                f"granflow: plugin {entry.distribution} ({name} in {entry.group}) failed to "
                f"import and is skipped: {type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )
    return out


def build(kind: str, table: dict[str, Any], section: str):
    """Build a law from its scene table ``{law = "name", ...}``; errors name ``section.key``."""
    if not isinstance(table, dict):
        raise SceneError(section, 'a table such as {law = "...", ...}', table)
    table = dict(table)
    if "law" not in table:
        known = ", ".join(sorted(available(kind)))
        raise SceneError(f"{section}.law", f"the name of a registered {kind} ({known})", None)
    name = table.pop("law")
    try:
        cls = get(kind, name)
    except LawNotFoundError as exc:
        raise SceneError(f"{section}.law", f"a registered {kind}", name, str(exc)) from None
    return cls.from_table(table, section)


def refresh() -> None:
    """Forget the cached discovery (after installing a plugin, or in tests)."""
    _entries.cache_clear()
    available.cache_clear()
    get.cache_clear()
