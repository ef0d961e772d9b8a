"""The one pint registry of granflow, quantity parsing and dimensionless scales.

Engines work in dimensionless units: length ``a`` (mean particle radius), time ``1/gammadot``
(so time is strain), stress ``eta_f * gammadot`` (times ``a`` in 2D, where a pressure is a force
per length). Pint is only used at the boundary: scene files, the CLI and run-store metadata.
"""

from __future__ import annotations

import math

import attrs
import pint

from granflow.errors import SceneError

ureg = pint.UnitRegistry()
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


def parse_quantity(key: str, value: object, dimensionality: str) -> pint.Quantity:
    """Parse ``value`` (a string such as ``"1 mPa*s"`` or a Quantity) and check its dimension.

    Raises :class:`SceneError` naming ``key`` on a parse failure, a bare number, or a wrong
    dimension. A Quantity of another pint registry is re-read into granflow's.
    """
    example = EXAMPLES.get(dimensionality, "")
    wanted = f"a quantity with units of {dimensionality}" + (
        f" (a string such as '{example}')" if example else ""
    )
    if isinstance(value, bool) or value is None or isinstance(value, (int, float)):
        raise SceneError(key, wanted, value)
    try:
        if isinstance(value, pint.Quantity) and value._REGISTRY is not ureg:
            value = f"{value.magnitude} {value.units:~}"
        q = value if isinstance(value, pint.Quantity) else Q_(str(value))
    except Exception as exc:  # pint raises several error types on bad strings
        raise SceneError(key, wanted, value) from exc
    if not isinstance(q, pint.Quantity) or not q.check(dimensionality):
        dim = q.dimensionality if isinstance(q, pint.Quantity) else "dimensionless"
        hint = ""
        if (
            dimensionality == "[force]/[length]"
            and isinstance(q, pint.Quantity)
            and q.check("[pressure]")
        ):
            hint = "2D pressures are forces per length (N/m); set dimension = 3 for Pa"
        elif (
            dimensionality == "[pressure]"
            and isinstance(q, pint.Quantity)
            and q.check("[force]/[length]")
        ):
            hint = "3D pressures are forces per area (Pa); dimension = 2 takes N/m"
        raise SceneError(key, f"units of {dimensionality}", f"{value} ({dim})", hint)
    if not math.isfinite(q.magnitude):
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
