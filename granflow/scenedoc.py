"""The scene reference, generated from what the validators check.

Every key a scene may hold is described here from the objects :func:`granflow.load_scene`
validates it with, so the reference cannot drift from the checks:

- the sections granflow reads itself from :data:`granflow.scene.SCENE_KEYS` (the defaults,
  units and bounds its validators use);
- every registered law (rheology, closure, drag, walls), solver option and the particle
  section from its attrs fields: the default, the type of the annotation, the description of
  its numpydoc ``Parameters`` section, and what it accepts **as its validator says it**: each
  field is given a few out-of-range values through the law's own ``from_table`` (the path of
  a scene) and the reference quotes the expectation of the error it raises.

Three outputs: :func:`describe` (``granflow show --doc KEY``), :func:`reference_rst` (the
documentation's scene reference) and :func:`json_schema` (``granflow show --schema``, a JSON
Schema of the scene TOML as JSON, for editors and other tools).
"""

from __future__ import annotations

import difflib
import inspect
import math
import re
import types
import typing
from collections.abc import Iterable
from typing import Any

import attrs

from granflow import registry
from granflow.errors import GranflowError, SceneError
from granflow.scene import DEFAULT_LAWS, NO_DEFAULT, SCENE_KEYS, SceneKey

#: what each section is, in the order of the reference
SECTIONS = {
    "": "Top-level keys.",
    "suspension": "The fluid and the particles (the units of length and stress).",
    "rheology": "The steady-state rheology phi_SS(J), mu(J): a registered rheology law.",
    "closure": "The continuum closure of phi: a registered closure law.",
    "drag": "The interphase drag (continuum resistance R(phi), particle drag): a drag law.",
    "walls.top": "The top wall: a registered wall law for the top.",
    "walls.bottom": "The bottom wall: a registered wall law for the bottom.",
    "protocol": (
        "The step in J_ext: the steady state before it (J_initial or pressure_initial), "
        "what comes after it (one of J_final, pressure_final, shear_rate_final, schedule), "
        "the strain run and the records."
    ),
    "layer": "The continuum layer (the continuum solver's geometry section).",
    "particles": "The simulated particle layer (the particle solver's geometry section).",
    "engine": "The solver (engine.solver) and its numerical options: a registered solver.",
    "derived": (
        "Output only: the resolved scene (granflow show, a run store's scene) adds it with the "
        "resolved J_initial, J_final, schedule and phi_initial; it is recomputed, not read, "
        "when the scene is loaded."
    ),
}

#: the registry kind of each law section
LAW_SECTIONS = {
    "rheology": "rheology",
    "closure": "closure",
    "drag": "drag",
    "walls.top": "wall",
    "walls.bottom": "wall",
}


@attrs.frozen
class KeyDoc:
    """One documented scene key.

    ``owner`` is the law, solver or section class the key belongs to (``law`` its
    registered name), empty for the keys granflow reads itself."""

    key: str
    kind: str
    doc: str = ""
    default: Any = NO_DEFAULT
    expected: str = ""
    units: str = ""
    choices: tuple = ()
    exclusive: str = ""
    law: str = ""
    owner: str = ""
    schema: dict = attrs.field(factory=dict, eq=False)

    @property
    def section(self) -> str:
        return self.key.rsplit(".", 1)[0] if "." in self.key else ""

    @property
    def leaf(self) -> str:
        return self.key.rsplit(".", 1)[-1]


# ----------------------------------------------------------------------------- values


