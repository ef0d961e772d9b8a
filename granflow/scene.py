"""Scenes: the attrs tree of a run's configuration, loaded from TOML and checked for units.

A scene comes from a TOML file or a built-in name (``granflow/scenes/NAME.toml``), with
``--set section.key=value`` overrides (reading and overriding the raw table:
:mod:`granflow.scenetable`). :func:`load_scene` checks every key (units with pint,
ranges, unknown keys with a "did you mean"), fills defaults, builds the laws through the
registry and returns a frozen :class:`Scene` in engine (dimensionless) units. Every error is a
:class:`~granflow.errors.SceneError` naming the key, what was expected and what was given.

:meth:`Scene.to_dict` gives the resolved scene (plain TOML/JSON values, quantities as strings);
loading it again gives an equal scene.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np
import pint

from granflow import registry, units
from granflow.errors import LawNotFoundError, SceneError, UnknownKeyError
from granflow.laws.closures import Closure
from granflow.laws.drags import Drag, bidisperse_radii
from granflow.laws.rheology import SteadyRheology
from granflow.laws.walls import Wall
from granflow.protocol import Schedule
from granflow.scenetable import (
    EXCLUSIVE_PROTOCOL_KEYS,
    apply_overrides,
    check_values,
    read_scene_table,
)

SECTIONS = (
    "title",
    "dimension",
    "suspension",
    "rheology",
    "closure",
    "drag",
    "walls",
    "protocol",
    "layer",
    "particles",
    "engine",
    "derived",
)

DEFAULT_LAWS = {
    "rheology": {"law": "power-law"},
    "closure": {"law": "darcy-reynolds"},
    "drag": {"law": "stokes"},
    "walls.top": {"law": "pressure"},
    "walls.bottom": {"law": "fixed"},
}

DEFAULT_PROFILE_STRAINS = (0.0, 0.01, 0.1, 1.0, 10.0, 50.0)


class _NoDefault:
    """The default of a key the scene must give (or that is computed)."""

    def __repr__(self) -> str:
        return "NO_DEFAULT"


NO_DEFAULT = _NoDefault()


@attrs.frozen
class SceneKey:
    """One key of a section granflow reads itself (not a law's or a solver's table).

    The validators of :func:`build_scene` take the key's default, units and bounds from
    here, and the scene reference (:mod:`granflow.scenedoc`: the documentation,
    ``granflow show --doc KEY``, the JSON Schema) is generated from the same object, so the
    two cannot drift apart.

    Attributes
    ----------
    key : str
        ``section.key`` (``title`` and ``dimension`` are top-level).
    kind : str
        ``"string"``, ``"integer"``, ``"number"``, ``"quantity"`` (a string such as
        ``"1 mPa*s"`` checked by pint), ``"choice"`` (one of ``choices``), ``"strains"`` (a
        list of strains) or ``"schedule"`` (a list of segment tables).
    doc : str
        What the key means.
    default : object
        The value a scene that leaves the key out gets (:data:`NO_DEFAULT`: none).
    units : str
        The pint dimensionality of a quantity; ``"pressure"`` for a pressure (a force per
        length in 2D, per area in 3D).
    lo, hi, lo_open, integer : bounds of a number, as :func:`_number` checks them (``hi``
        may name another key, such as ``"protocol.strain"``).
    what : str or None
        The phrase of the error message; None: built from the bounds.
    choices : tuple
        The allowed values of a ``"choice"``.
    exclusive : str
        The other keys of which a scene gives only one (documentation).
    """

    key: str
    kind: str
    doc: str
    default: Any = NO_DEFAULT
    units: str = ""
    lo: float | None = None
    hi: float | str | None = None
    lo_open: bool = False
    integer: bool = False
    what: str | None = None
    choices: tuple = ()
    exclusive: str = ""

    @property
    def expected(self) -> str:
        """What the validator accepts, in its error messages' words."""
        if self.what is not None:
            return self.what
        if self.kind == "choice":
            return " or ".join(repr(c) for c in self.choices)
        if self.kind in ("number", "integer"):
            return _expected_number(self.lo, self.hi, self.lo_open, self.kind == "integer")
        return ""

    def number(self, value, **bounds):
        """``value`` checked as this key's number (``bounds`` replace ``lo``/``hi``/``what``
        where they depend on other keys)."""
        kw = {"lo": self.lo, "hi": self.hi, "lo_open": self.lo_open, "what": self.what}
        kw.update(bounds)
        if isinstance(kw["hi"], str):
            raise TypeError(f"{self.key}: give the value of {kw['hi']} as hi")
        return _number(self.key, value, integer=self.kind == "integer", **kw)


