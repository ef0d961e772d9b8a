"""Entry-point discovery of granflow's laws and solvers.

Built-in laws are registered exactly like plugins, in granflow's own ``pyproject.toml``, under
the groups below. Discovery is cached per group and never surprises:

- the built-ins are the entry points of granflow's *own* distribution, the metadata that
  installed the ``granflow`` package being run; another ``granflow`` metadata folder earlier
  on the path (a stale copy, a second checkout) is only one more plugin and cannot replace
  them;
- a duplicate name warns and the built-in (else the first found) wins;
- a plugin that fails to import warns in :func:`loadable` and is skipped; asking for it by
  name (:func:`get`) raises :class:`~granflow.errors.PluginError` (exit 3), as does an entry
  point naming something that is not a class of its group's kind, or a plugin class that
  fails when built from a scene;
- loading an entry point never renames a built-in class: an entry point aliasing one warns,
  and the law keeps (and is recorded under) its built-in name.

:func:`refresh` clears the cache (tests, or after ``pip install`` in a running session).
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import inspect
import json
import warnings
from collections.abc import Iterator
from importlib import metadata
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

import attrs

from granflow.errors import GranflowError, LawNotFoundError, PluginError, SceneError

GROUPS = {
    "rheology": "granflow.rheologies",
    "closure": "granflow.closures",
    "drag": "granflow.drags",
    "wall": "granflow.walls",
    "solver": "granflow.solvers",
}

#: the base class every entry of a group must subclass: (module, class name)
BASES = {
    "rheology": ("granflow.laws.rheology", "SteadyRheology"),
    "closure": ("granflow.laws.closures", "Closure"),
    "drag": ("granflow.laws.drags", "Drag"),
    "wall": ("granflow.laws.walls", "Wall"),
    "solver": ("granflow.solvers", "Solver"),
}

#: the package whose own distribution registers the built-ins
PACKAGE_DIR = Path(__file__).resolve().parent


@attrs.frozen
class Entry:
    """One registered law or solver (``builtin``: registered by granflow's own distribution)."""

    name: str
    group: str
    value: str  # "module:attr"
    distribution: str
    version: str
    _ep: EntryPoint = attrs.field(repr=False, eq=False)
    builtin: bool = False

    def describe(self) -> str:
        """``'name' in group (distribution version, module:attr)`` for messages."""
        return f"'{self.name}' in {self.group} ({self.distribution} {self.version}, {self.value})"

    def load(self):
        obj = self._ep.load()
        if not isinstance(obj, type) or getattr(obj, "name", None) == self.name:
            return obj
        if _is_granflow_class(obj):
            # an alias of a built-in class: renaming it would rename the built-in in-process
            # (and write the alias into every run store); it keeps its own name
            if not self.builtin:
                warnings.warn(
                    f"granflow: {self.describe()} is granflow's built-in "
                    f"'{getattr(obj, 'name', obj.__qualname__)}' under another name; scenes "
                    "and run stores record it under its built-in name",
                    RuntimeWarning,
                    stacklevel=2,
                )
            return obj
        # the entry-point name is a plugin law's scene name
        with contextlib.suppress(AttributeError, TypeError):
            obj.name = self.name
        return obj


def _is_granflow_class(obj) -> bool:
    module = getattr(obj, "__module__", "") or ""
    return module == "granflow" or module.startswith("granflow.")


def _group(kind_or_group: str) -> str:
    return GROUPS.get(kind_or_group, kind_or_group)


def _kind(kind_or_group: str) -> str:
    for kind, group in GROUPS.items():
        if kind_or_group in (kind, group):
            return kind
    return kind_or_group


def _base(kind: str) -> type | None:
    where = BASES.get(_kind(kind))
    if where is None:
        return None
    import importlib

    return getattr(importlib.import_module(where[0]), where[1])


# ----------------------------------------------------------------------------- discovery


def _distributions() -> list:
    """Every installed distribution on the path, each metadata folder once (in path order);
    unlike :func:`importlib.metadata.entry_points`, two folders of the same name are both
    kept, so that granflow can tell its own from another copy."""
    out, seen = [], set()
    for dist in metadata.distributions():
        path = getattr(dist, "_path", None)
        try:
            key = str(Path(path).resolve()) if path is not None else id(dist)
        except OSError:  # pragma: no cover - an unreadable path entry
            key = id(dist)
        if key not in seen:
            seen.add(key)
            out.append(dist)
    return out


def _dist_name(dist) -> str:
    try:
        return str(dist.metadata["Name"] or "?")
    except Exception:  # pragma: no cover - broken metadata
        return "?"


def _normal(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def owns_package(dist, package_dir: Path = PACKAGE_DIR) -> bool:
    """Whether ``dist`` is the metadata that installed the granflow package at
    ``package_dir``: an editable install of a source tree holding it, or a distribution
    whose file list holds its ``__init__.py``."""
    init = package_dir / "__init__.py"
    try:
        direct = json.loads(dist.read_text("direct_url.json") or "null")
    except (ValueError, OSError):
        direct = None
    if isinstance(direct, dict) and (direct.get("dir_info") or {}).get("editable"):
        url = urlparse(str(direct.get("url", "")))
        if url.scheme == "file":
            with contextlib.suppress(OSError, ValueError):
                if package_dir.is_relative_to(Path(unquote(url.path)).resolve()):
                    return True
    try:
        files = dist.files or ()
    except Exception:  # pragma: no cover - unreadable file list
        files = ()
    for f in files:
        if f.name == "__init__.py" and f.parent.name == package_dir.name:
            with contextlib.suppress(OSError, ValueError):
                if Path(dist.locate_file(f)).resolve() == init:
                    return True
    return False


def own_version() -> str:
    """The version of granflow's own distribution (not of another ``granflow`` metadata
    folder earlier on the path); ``0.0.0+unknown`` when it has none (a bare source tree)."""
    try:
        named = list(metadata.distributions(name="granflow"))
    except Exception:  # pragma: no cover - unreadable path entries
        named = []
    for dist in sorted(named, key=lambda d: not owns_package(d)):
        return str(dist.version)
    return "0.0.0+unknown"


def _folder_name(dist) -> str:
    """The distribution name its metadata folder's name gives (``granflow-0.1.0.dist-info``,
    ``granflow.egg-info``: ``granflow``), without parsing its metadata (a cost per
    distribution, paid over the whole environment at the start-up of every ``granflow``
    command); the metadata's name where the folder gives none."""
    name = getattr(dist, "_normalized_name", None)
    return name if isinstance(name, str) and name else _dist_name(dist)


@functools.cache
def _scan() -> tuple[list, dict[str, list[tuple[int, list[EntryPoint]]]]]:
    """One pass over the installed distributions: :func:`_distributions`, and for each of
    granflow's groups the distributions (by index) registering entry points in it, with
    those entry points. Only each distribution's ``entry_points.txt`` is read here; names and
    versions are read later, for the few distributions that register something."""
    dists = _distributions()
    groups = set(GROUPS.values())
    by_group: dict[str, list[tuple[int, list[EntryPoint]]]] = {}
    for n, dist in enumerate(dists):
        try:
            eps = [ep for ep in dist.entry_points if ep.group in groups]
        except Exception:  # pragma: no cover - broken metadata: skip it
            continue
        for group in sorted({ep.group for ep in eps}):
            by_group.setdefault(group, []).append((n, [ep for ep in eps if ep.group == group]))
    return dists, by_group


@functools.cache
def _own_distributions() -> tuple[int, ...]:
    """Indices (in :func:`_distributions`) of granflow's own metadata folders."""
    dists = _scan()[0]
    named = [
        n
        for n, d in enumerate(dists)
        if _normal(_folder_name(d)) == "granflow" and _normal(_dist_name(d)) == "granflow"
    ]
    own = tuple(n for n in named if owns_package(dists[n]))
    if not own and named:
        where = ", ".join(str(getattr(dists[n], "_path", "?")) for n in named)
        warnings.warn(
            f"granflow: no granflow metadata found ({where}) belongs to the granflow package "
            f"at {PACKAGE_DIR}; taking the built-ins from the first",
            RuntimeWarning,
            stacklevel=3,
        )
        own = named[:1]
    return own


@functools.cache
def _entries(kind: str) -> dict[str, list[Entry]]:
    """Every entry point of a group, by name: granflow's own first, then in discovery order.

    The same name and value registered again (an editable install's two metadata folders, a
    stale copy) is one entry, granflow's own if it is one of them."""
    group = _group(kind)
    dists, by_group = _scan()
    own = set(_own_distributions())
    found: dict[str, list[Entry]] = {}
    for n, eps in by_group.get(group, []):
        dist = dists[n]
        dname = _dist_name(dist)
        builtin = n in own
        if _normal(dname) == "granflow" and not builtin:
            dname = f"{dname} (another copy at {getattr(dist, '_path', '?')})"
        try:
            dver = str(dist.version)
        except Exception:  # pragma: no cover - broken metadata: skip it
            continue
        for ep in eps:
            entries = found.setdefault(ep.name, [])
            same = [e for e in entries if e.value == ep.value]
            if same:  # the same registration again (an editable install's two folders)
                if builtin and not same[0].builtin:
                    entries[entries.index(same[0])] = Entry(
                        ep.name, group, ep.value, dname, dver, ep, builtin
                    )
                continue
            entries.append(Entry(ep.name, group, ep.value, dname, dver, ep, builtin))
    for entries in found.values():
        entries.sort(key=lambda e: not e.builtin)  # stable: built-ins first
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


# ----------------------------------------------------------------------------- lookup

#: the entry each loaded class came from (for messages naming a plugin's distribution)
_origin: dict[type, Entry] = {}


def kind_problem(kind: str, obj) -> str:
    """Why ``obj`` cannot be a ``kind`` entry (not a class, the wrong kind, abstract); ''."""
    base = _base(kind)
    if base is None:
        return ""
    wanted = f"a subclass of {base.__module__}.{base.__qualname__}"
    if not isinstance(obj, type):
        return f"is not a class but {type(obj).__name__} {obj!r:.60} (expected {wanted})"
    if not issubclass(obj, base):
        other = [k for k in BASES if k != _kind(kind) and issubclass(obj, _base(k))]
        what = f"a {other[0]}, not a {_kind(kind)}" if other else f"not a {_kind(kind)}"
        return f"is {obj.__module__}.{obj.__qualname__}, {what} (expected {wanted})"
    if inspect.isabstract(obj):
        missing = ", ".join(sorted(getattr(obj, "__abstractmethods__", ())))
        return f"is {obj.__module__}.{obj.__qualname__}, an abstract class (it lacks {missing})"
    return ""


@functools.cache
def get(kind: str, name: str):
    """The class registered as ``name`` in ``kind``'s group.

    Raises :class:`LawNotFoundError` listing the known names and the nearest one; a plugin
    that fails to import, or whose entry point names something that is not a class of the
    group's kind, raises :class:`PluginError` naming it and its distribution.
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
        obj = entry.load()
    except Exception as exc:
        raise PluginError(
            f"{kind} {entry.describe()} failed to import: {type(exc).__name__}: {exc}"
        ) from exc
    problem = kind_problem(kind, obj)
    if problem:
        raise PluginError(f"{kind} {entry.describe()} {problem}")
    if not _is_granflow_class(obj):
        _origin.setdefault(obj, entry)
    return obj


def describe_class(cls) -> str:
    """A plugin class for messages: its entry point and distribution when known."""
    entry = _origin.get(cls)
    if entry is not None:
        return entry.describe()
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', cls)}"


@contextlib.contextmanager
def plugin_code(obj, what: str) -> Iterator[None]:
    """Run plugin code (building a law, its scene checks): an exception that is not a
    :class:`GranflowError` becomes a :class:`PluginError` naming the plugin and its
    distribution. granflow's own classes are not wrapped (their errors are granflow's)."""
    try:
        yield
    except GranflowError:
        raise
    except Exception as exc:
        cls = obj if isinstance(obj, type) else type(obj)
        if _is_granflow_class(cls):
            raise
        raise PluginError(
            f"plugin {describe_class(cls)} failed {what}: {type(exc).__name__}: {exc}"
        ) from exc


def loadable(kind: str) -> dict[str, Any]:
    """Every entry of a group that imports and is of its kind; a broken plugin warns and is
    left out."""
    out = {}
    for name, entry in available(kind).items():
        try:
            out[name] = get(kind, name)
        except PluginError as exc:
            warnings.warn(
                f"granflow: plugin {entry.distribution} ({name} in {entry.group}) is skipped: "
                f"{exc}",
                RuntimeWarning,
                stacklevel=2,
            )
    return out


def build(kind: str, table: dict[str, Any], section: str):
    """Build a law from its scene table ``{law = "name", ...}``; errors name ``section.key``;
    a plugin that fails is a :class:`PluginError` naming it."""
    if not isinstance(table, dict):
        raise SceneError(section, 'a table such as {law = "...", ...}', table)
    table = dict(table)
    if "law" not in table:
        known = ", ".join(sorted(available(kind)))
        raise SceneError(f"{section}.law", f"the name of a registered {kind} ({known})", None)
    name = table.pop("law")
    if not isinstance(name, str):
        raise SceneError(f"{section}.law", f"the name of a registered {kind}", name)
    try:
        cls = get(kind, name)
    except LawNotFoundError as exc:
        raise SceneError(f"{section}.law", f"a registered {kind}", name, str(exc)) from None
    with plugin_code(cls, f"when built from [{section}]"):
        return cls.from_table(table, section)


def refresh() -> None:
    """Forget the cached discovery (after installing a plugin, or in tests)."""
    _scan.cache_clear()
    _own_distributions.cache_clear()
    _entries.cache_clear()
    available.cache_clear()
    get.cache_clear()
    _origin.clear()