def format_value(value: Any) -> str:
    """A default as TOML writes it: ``"1 mPa*s"``, ``0.48``, ``[0, 0.01]``, ``true``."""
    if value is NO_DEFAULT:
        return "(none)"
    if value is None:
        return "(unset)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}" if math.isfinite(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def _json_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    return value


def _units_text(units: str) -> str:
    if units == "pressure":
        return "[force]/[length] (N/m) in 2D, [pressure] (Pa) in 3D"
    from granflow import units as u

    example = u.EXAMPLES.get(units)
    return f"{units} (such as {example!r})" if example else units


# ----------------------------------------------------------------------------- fixed keys


def _fixed_doc(spec: SceneKey) -> KeyDoc:
    schema: dict[str, Any] = {}
    if spec.kind == "string":
        schema["type"] = "string"
    elif spec.kind == "choice":
        schema["enum"] = list(spec.choices)
    elif spec.kind in ("number", "integer"):
        schema["type"] = spec.kind
        schema.update(_bounds(spec.lo, spec.hi, spec.lo_open))
    elif spec.kind == "quantity":
        schema["type"] = "string"
        schema["x-granflow-units"] = spec.units
    elif spec.kind == "strains":
        schema["type"] = "array"
        schema["items"] = {"type": "number", **_bounds(spec.lo, None, False)}
    elif spec.kind == "schedule":
        schema.update(SCHEDULE_SCHEMA)
    if spec.default is not NO_DEFAULT:
        schema["default"] = _json_value(spec.default)
    return KeyDoc(
        key=spec.key,
        kind=spec.kind,
        doc=spec.doc,
        default=spec.default,
        expected=spec.expected,
        units=spec.units,
        choices=spec.choices,
        exclusive=spec.exclusive,
        schema=schema,
    )


def _bounds(lo, hi, lo_open) -> dict[str, float]:
    out: dict[str, float] = {}
    if lo is not None:
        out["exclusiveMinimum" if lo_open else "minimum"] = lo
    if isinstance(hi, (int, float)):
        out["maximum"] = hi
    return out


#: the schema of ``protocol.schedule`` (:meth:`granflow.protocol.Schedule.from_table`)
SCHEDULE_SCHEMA = {
    "type": "array",
    "minItems": 1,
    "items": {
        "type": "object",
        "properties": {
            "strain": {"type": "number", "minimum": 0},
            "J": {"type": "number", "exclusiveMinimum": 0},
            "kind": {"enum": ["step", "ramp"], "default": "step"},
        },
        "required": ["strain", "J"],
        "additionalProperties": False,
    },
}


# ----------------------------------------------------------------------------- classes


def _parameter_docs(cls) -> dict[str, str]:
    """The descriptions of a class's numpydoc ``Parameters`` (or ``Attributes``) section,
    by name (``rtol, atol : float`` documents both), searched along its bases."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        lines = inspect.cleandoc(klass.__dict__.get("__doc__") or "").splitlines()
        for i in range(len(lines) - 1):
            header = lines[i].strip() in ("Parameters", "Attributes")
            if header and set(lines[i + 1].strip()) == {"-"}:
                out.update(_entries(lines[i + 2 :]))
    return out


def _entries(lines: list[str]) -> dict[str, str]:
    """``name : type`` entries and their indented descriptions, up to the next section."""
    out: dict[str, str] = {}
    names: list[str] = []
    body: list[str] = []
    for n, line in enumerate(lines):
        if not line.strip():
            continue
        if line.startswith(" "):
            body.append(line.strip())
            continue
        if set(line.strip()) == {"-"} or (
            n + 1 < len(lines) and set(lines[n + 1].strip()) == {"-"}
        ):
            break  # the next section (its title, then its underline)
        out.update(dict.fromkeys(names, " ".join(" ".join(body).split())))
        m = re.match(r"([A-Za-z_][\w, ]*?)\s*(?::.*)?$", line)
        names = [x.strip() for x in m.group(1).split(",")] if m else []
        body = []
    out.update(dict.fromkeys(names, " ".join(" ".join(body).split())))
    return out


def _summary(cls) -> str:
    """The first paragraph of a class's docstring, on one line."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    return " ".join(doc.split("\n\n", 1)[0].split())


def _types(cls) -> dict[str, tuple]:
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that cannot be evaluated
        return {}
    out = {}
    for f in attrs.fields(cls):
        t = hints.get(f.name)
        if t is None:
            continue
        union = isinstance(t, types.UnionType) or typing.get_origin(t) is typing.Union
        out[f.alias] = typing.get_args(t) if union else (t,)
    return out


_TYPE_NAMES = {bool: "bool", int: "integer", float: "number", str: "string", type(None): ""}
_JSON_TYPES = {
    bool: "boolean",
    int: "integer",
    float: "number",
    str: "string",
    type(None): "null",
    list: "array",
    tuple: "array",
    dict: "object",
}


def _kind(args: tuple) -> str:
    names = []
    for a in args:
        base = typing.get_origin(a) or a
        name = _TYPE_NAMES.get(base, "list" if base in (list, tuple) else "")
        if name and name not in names:
            names.append(name)
    return " or ".join(names) or "value"


def _validator_bounds(validator) -> dict[str, float]:
    """JSON Schema bounds of granflow's shared validators (others: described in words)."""
    from granflow.laws import base

    known = {
        base.positive: {"exclusiveMinimum": 0},
        base.non_negative: {"minimum": 0},
        base.unit_interval: {"exclusiveMinimum": 0, "exclusiveMaximum": 1},
    }
    if validator is None:
        return {}
    inner = getattr(validator, "_validators", None)
    if inner is not None:  # attrs.validators.and_
        out: dict[str, float] = {}
        for v in inner:
            out.update(_validator_bounds(v))
        return out
    return dict(known.get(validator, {}))


#: values each field is probed with, by the type it takes: out of range below and above
_PROBES = {
    float: (-1.0, 0.0, 1e-300, 1e300),
    int: (-1, 0, 10**12),
    str: ("\x00?",),
}


def _probe(build, alias: str, args: tuple, section: str) -> str:
    """What ``alias`` accepts, in the words of the error its validators raise for values out
    of range (through ``build``, the law's own ``from_table``); '' if none is refused."""
    seen: list[str] = []
    probes: list[Any] = []
    for a in args:
        probes.extend(_PROBES.get(a, ()))
    for value in probes:
        try:
            build({alias: value})
        except SceneError as exc:
            if exc.key == f"{section}.{alias}" and exc.expected not in seen:
                seen.append(exc.expected)
        except Exception:  # a plugin's own failure on a strange value: not a constraint
            continue
    return "; ".join(seen)


def _class_docs(cls, section: str, build, law: str, owner: str) -> list[KeyDoc]:
    docs = _parameter_docs(cls)
    kinds = _types(cls)
    out = []
    for f in attrs.fields(cls):
        if not f.init:
            continue
        default = f.default
        if isinstance(default, attrs.Factory):  # type: ignore[arg-type]
            default = default.factory() if not default.takes_self else NO_DEFAULT
        elif default is attrs.NOTHING:
            default = NO_DEFAULT
        args = kinds.get(f.alias, ())
        schema: dict[str, Any] = {}
        json_types = sorted({_JSON_TYPES[typing.get_origin(a) or a] for a in args
                             if (typing.get_origin(a) or a) in _JSON_TYPES})  # fmt: skip
        if json_types:
            schema["type"] = json_types[0] if len(json_types) == 1 else json_types
        bounds = _validator_bounds(f.validator)
        if bounds and schema.get("type") in ("number", "integer"):
            schema.update(bounds)
        elif bounds:
            schema["x-granflow-number-bounds"] = bounds
        if default is not NO_DEFAULT:
            schema["default"] = _json_value(default)
        doc = docs.get(f.alias, docs.get(f.name, ""))
        if doc:
            schema["description"] = doc
        out.append(
            KeyDoc(
                key=f"{section}.{f.alias}",
                kind=_kind(args),
                doc=doc,
                default=default,
                expected=_probe(build, f.alias, args, section),
                law=law,
                owner=owner,
                schema=schema,
            )
        )
    return out


# ----------------------------------------------------------------------------- the reference


@attrs.frozen
class LawDoc:
    """A registered law (or solver) of a section and its parameters."""

    section: str
    name: str
    summary: str
    distribution: str
    is_default: bool
    keys: tuple[KeyDoc, ...]


def _laws(section: str) -> list[LawDoc]:
    kind = LAW_SECTIONS[section]
    position = section.split(".")[1] if section.startswith("walls.") else ""
    default = DEFAULT_LAWS[section]["law"]
    out = []
    for name, cls in sorted(registry.loadable(kind).items()):
        if position and getattr(cls, "position", position) not in ("", position):
            continue

        def build(table, cls=cls):
            return cls.from_table(table, section)

        owner = f"{cls.__module__}.{cls.__qualname__}"
        entry = registry.available(kind)[name]
        out.append(
            LawDoc(
                section,
                name,
                _summary(cls),
                entry.distribution,
                name == default,
                tuple(_class_docs(cls, section, build, name, owner)),
            )
        )
    return out


def _solvers() -> list[tuple[LawDoc, LawDoc | None]]:
    """Each registered solver's ``[engine]`` options and its particle section (if any)."""
    out = []
    for name, cls in sorted(registry.loadable("solver").items()):
        entry = registry.available("solver")[name]
        options = getattr(cls, "Options", None)
        keys: tuple[KeyDoc, ...] = ()
        if options is not None:

            def build(table, options=options):
                return options.from_table(table, "engine", extra_keys=("solver",))

            owner = f"{options.__module__}.{options.__qualname__}"
            keys = tuple(_class_docs(options, "engine", build, name, owner))
        engine = LawDoc(
            "engine", name, _summary(cls), entry.distribution, name == "continuum", keys
        )
        section = getattr(cls, "particle_section", None)
        part = None
        if section is not None:

            def build_part(table, section=section):
                return section.from_table(table, "particles", extra_keys=())

            owner = f"{section.__module__}.{section.__qualname__}"
            part = LawDoc(
                "particles",
                name,
                _summary(section),
                entry.distribution,
                False,
                tuple(_class_docs(section, "particles", build_part, name, owner)),
            )
        out.append((engine, part))
    return out


@attrs.frozen
class Reference:
    """The whole scene reference: the fixed keys, the laws of each law section, the solvers'
    options and particle sections."""

    fixed: tuple[KeyDoc, ...]
    laws: dict[str, list[LawDoc]]
    engines: list[LawDoc]
    particles: list[LawDoc]

    def keys(self) -> list[KeyDoc]:
        """Every documented key (a law parameter once per law that has it)."""
        out = list(self.fixed)
        for section in LAW_SECTIONS:
            out += [KeyDoc(f"{section}.law", "string", "The registered law's name.",
                           DEFAULT_LAWS[section]["law"],
                           " or ".join(repr(d.name) for d in self.laws[section]))]  # fmt: skip
            for law in self.laws[section]:
                out += law.keys
        for doc in (*self.engines, *self.particles):
            out += doc.keys
        return out


def reference() -> Reference:
    """Collect the reference from the installed granflow and its plugins."""
    return Reference(
        fixed=tuple(_fixed_doc(spec) for spec in SCENE_KEYS.values()),
        laws={section: _laws(section) for section in LAW_SECTIONS},
        engines=[e for e, _ in _solvers()],
        particles=[p for _, p in _solvers() if p is not None],
    )


# ----------------------------------------------------------------------------- text


def _key_text(doc: KeyDoc, indent: str = "") -> str:
    facts = [doc.kind]
    if doc.default is NO_DEFAULT:
        facts.append("no default")
    else:
        facts.append(f"default {format_value(doc.default)}")
    if doc.law:
        solver = doc.section in ("engine", "particles")
        facts.append(f"{'solver' if solver else doc.section + ' law'} '{doc.law}'")
    lines = [f"{indent}{doc.key}  ({'; '.join(facts)})"]
    sub = indent + "    "
    if doc.doc:
        lines.append(sub + doc.doc)
    if doc.units:
        lines.append(f"{sub}units: {_units_text(doc.units)}")
    if doc.expected:
        lines.append(f"{sub}accepts: {doc.expected}")
    if doc.exclusive:
        lines.append(f"{sub}exclusive with: {doc.exclusive}")
    return "\n".join(lines)


def _law_text(law: LawDoc) -> str:
    what = "solver" if law.section in ("engine", "particles") else "law"
    head = f"[{law.section}] {what} '{law.name}'" + (" (the default)" if law.is_default else "")
    lines = [head + f"  from {law.distribution}", "    " + law.summary]
    if not law.keys:
        lines.append("    (no parameters)")
    lines += [_key_text(k, "  ") for k in law.keys]
    return "\n".join(lines)


def all_keys(ref: Reference | None = None) -> list[str]:
    """Every name :func:`describe` takes: keys, sections and law sections' ``.law``."""
    ref = ref or reference()
    names = [k.key for k in ref.keys()] + [s for s in SECTIONS if s] + ["walls"]
    return sorted(set(names))


def describe(key: str = "") -> str:
    """The reference of a key (``protocol.J_final``, ``closure.gamma0``), a section
    (``protocol``, ``closure``, ``engine``) or, with no key, of every section.

    Raises :class:`GranflowError` for a name no scene holds, with the nearest one."""
    ref = reference()
    key = key.strip()
    if not key:
        return "\n\n".join(_section_text(ref, s) for s in SECTIONS)
    if key in SECTIONS or key == "walls":
        if key == "walls":
            return "\n\n".join(_section_text(ref, s) for s in ("walls.top", "walls.bottom"))
        return _section_text(ref, key)
    found = [k for k in ref.keys() if k.key == key]
    if found:
        return "\n".join(_key_text(k) for k in found)
    names = all_keys(ref)
    near = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean '{near[0]}'?" if near else ""
    raise GranflowError(
        f"--doc {key!r}: no scene key or section of that name{hint} (granflow show --doc "
        "lists them all)"
    )


def _section_text(ref: Reference, section: str) -> str:
    title = f"[{section}]" if section else "top level"
    lines = [f"{title}: {SECTIONS[section]}"]
    if section in LAW_SECTIONS:
        names = ", ".join(d.name for d in ref.laws[section])
        default = DEFAULT_LAWS[section]["law"]
        lines.append(f"  law = one of {names} (default {default!r}); its parameters:")
        lines += [_law_text(d) for d in ref.laws[section]]
    elif section == "engine":
        lines.append(_key_text(_fixed_doc(SCENE_KEYS["engine.solver"]), "  "))
        lines += [_law_text(d) for d in ref.engines]
    elif section == "particles":
        lines += [_law_text(d) for d in ref.particles]
    else:
        lines += [_key_text(k, "  ") for k in ref.fixed if k.section == section]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- reST


def _rst_escape(text: str) -> str:
    """Plain text for reST: the characters reST reads as markup are escaped."""
    return re.sub(r"([\\*`|_\[\]])", r"\\\1", text)


def _rst_doc(text: str) -> str:
    """A docstring description (already reST: ``literals``, :roles:) kept as it is."""
    return text


def _rst_table(keys: Iterable[KeyDoc], doc_is_rst: bool) -> list[str]:
    keys = list(keys)
    if not keys:
        return ["*(no parameters)*", ""]
    out = [".. list-table::", "   :header-rows: 1", "   :widths: 18 12 14 56", ""]
    out += ["   * - key", "     - type", "     - default", "     - description"]
    for k in keys:
        desc = _rst_doc(k.doc) if doc_is_rst else _rst_escape(k.doc)
        parts = [desc] if desc else []
        if k.units:
            parts.append(f"Units: {_rst_escape(_units_text(k.units))}.")
        if k.expected:
            parts.append(f"Accepts: {_rst_escape(k.expected)}.")
        if k.exclusive:
            parts.append(f"Exclusive with {_rst_escape(k.exclusive)}.")
        default = "" if k.default is NO_DEFAULT else f"``{format_value(k.default)}``"
        out += [
            f"   * - ``{k.leaf}``",
            f"     - {k.kind}",
            f"     - {default or '--'}",
            f"     - {' '.join(parts) or '--'}",
        ]
    return [*out, ""]


def _heading(text: str, char: str) -> list[str]:
    return [text, char * len(text), ""]


def reference_rst(ref: Reference | None = None) -> str:
    """The scene reference as a reStructuredText page (the documentation's
    ``scenes.rst``)."""
    ref = ref or reference()
    lines = _heading("Scene reference", "=")
    lines += [
        "Generated from the validators by :mod:`granflow.scenedoc` (also "
        "``granflow show --doc KEY`` and, as a JSON Schema, ``granflow show --schema``). "
        "Quantities are strings of one number and one unit, checked with pint; everything "
        "else is a plain TOML value. The *Accepts* entries quote the validators' own error "
        "messages.",
        "",
    ]
    for section, about in SECTIONS.items():
        title = f"[{section}]" if section else "Top level"
        lines += _heading(title, "-")
        lines += [_rst_escape(about), ""]
        if section in LAW_SECTIONS:
            default = DEFAULT_LAWS[section]["law"]
            lines += [f'``law`` (default ``"{default}"``) names one of these:', ""]
            for law in ref.laws[section]:
                lines += _law_rst(law)
        elif section == "engine":
            lines += _rst_table([_fixed_doc(SCENE_KEYS["engine.solver"])], False)
            for law in ref.engines:
                lines += _law_rst(law)
        elif section == "particles":
            for law in ref.particles:
                lines += _law_rst(law, solver=True)
        else:
            lines += _rst_table([k for k in ref.fixed if k.section == section], False)
    return "\n".join(lines) + "\n"


def _law_rst(law: LawDoc, solver: bool = False) -> list[str]:
    if law.section == "engine":
        title = f'solver = "{law.name}"'
    elif solver:
        title = f"with the ``{law.name}`` solver"
    else:
        title = f'law = "{law.name}"'
    head = title + (" (default)" if law.is_default else "")
    out = _heading(head, "~")
    out += [f"{_rst_doc(law.summary)} *({_rst_escape(law.distribution)})*", ""]
    return out + _rst_table(law.keys, True)


# ----------------------------------------------------------------------------- JSON Schema


def _object(keys: Iterable[KeyDoc], extra: dict | None = None) -> dict[str, Any]:
    props = {}
    for k in keys:
        schema = dict(k.schema)
        if k.doc and "description" not in schema:
            schema["description"] = k.doc
        props[k.leaf] = schema
    return {"type": "object", "properties": {**props, **(extra or {})},
            "additionalProperties": False}  # fmt: skip


def _laws_schema(laws: list[LawDoc], key: str) -> dict[str, Any]:
    branches = []
    for law in laws:
        branch = _object(law.keys, {key: {"const": law.name}})
        branch["title"] = law.name
        if law.summary:
            branch["description"] = law.summary
        if not law.is_default:
            branch["required"] = [key]
        branches.append(branch)
    return {"anyOf": branches} if branches else {"type": "object"}


def json_schema(ref: Reference | None = None) -> dict[str, Any]:
    """A JSON Schema (draft 2020-12) of a scene: the types, defaults, bounds, choices and
    descriptions of every key, the law tables as one branch per registered law.

    Checks across keys (only one of J_final, pressure_final ...; phi_SS(J) > 0; a
    [layer] for the continuum solver only; the memory bound) are left to
    :func:`granflow.load_scene`: a scene the schema accepts may still be refused, one it
    refuses always is."""
    ref = ref or reference()
    fixed = {s: [k for k in ref.fixed if k.section == s] for s in SECTIONS}
    props: dict[str, Any] = {k.leaf: {**k.schema, "description": k.doc} for k in fixed[""]}
    for section in ("suspension", "protocol", "layer"):
        props[section] = {**_object(fixed[section]), "description": SECTIONS[section]}
    for section in ("rheology", "closure", "drag"):
        props[section] = {**_laws_schema(ref.laws[section], "law"),
                          "description": SECTIONS[section]}  # fmt: skip
    props["walls"] = {
        "type": "object",
        "properties": {p: {**_laws_schema(ref.laws[f"walls.{p}"], "law"),
                           "description": SECTIONS[f"walls.{p}"]}
                       for p in ("top", "bottom")},
        "additionalProperties": False,
    }  # fmt: skip
    solver = fixed["engine"][0]
    engines = []
    for law in ref.engines:
        branch = _object(law.keys, {"solver": {**solver.schema, "const": law.name}})
        branch["title"] = law.name
        if not law.is_default:
            branch["required"] = ["solver"]
        engines.append(branch)
    props["engine"] = {"anyOf": engines, "description": SECTIONS["engine"]}
    particles = [_object(p.keys) for p in ref.particles]
    props["particles"] = (
        {"anyOf": particles} if len(particles) > 1 else particles[0] if particles else {}
    )
    props["particles"]["description"] = SECTIONS["particles"]
    props["derived"] = {"type": "object", "description": SECTIONS["derived"]}
    from granflow import __version__

    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"granflow-scene-{__version__}",
        "title": "granflow scene",
        "description": (
            "A granflow scene (TOML, here as JSON). Generated by granflow.scenedoc from the "
            "validators of granflow " + __version__ + " and its installed plugins."
        ),
        "type": "object",
        "properties": props,
        "additionalProperties": False,
    }