def _keys(*keys: SceneKey) -> dict[str, SceneKey]:
    return {k.key: k for k in keys}


#: the keys of the sections :func:`build_scene` reads itself, in the order of the reference
SCENE_KEYS: dict[str, SceneKey] = _keys(
    SceneKey(
        "title",
        "string",
        "A free description of the scene (figures state the resolved parameters themselves).",
        default="",
        what="a string",
    ),
    SceneKey(
        "dimension",
        "choice",
        "2 for the paper's monolayer (pressures are forces per length), 3 for a 3-D "
        "suspension (pressures in Pa).",
        default=2,
        choices=(2, 3),
        what="2 or 3",
    ),
    SceneKey(
        "suspension.fluid_viscosity",
        "quantity",
        "The fluid viscosity eta_f (with the shear rate and a, it sets the stress unit).",
        default="1 mPa*s",
        units=units.VISCOSITY,
        what="a positive quantity",
    ),
    SceneKey(
        "suspension.mean_radius",
        "quantity",
        "The mean particle radius a (the mean of the two radii): the length unit.",
        default="50 um",
        units=units.LENGTH,
        what="a positive quantity",
    ),
    SceneKey(
        "suspension.size_ratio",
        "number",
        "The bidisperse size ratio a_large/a_small.",
        default=1.4,
        lo=1.0,
        what="a size ratio a_large/a_small >= 1",
    ),
    SceneKey(
        "protocol.shear_rate",
        "quantity",
        "The shear rate gammadot before the step (the time unit is 1/gammadot: time is strain).",
        default="10 1/s",
        units=units.RATE,
        what="a positive shear rate",
    ),
    SceneKey(
        "protocol.J_initial",
        "number",
        "The viscous number J = eta_f gammadot / P_ext of the steady state before the step "
        "(0: a jammed start at phi_c).",
        lo=0.0,
        what="a viscous number >= 0 (0: jammed start)",
        exclusive="pressure_initial",
    ),
    SceneKey(
        "protocol.pressure_initial",
        "quantity",
        "The imposed pressure before the step, in place of J_initial.",
        units="pressure",
        what="a force per length > 0 (2D), a pressure > 0 (3D)",
        exclusive="J_initial",
    ),
    SceneKey(
        "protocol.J_final",
        "number",
        "The viscous number after the step.",
        lo=0.0,
        lo_open=True,
        what="a viscous number > 0",
        exclusive="pressure_final, shear_rate_final, schedule",
    ),
    SceneKey(
        "protocol.pressure_final",
        "quantity",
        "The imposed pressure after the step (the shear rate kept): step_by = 'pressure'.",
        units="pressure",
        what="a force per length > 0 (2D), a pressure > 0 (3D)",
        exclusive="J_final, shear_rate_final, schedule",
    ),
    SceneKey(
        "protocol.shear_rate_final",
        "quantity",
        "The shear rate after the step (the pressure kept): step_by = 'shear_rate'.",
        units=units.RATE,
        what="a positive shear rate",
        exclusive="J_final, pressure_final, schedule",
    ),
    SceneKey(
        "protocol.schedule",
        "schedule",
        "J_ext(strain) after the step: a list of segments {strain, J, kind = 'step' or "
        "'ramp'} starting with a step at strain 0; a ramp is log-linear in J from the "
        "previous segment.",
        what="a list of tables [{strain = ..., J = ..., kind = 'step'|'ramp'}, ...]",
        exclusive="J_final, pressure_final, shear_rate_final",
    ),
    SceneKey(
        "protocol.step_by",
        "choice",
        "What changes at the steps (only the dimensional P_ext series depends on it); "
        "implied by pressure_final and shear_rate_final.",
        default="pressure",
        choices=("pressure", "shear_rate"),
    ),
    SceneKey(
        "protocol.strain",
        "number",
        "The strain run after the step.",
        default=50.0,
        lo=0.0,
        lo_open=True,
        what="a strain > 0",
    ),
    SceneKey(
        "protocol.record_profiles_at",
        "strains",
        "The strains of the recorded profiles (0: just after the step); default "
        f"{', '.join(f'{x:g}' for x in DEFAULT_PROFILE_STRAINS)} up to protocol.strain, and "
        "protocol.strain itself.",
        default=DEFAULT_PROFILE_STRAINS,
        lo=0.0,
        hi="protocol.strain",
        what="a list of strains in [0, protocol.strain]",
    ),
    SceneKey(
        "protocol.records_per_decade",
        "integer",
        "Series records per decade of strain, log-spaced from first_record (and again after "
        "every later jump of J_ext).",
        default=25,
        lo=1,
    ),
    SceneKey(
        "protocol.first_record",
        "number",
        "The strain of the first log-spaced record after the step.",
        default=1e-4,
        lo=0.0,
        lo_open=True,
        hi="protocol.strain",
        what="a strain in (0, protocol.strain]",
    ),
    SceneKey(
        "layer.height_over_a",
        "number",
        "The continuum layer's initial height H_i/a (the continuum solver's geometry).",
        lo=0,
        lo_open=True,
        what="the initial layer height H_i/a (> 0)",
    ),
    SceneKey(
        "engine.solver",
        "string",
        "The registered solver that runs the scene; the rest of [engine] are its options.",
        default="continuum",
        what="the name of a registered solver",
    ),
)


