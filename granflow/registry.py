"""Entry-point discovery of granflow's laws and solvers.

Built-in laws are registered exactly like plugins, in granflow's own ``pyproject.toml``, under
the groups below. Discovery is cached per group; a plugin that fails to import warns and is
skipped; a duplicate name warns and the first one found wins. :func:`refresh` clears the cache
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
def available(kind: str) -> dict[str, Entry]:
    """Registered entries of a group (``"closure"`` or ``"granflow.closures"``), by name."""
    group = _group(kind)
    found: dict[str, Entry] = {}
    for ep in entry_points(group=group):
        dist = getattr(ep, "dist", None)
        dname = dist.metadata["Name"] if dist is not None else "?"
        dver = dist.version if dist is not None else "?"
        if ep.name in found:
            warnings.warn(
                f"granflow: '{ep.name}' in {group} is registered twice "
                f"({found[ep.name].distribution} and {dname}); using the first",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        found[ep.name] = Entry(ep.name, group, ep.value, dname, dver, ep)
    return found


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
    available.cache_clear()
    get.cache_clear()
