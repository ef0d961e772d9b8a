"""The one pint registry of granflow, quantity parsing and dimensionless scales.

Engines work in dimensionless units: length ``a`` (mean particle radius), time ``1/gammadot``
(so time is strain), stress ``eta_f * gammadot`` (times ``a`` in 2D, where a pressure is a force
per length). Pint is only used at the boundary: scene files, the CLI and run-store metadata.
:func:`external_pressure` turns a run's ``J_ext`` into the imposed pressure ``P_ext`` in
:func:`pressure_units` (the ``P_ext`` series of a run store).
"""

from __future__ import annotations

import functools
import math
import os
import pickle
import re
from collections.abc import Mapping
from typing import Any

import attrs
import numpy as np
import pint

from granflow.errors import SceneError

#: where pint keeps its parsed unit definitions between processes (``$GRANFLOW_UNIT_CACHE``;
#: ``none`` turns the cache off); by default pint's own user cache folder
CACHE_ENV = "GRANFLOW_UNIT_CACHE"


def make_registry(cache_folder: str | os.PathLike | None = ":auto:") -> pint.UnitRegistry:
    """pint's default registry, its parsed definitions cached on disk.

    Parsing pint's definition files is a fixed cost of every process; pint caches the parsed
    result (keyed by the files' content and pint's version, so an upgrade or an edited file is
    parsed again) in ``cache_folder`` (``":auto:"``: pint's folder in the user cache,
    ``~/.cache/pint`` on Linux), and a process that finds it loads it instead of parsing
    (``benchmarks/startup.py``).
    A folder that cannot be created or written (a read-only home, a full disk) falls back to
    parsing the files, with the same registry; ``None`` does not use the cache.
    """
    if cache_folder is not None:
        try:
            return pint.UnitRegistry(cache_folder=cache_folder)
        except (OSError, EOFError, ValueError, pickle.UnpicklingError, AttributeError):
            pass  # a cache that cannot be written or read back: parse the files instead
    return pint.UnitRegistry()


def _cache_folder() -> str | None:
    value = os.environ.get(CACHE_ENV, "").strip()
    if not value:
        return ":auto:"
    return None if value.lower() in ("none", "off", "0", "false") else value


ureg = make_registry(_cache_folder())
pint.set_application_registry(ureg)
Q_ = ureg.Quantity

#: pint dimensionality strings for the scene's dimensional keys
VISCOSITY = "[viscosity]"
LENGTH = "[length]"
RATE = "1/[time]"


def pressure_dimension(dimension: int) -> str:
    """Dimensionality of a pressure: force per length in 2D, force per area in 3D."""
    return "[force]/[length]" if dimension == 2 else "[pressure]"


#: an example quantity of each dimensionality granflow reads (for error messages)
EXAMPLES = {
    VISCOSITY: "1 mPa*s",
    LENGTH: "50 um",
    RATE: "10 1/s",
    "[force]/[length]": "1e-3 N/m",
    "[pressure]": "10 Pa",
}


#: a decimal number (an optional sign, digits with an optional point, an optional exponent);
#: inf and nan are read so that they are refused as "not finite" rather than as "not a number"
_NUMBER = re.compile(
    r"\s*(?P<number>[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan))",
    re.IGNORECASE,
)
#: the tokens of a unit expression: names (mPa, um, µm), operators, parentheses, exponents
_UNIT_TOKEN = re.compile(r"\s+|\*\*|[*/^·⋅()]|[^\W\d]\w*|[+-]?\d+(?:\.\d+)?")


def _split_quantity(text: str) -> tuple[str, str] | None:
    """``"1.5 mPa*s"`` -> (``"1.5"``, ``"mPa*s"``); None unless the text is one number then one
    unit expression. The unit may start with ``/`` (``"10 / s"``, as :func:`quantity_string`
    writes it) or ``1/`` (``"10 1/s"``); it holds no other number than exponents (``m^-1``), so
    ``"1,5 mPa*s"``, ``"1 2 mPa*s"``, ``"1 mPa*s; 3"`` or ``"[1, 2] Pa*s"`` (which pint reads as
    15, 2, 3 and 2 mPa*s) are refused instead of misread."""
    m = _NUMBER.match(text)
    if m is None:
        return None
    number, unit = m.group("number"), text[m.end() :].strip()
    if unit[:1].isdigit() and not re.match(r"1\s*/", unit):
        return None  # "1 2 mPa*s", "1e3e3 Pa" ...
    tokens = []
    pos = 0
    while pos < len(unit):
        t = _UNIT_TOKEN.match(unit, pos)
        if t is None:
            return None  # a comma, a semicolon, brackets ...
        pos = t.end()
        if not t.group().isspace():
            tokens.append(t.group())
    for i, tok in enumerate(tokens):
        if tok[-1].isdigit():
            after_power = i > 0 and tokens[i - 1] in ("^", "**")
            in_power = i > 1 and tokens[i - 1] == "(" and tokens[i - 2] in ("^", "**")
            per = i == 0 and tok == "1" and len(tokens) > 1 and tokens[1] == "/"
            if not (after_power or in_power or per):
                return None
        elif tok in ("*", "**", "^", "·", "⋅") and (i == 0 or i == len(tokens) - 1):
            return None
    if tokens and tokens[-1] == "/":
        return None
    return number, unit