def _default(key: str):
    """The default of a :data:`SCENE_KEYS` key (what its validator fills in)."""
    return SCENE_KEYS[key].default


@attrs.frozen
class Suspension:
    """Fluid and particles. ``mean_radius`` is ``a``, the mean of the two radii."""

    fluid_viscosity: pint.Quantity
    mean_radius: pint.Quantity
    size_ratio: float = _default("suspension.size_ratio")

    @property
    def radii(self) -> tuple[float, float]:
        """Small and large radii in units of ``a``."""
        return bidisperse_radii(self.size_ratio)


@attrs.frozen
class Walls:
    top: Wall
    bottom: Wall


@attrs.frozen
class Protocol:
    """The step in ``J_ext``: before it the steady state at ``J_initial``, after it
    ``schedule`` (``J_ext(strain)``), run to ``strain``.

    ``step_by`` says what changes at the steps: ``"pressure"`` (shear rate fixed) or
    ``"shear_rate"`` (pressure fixed); it only matters for dimensional output.
    """

    shear_rate: pint.Quantity
    schedule: Schedule
    strain: float
    record_profiles_at: tuple[float, ...]
    records_per_decade: int = _default("protocol.records_per_decade")
    first_record: float = _default("protocol.first_record")
    step_by: str = _default("protocol.step_by")
    #: the step's keys as the scene gave them (``J_initial`` or ``pressure_initial``, and one
    #: of ``J_final``, ``pressure_final``, ``shear_rate_final``, ``schedule``): the resolved
    #: scene keeps them, so overrides of the suspension keep given pressures fixed
    given: tuple[tuple[str, Any], ...] = attrs.field(default=(), eq=False)

    def record_strains(self) -> tuple[float, ...]:
        """The strains of the series records, the same for every engine: 0 (just after the
        step), log-spaced from ``first_record`` with ``records_per_decade`` (dense right
        after the step), the grid started again after every later jump of ``J_ext`` (each
        transient is resolved alike), the jumps and kinks themselves, the profile strains
        and the final strain. Sorted, unique, within ``[0, strain]``; a grid strain within
        1e-9 (relative) of one of the exact strains is that strain."""
        end = self.strain
        jumps = tuple(self.schedule.jumps())
        exact = sorted({0.0, end, *self.record_profiles_at, *jumps, *self.schedule.kinks()})
        starts = [0.0, *jumps]
        grid = []
        for n, s0 in enumerate(starts):
            s1 = starts[n + 1] if n + 1 < len(starts) else end
            k = 0
            while True:
                s = s0 + self.first_record * 10.0 ** (k / self.records_per_decade)
                if s >= s1 * (1 - 1e-12):
                    break
                grid.append(float(s))
                k += 1
        ex = np.asarray(exact)
        out = set(exact)
        for s in grid:
            i = int(np.argmin(np.abs(ex - s)))
            out.add(float(ex[i]) if abs(ex[i] - s) <= 1e-9 * max(abs(s), 1e-300) else s)
        return tuple(sorted(x for x in out if 0.0 <= x <= end))

    @property
    def J_initial(self) -> float:
        return self.schedule.J_initial

    @property
    def J_final(self) -> float:
        return self.schedule.J_final


@attrs.frozen
class Layer:
    """Continuum geometry: the initial layer height ``H_i / a``."""

    height_over_a: float


@attrs.frozen
class Engine:
    """The solver (its registered name) and its options (the rest of ``[engine]``)."""

    solver: str
    options: Any


@attrs.frozen
class Scene:
    """A resolved scene in engine units (see :mod:`granflow.units`)."""

    dimension: int
    suspension: Suspension
    rheology: SteadyRheology
    closure: Closure
    drag: Drag
    walls: Walls
    protocol: Protocol
    layer: Layer | None
    particles: Any  # the particle engine's section object, or None
    engine: Engine
    title: str = ""
    source: str = attrs.field(default="", eq=False)

    @property
    def scales(self) -> units.Scales:
        return units.Scales(
            length=self.suspension.mean_radius,
            viscosity=self.suspension.fluid_viscosity,
            shear_rate=self.protocol.shear_rate,
            dimension=self.dimension,
        )

    @property
    def phi_initial(self) -> float:
        """Uniform area fraction of the initial steady state (``phi_c`` for a jammed start)."""
        return _phi_initial(self.rheology, self.protocol.J_initial)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene: plain values, quantities as strings, laws as tables."""
        q = units.quantity_string
        p = self.protocol
        out: dict[str, Any] = {
            "title": self.title,
            "dimension": self.dimension,
            "suspension": {
                "fluid_viscosity": q(self.suspension.fluid_viscosity),
                "mean_radius": q(self.suspension.mean_radius),
                "size_ratio": self.suspension.size_ratio,
            },
            "rheology": self.rheology.to_table(),
            "closure": self.closure.to_table(),
            "drag": self.drag.to_table(),
            "walls": {"top": self.walls.top.to_table(), "bottom": self.walls.bottom.to_table()},
            "protocol": {
                "shear_rate": q(p.shear_rate),
                **(dict(p.given) or {"J_initial": p.J_initial, "schedule": p.schedule.to_table()}),
                "step_by": p.step_by,
                "strain": p.strain,
                "record_profiles_at": list(p.record_profiles_at),
                "records_per_decade": p.records_per_decade,
                "first_record": p.first_record,
            },
            "engine": {"solver": self.engine.solver, **_options_table(self.engine.options)},
        }
        if self.layer is not None:
            out["layer"] = {"height_over_a": self.layer.height_over_a}
        if self.particles is not None:
            out["particles"] = _options_table(self.particles)
        out["derived"] = {
            "J_initial": p.J_initial,
            "J_final": p.J_final,
            "schedule": p.schedule.to_table(),
            "phi_initial": self.phi_initial,
            "note": "output only: recomputed from the keys above when the scene is loaded",
        }
        return out

    def with_overrides(self, overrides: Mapping[str, Any] | Sequence[str]) -> Scene:
        """A new scene with ``section.key`` overrides applied to the resolved scene."""
        return load_scene(self.to_dict(), overrides, source_name=self.source)


def _phi_initial(rheology, J_initial: float) -> float:
    return float(rheology.phi_c if J_initial == 0 else rheology.phi_ss(J_initial))


def _options_table(obj) -> dict[str, Any]:
    if obj is None:
        return {}
    if hasattr(obj, "to_table"):
        return {k: v for k, v in obj.to_table().items() if k != "law"}
    return {f.alias: getattr(obj, f.name) for f in attrs.fields(type(obj)) if f.init}


# ----------------------------------------------------------------------------- loading


def load_scene(
    source: str | Path | Mapping = "dilation", overrides=None, *, source_name: str | None = None
) -> Scene:
    """Load, check and resolve a scene.

    Parameters
    ----------
    source : str, Path or mapping
        A TOML file, a built-in scene name (``granflow scenes`` lists them) or a raw table.
    overrides : mapping or sequence of str, optional
        ``{"protocol.J_final": 0.05}`` or ``["protocol.J_final=0.05", ...]``.
    """
    raw, where = read_scene_table(source)
    raw = apply_overrides(raw, overrides)
    check_values(raw)
    return build_scene(raw, source_name or where)


def _take(table: dict, section: str, known: Sequence[str]) -> dict:
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise SceneError(section, "a table", table)
    for key in table:
        if key not in known:
            raise UnknownKeyError(f"{section}.{key}", list(known))
    return dict(table)


def _positive_quantity(spec: SceneKey, table: Mapping[str, Any]) -> pint.Quantity:
    """The quantity ``spec`` names in ``table`` (its default if absent), > 0."""
    leaf = spec.key.rsplit(".", 1)[-1]
    q = units.parse_quantity(spec.key, table.get(leaf, spec.default), spec.units)
    if not q.magnitude > 0:
        raise SceneError(spec.key, spec.expected, units.quantity_string(q))
    return q


def _number(key, value, *, lo=None, hi=None, lo_open=False, integer=False, what=None):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (not integer or float(value).is_integer())
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        raise SceneError(key, what or _expected_number(lo, hi, lo_open, integer), value)
    return int(value) if integer else float(value)


def _expected_number(lo=None, hi=None, lo_open=False, integer=False) -> str:
    """``"an integer >= 1"``, ``"a number > 0 and <= 5"``: what :func:`_number` asks for."""
    kind = "an integer" if integer else "a number"
    rng = []
    if lo is not None:
        rng.append(f"{'>' if lo_open else '>='} {lo}")
    if hi is not None:
        rng.append(f"<= {hi}")
    return kind + (" " + " and ".join(rng) if rng else "")


PROTOCOL_KEYS = (
    "shear_rate",
    "J_initial",
    "pressure_initial",
    "J_final",
    "pressure_final",
    "shear_rate_final",
    "schedule",
    "step_by",
    "strain",
    "record_profiles_at",
    "records_per_decade",
    "first_record",
)


def build_scene(raw: Mapping[str, Any], source: str = "") -> Scene:
    """Check and resolve a raw scene table (see :func:`load_scene`)."""
    raw = dict(raw)
    for key in raw:
        if key not in SECTIONS:
            raise UnknownKeyError(key, list(SECTIONS))
    title = raw.get("title", _default("title"))
    if not isinstance(title, str):
        raise SceneError("title", SCENE_KEYS["title"].expected, title)
    dim_key = SCENE_KEYS["dimension"]
    dimension = raw.get("dimension", dim_key.default)
    if type(dimension) is not int or dimension not in dim_key.choices:
        raise SceneError("dimension", dim_key.expected, dimension)

    # suspension
    sus = _take(
        raw.get("suspension"), "suspension", ("fluid_viscosity", "mean_radius", "size_ratio")
    )
    eta, radius = (
        _positive_quantity(SCENE_KEYS[key], sus)
        for key in ("suspension.fluid_viscosity", "suspension.mean_radius")
    )
    ratio_key = SCENE_KEYS["suspension.size_ratio"]
    ratio = ratio_key.number(sus.get("size_ratio", ratio_key.default))
    suspension = Suspension(eta, radius, ratio)

    # laws
    def law(kind, key, table):
        if table is None:
            table = DEFAULT_LAWS[key]
        elif isinstance(table, dict) and "law" not in table:
            table = {"law": DEFAULT_LAWS[key]["law"], **table}  # parameters of the default law
        return registry.build(kind, table, key)

    rheology = law("rheology", "rheology", raw.get("rheology"))
    closure = law("closure", "closure", raw.get("closure"))
    drag = law("drag", "drag", raw.get("drag"))
    with registry.plugin_code(drag, "resolving [drag] for the size ratio"):
        drag = drag.resolve(ratio)
    walls_raw = _take(raw.get("walls"), "walls", ("top", "bottom"))
    top = law("wall", "walls.top", walls_raw.get("top"))
    bottom = law("wall", "walls.bottom", walls_raw.get("bottom"))
    for key, w, pos in (("walls.top", top, "top"), ("walls.bottom", bottom, "bottom")):
        if getattr(w, "position", pos) not in ("", pos):
            raise SceneError(f"{key}.law", f"a {pos} wall law", w.name)
    walls = Walls(top, bottom)

    with registry.plugin_code(rheology, "computing phi_SS(J) of the protocol"):
        protocol = _protocol(
            _take(raw.get("protocol"), "protocol", PROTOCOL_KEYS), suspension, dimension, rheology
        )
        phi_i = _phi_initial(rheology, protocol.J_initial)
    with registry.plugin_code(closure, "checking the initial state"):
        closure.check_initial_state(phi_i, protocol.J_initial, rheology)

    # engine: the solver owns the rest of [engine] and its geometry section
    eng = raw.get("engine") or {}
    if not isinstance(eng, dict):
        raise SceneError("engine", "a table", eng)
    eng = dict(eng)
    solver_name = eng.pop("solver", _default("engine.solver"))
    if not isinstance(solver_name, str):
        raise SceneError("engine.solver", SCENE_KEYS["engine.solver"].expected, solver_name)
    try:
        solver_cls = registry.get("solver", solver_name)
    except LawNotFoundError as exc:
        raise SceneError("engine.solver", "a registered solver", solver_name, str(exc)) from None
    options_cls = getattr(solver_cls, "Options", None)
    if options_cls is None:
        if eng:
            raise UnknownKeyError(f"engine.{next(iter(eng))}", ["solver"])
        options = None
    else:
        with registry.plugin_code(solver_cls, "when building its [engine] options"):
            options = options_cls.from_table(eng, "engine", extra_keys=("solver",))

    uses = set(getattr(solver_cls, "sections", ()))
    if getattr(solver_cls, "particle_section", None) is not None:
        uses.add("particles")
    for section in ("layer", "particles"):
        if raw.get(section) is not None and section not in uses:
            raise SceneError(
                section,
                f"no [{section}] section for the '{solver_name}' solver "
                f"(it uses {', '.join(sorted(uses)) or 'no geometry section'})",
                "a table",
            )
    layer = None
    if raw.get("layer") is not None:
        lay = _take(raw["layer"], "layer", ("height_over_a",))
        height = SCENE_KEYS["layer.height_over_a"]
        if "height_over_a" not in lay:
            raise SceneError(height.key, height.expected, None)
        layer = Layer(height.number(lay["height_over_a"], what=None))
    particles = None
    section_cls = getattr(solver_cls, "particle_section", None)
    if section_cls is not None:
        with registry.plugin_code(solver_cls, "when building its [particles] section"):
            particles = section_cls.from_table(
                raw.get("particles") or {}, "particles", extra_keys=()
            )
    _check_memory(protocol, options)

    scene = Scene(
        dimension=dimension,
        suspension=suspension,
        rheology=rheology,
        closure=closure,
        drag=drag,
        walls=walls,
        protocol=protocol,
        layer=layer,
        particles=particles,
        engine=Engine(solver_name, options),
        title=title,
        source=source,
    )
    check = getattr(solver_cls, "check_scene", None)
    if check is not None:
        with registry.plugin_code(solver_cls, "checking the scene"):
            check(scene)
    return scene


# ----------------------------------------------------------------------------- memory bounds

#: bytes each series record costs: up to 32 series of 8 bytes, plus the Python float, list and
#: set entries of :meth:`Protocol.record_strains` (a generous estimate)
RECORD_BYTES = 512
#: bytes each continuum cell costs (state, banded Jacobian, work arrays; generous)
CELL_BYTES = 512
#: bytes of one profile per cell (y/a, phi, P_p/P_ext and a spare, 8 bytes each)
PROFILE_CELL_BYTES = 32


def memory_bytes() -> float:
    """The memory a run may use: the machine's physical memory (``os.sysconf``), or the
    cgroup's limit if lower (containers, batch jobs). ``inf`` if neither can be read."""
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        total = math.inf
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, float(text))
    return total