def parse_quantity(key: str, value: object, dimensionality: str) -> pint.Quantity:
    """Parse ``value`` (a string such as ``"1 mPa*s"`` or a Quantity) and check its dimension.

    A string is one number and one unit (``"1.5 mPa*s"``, ``"10 1/s"``, ``"50 um"``,
    ``"1e-3 N/m"``); anything else (a decimal comma, two numbers, a list) is refused rather
    than passed to pint, which would misread it. Raises :class:`SceneError` naming ``key`` on
    a parse failure, a bare number, a non-finite magnitude or a wrong dimension. A Quantity of
    another pint registry is re-read into granflow's.
    """
    example = EXAMPLES.get(dimensionality, "")
    wanted = f"a quantity with units of {dimensionality}" + (
        f" (a string such as '{example}')" if example else ""
    )
    if isinstance(value, bool) or value is None or isinstance(value, (int, float)):
        raise SceneError(key, wanted, value)
    if isinstance(value, pint.Quantity):
        if value._REGISTRY is not ureg:
            value = Q_(value.magnitude, str(value.units))
        q = value
    elif isinstance(value, str):
        parts = _split_quantity(value)
        if parts is None:
            one = f"one number and one unit{f' such as {example!r}' if example else ''}"
            hint = "a decimal point, not a comma" if re.search(r"\d,\d", value) else ""
            raise SceneError(key, f"{one}, with units of {dimensionality}", value, hint)
        number = float(parts[0])
        if not math.isfinite(number):
            raise SceneError(key, "a finite quantity", value)
        try:
            q = Q_(value)
        except Exception as exc:  # pint raises several error types on bad strings
            raise SceneError(key, wanted, value) from exc
        if not isinstance(q, pint.Quantity) or float(q.magnitude) != number:
            raise SceneError(key, f"one number and one unit, with units of {dimensionality}", value)
    else:
        raise SceneError(key, wanted, value)
    if not q.check(dimensionality):
        dim = q.dimensionality
        hint = ""
        if dimensionality == "[force]/[length]" and q.check("[pressure]"):
            hint = "2D pressures are forces per length (N/m); set dimension = 3 for Pa"
        elif dimensionality == "[pressure]" and q.check("[force]/[length]"):
            hint = "3D pressures are forces per area (Pa); dimension = 2 takes N/m"
        raise SceneError(key, f"units of {dimensionality}", f"{value} ({dim})", hint)
    try:
        finite = math.isfinite(q.magnitude)
    except (OverflowError, TypeError):  # an integer too large for a float, an array
        finite = False
    if not finite:
        raise SceneError(key, "a finite quantity", value)
    return q


def quantity_string(q: pint.Quantity) -> str:
    """A round-trippable short string of a quantity, e.g. ``'1 mPa * s'``."""
    return f"{q:~}"


@attrs.frozen
class Scales:
    """Dimensional scales of a run; dimensionless engine values times these give SI values.

    Attributes
    ----------
    length : pint.Quantity
        The mean particle radius ``a``.
    viscosity : pint.Quantity
        The fluid viscosity ``eta_f``.
    shear_rate : pint.Quantity
        The shear rate ``gammadot`` before the step (time unit ``1/gammadot``).
    dimension : int
        2 (pressures are forces per length) or 3.
    """

    length: pint.Quantity
    viscosity: pint.Quantity
    shear_rate: pint.Quantity
    dimension: int = 2

    @property
    def time(self) -> pint.Quantity:
        return (1 / self.shear_rate).to("s")

    @property
    def stress(self) -> pint.Quantity:
        """The unit of stress: ``eta_f gammadot`` (times ``a`` in 2D)."""
        s = self.viscosity * self.shear_rate
        if self.dimension == 2:
            return (s * self.length).to("N/m")
        return s.to("Pa")

    def pressure(self, J: float, shear_rate: pint.Quantity | None = None) -> pint.Quantity:
        """Dimensional pressure ``eta_f gammadot / J`` (force per length in 2D)."""
        gd = self.shear_rate if shear_rate is None else shear_rate
        s = self.viscosity * gd / J
        return (s * self.length).to("N/m") if self.dimension == 2 else s.to("Pa")

    def viscous_number(self, pressure: pint.Quantity, shear_rate: pint.Quantity) -> float:
        """``J = eta_f gammadot / P`` (``P`` a force per length in 2D)."""
        s = self.viscosity * shear_rate
        if self.dimension == 2:
            s = s * self.length
        return float((s / pressure).to("dimensionless").magnitude)


# ----------------------------------------------------------------------------- P_ext


def pressure_units(dimension: int) -> str:
    """Units of ``P_ext`` in a store: force per length in 2D, pressure in 3D."""
    return "N/m" if int(dimension) == 2 else "Pa"


@functools.lru_cache(maxsize=64)
def _stress_unit(radius: str, viscosity: str, shear_rate: str, dimension: int) -> float:
    """``eta_f gammadot a`` in N/m (2D) or ``eta_f gammadot`` in Pa (3D)."""
    scales = Scales(
        length=Q_(radius), viscosity=Q_(viscosity), shear_rate=Q_(shear_rate), dimension=dimension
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