def format_bytes(n: float) -> str:
    """``3.2 GB`` (decimal units)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} bytes"


def estimated_records(protocol: Protocol) -> float:
    """The number of series records :meth:`Protocol.record_strains` gives, without building
    them: ``records_per_decade`` per decade from ``first_record`` to the end of each
    transient, plus the exact strains."""
    end = protocol.strain
    starts = [0.0, *protocol.schedule.jumps()]
    n = 2.0 + len(protocol.record_profiles_at) + len(starts) + len(protocol.schedule.kinks())
    for i, s0 in enumerate(starts):
        span = (starts[i + 1] if i + 1 < len(starts) else end) - s0
        if span > protocol.first_record:
            n += protocol.records_per_decade * math.log10(span / protocol.first_record) + 1
    return n


def _check_memory(protocol: Protocol, options) -> None:
    """Refuse a scene whose records (or continuum cells) cannot fit in this machine's memory,
    before a solver starts allocating them (100 million records per decade would otherwise
    run without end while the memory grows)."""
    limit = memory_bytes()
    records = estimated_records(protocol)
    need = records * RECORD_BYTES
    if need > limit:
        raise SceneError(
            "protocol.records_per_decade",
            f"a record count that fits in memory (about {records:.3g} records x {RECORD_BYTES} "
            f"bytes = {format_bytes(need)}, more than the {format_bytes(limit)} of this machine)",
            protocol.records_per_decade,
        )
    cells = getattr(options, "cells", None)
    if isinstance(cells, int) and not isinstance(cells, bool):
        per_cell = CELL_BYTES + PROFILE_CELL_BYTES * len(protocol.record_profiles_at)
        cell_need = cells * per_cell
        if need + cell_need > limit:
            raise SceneError(
                "engine.cells",
                f"a cell count that fits in memory (about {cells:.3g} cells x {per_cell} "
                f"bytes = {format_bytes(cell_need)}, more than the {format_bytes(limit)} of "
                "this machine)",
                cells,
            )


def _protocol(p: dict, suspension: Suspension, dimension: int, rheology) -> Protocol:
    gd = _positive_quantity(SCENE_KEYS["protocol.shear_rate"], p)
    scales = units.Scales(suspension.mean_radius, suspension.fluid_viscosity, gd, dimension)
    pdim = units.pressure_dimension(dimension)
    pname = "a force per length" if dimension == 2 else "a pressure"

    # before the step
    if "J_initial" in p and "pressure_initial" in p:
        raise SceneError(
            "protocol.pressure_initial", "either J_initial or pressure_initial", "both"
        )
    if "pressure_initial" in p:
        Pi = units.parse_quantity("protocol.pressure_initial", p["pressure_initial"], pdim)
        if not Pi.magnitude > 0:
            raise SceneError("protocol.pressure_initial", f"{pname} > 0", units.quantity_string(Pi))
        J_i = scales.viscous_number(Pi, gd)
    elif "J_initial" in p:
        J_i = SCENE_KEYS["protocol.J_initial"].number(p["J_initial"])
    else:
        raise SceneError(
            "protocol.J_initial", "the viscous number before the step (or pressure_initial)", None
        )

    # after the step
    initials, final_keys = EXCLUSIVE_PROTOCOL_KEYS
    finals = [k for k in final_keys if k in p]
    if len(finals) > 1:
        raise SceneError(f"protocol.{finals[1]}", f"only one of {', '.join(finals)}", "both")
    if not finals:
        raise SceneError(
            "protocol.J_final",
            "the viscous number after the step (or pressure_final, shear_rate_final, schedule)",
            None,
        )
    step_key = SCENE_KEYS["protocol.step_by"]
    step_by = p.get("step_by", step_key.default)
    if step_by not in step_key.choices:
        raise SceneError("protocol.step_by", step_key.expected, step_by)
    which = finals[0]
    implied = {"pressure_final": "pressure", "shear_rate_final": "shear_rate"}.get(which)
    if implied and "step_by" in p and step_by != implied:
        raise SceneError(
            "protocol.step_by", f"'{implied}' (implied by {which}) or no step_by", step_by
        )
    if step_by == "shear_rate" and J_i == 0:
        raise SceneError(
            "protocol.step_by",
            "'pressure' for a jammed start (J_initial = 0: no finite initial pressure to keep)",
            step_by,
        )
    given = [(k, p[k]) for k in initials if k in p] + [(which, p[which])]
    if which == "schedule":
        schedule = Schedule.from_table(J_i, p["schedule"])
    else:
        if which == "J_final":
            J_f = SCENE_KEYS["protocol.J_final"].number(p["J_final"])
        elif which == "pressure_final":
            Pf = units.parse_quantity("protocol.pressure_final", p["pressure_final"], pdim)
            if not Pf.magnitude > 0:
                raise SceneError(
                    "protocol.pressure_final", f"{pname} > 0", units.quantity_string(Pf)
                )
            J_f = scales.viscous_number(Pf, gd)
            step_by = "pressure"
        else:
            gdf = units.parse_quantity(
                "protocol.shear_rate_final", p["shear_rate_final"], units.RATE
            )
            if not gdf.magnitude > 0:
                raise SceneError(
                    "protocol.shear_rate_final", "a positive shear rate", units.quantity_string(gdf)
                )
            if J_i == 0:
                raise SceneError(
                    "protocol.shear_rate_final",
                    "J_initial > 0 (a shear-rate step needs a finite initial pressure)",
                    units.quantity_string(gdf),
                )
            J_f = J_i * float((gdf / gd).to("dimensionless").magnitude)
            step_by = "shear_rate"
        schedule = Schedule.single_step(J_i, J_f)

    # every imposed J must have a positive steady fraction; the error names the key the
    # scene gave (a pressure or a shear rate is named as such, with the J it implies)
    initial = "pressure_initial" if "pressure_initial" in p else "J_initial"
    Js = [J_i] + [g.J for g in schedule.segments]
    for n, J in enumerate(Js):
        name = initial if n == 0 else which
        key = f"protocol.schedule[{n - 1}].J" if n and which == "schedule" else f"protocol.{name}"
        phi = float(rheology.phi_ss(J)) if J > 0 else rheology.phi_c
        if not phi > 0:
            if name in ("J_initial", "J_final", "schedule"):
                raise SceneError(key, "a viscous number with phi_SS(J) > 0 for this rheology", J)
            what = {
                "pressure_initial": pname,
                "pressure_final": pname,
                "shear_rate_final": "a shear rate",
            }[name]
            raise SceneError(
                key,
                f"{what} giving a viscous number with phi_SS(J) > 0 for this rheology "
                f"(it gives J = {J:.3g})",
                p[name],
            )

    strain = SCENE_KEYS["protocol.strain"].number(p.get("strain", _default("protocol.strain")))
    if "record_profiles_at" in p:
        rpa = p["record_profiles_at"]
        if not isinstance(rpa, list):
            raise SceneError("protocol.record_profiles_at", "a list of strains", rpa)
        strains = []
        for n, s in enumerate(rpa):
            strains.append(
                _number(
                    f"protocol.record_profiles_at[{n}]",
                    s,
                    lo=SCENE_KEYS["protocol.record_profiles_at"].lo,
                    hi=strain,
                    what=f"a strain in [0, {strain:g}]",
                )
            )
        rpa = tuple(sorted(set(strains)))
    else:
        rpa = tuple(s for s in _default("protocol.record_profiles_at") if s <= strain)
        if strain not in rpa:
            rpa = (*rpa, strain)
    rpd_key = SCENE_KEYS["protocol.records_per_decade"]
    rpd = rpd_key.number(p.get("records_per_decade", rpd_key.default))
    first_key = SCENE_KEYS["protocol.first_record"]
    first = first_key.number(
        p.get("first_record", first_key.default), hi=strain, what=f"a strain in (0, {strain:g}]"
    )
    late = [n for n, g in enumerate(schedule.segments) if g.strain > strain]
    if late:
        n = late[0]
        raise SceneError(
            f"protocol.schedule[{n}].strain",
            f"a strain within the run (<= protocol.strain = {strain:g})",
            schedule.segments[n].strain,
        )
    return Protocol(gd, schedule, strain, rpa, rpd, first, step_by, tuple(given))
