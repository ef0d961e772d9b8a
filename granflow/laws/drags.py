"""Interphase drag: the continuum resistance ``R(phi)`` and the per-particle drag.

Continuum momentum balance (engine units): ``-d_y P = phi R(phi) u``. Particle side: the
drag force on particle ``i`` is ``-c_i (U_i - U_inf(y_i))`` and the torque
``-c_rot,i (Omega_i - Omega_inf)``, with ``c_i, c_rot,i`` from :meth:`Drag.particle_coefficients`
(engine units: eta_f = 1, length a).
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar, NamedTuple

import attrs
import numpy as np

from granflow.errors import SceneError
from granflow.laws.base import Law, auto_or, positive


def bidisperse_radii(size_ratio: float) -> tuple[float, float]:
    """Small and large radii in units of ``a``, the arithmetic mean of the two radii."""
    a_s = 2.0 / (1.0 + size_ratio)
    return a_s, size_ratio * a_s


def stokes_resistance_of_mix(size_ratio: float) -> float:
    """``R`` of a bidisperse mix with equal area fractions: ``3 a (1/a_s + 1/a_l)``.

    Each species holds half the area fraction ``phi``; the drag density
    ``sum_i 6 pi a_i n_i u`` is then ``3 phi (1/a_s + 1/a_l) u`` (6.17 at ratio 1.4;
    exactly 6 for equal disks).
    """
    a_s, a_l = bidisperse_radii(size_ratio)
    return 3.0 * (1.0 / a_s + 1.0 / a_l)


@attrs.frozen
class Drag(Law, abc.ABC):
    """Interphase drag law.

    Class attribute ``needs_local_phi`` says whether :meth:`particle_coefficients` uses the
    local area fraction around each particle (the particle engine computes it only then).
    """

    needs_local_phi: ClassVar[bool] = False

    @abc.abstractmethod
    def resistance(self, phi):
        """Continuum resistance ``R(phi)`` (dimensionless, 2D: ``R/a``), vectorised."""

    def dresistance_dphi(self, phi):
        """``dR/dphi``; the default uses a central finite difference."""
        phi = np.asarray(phi, dtype=float)
        h = 1e-7
        return (self.resistance(phi + h) - self.resistance(phi - h)) / (2 * h)

    @property
    def is_constant(self) -> bool:
        """True if ``R`` does not depend on ``phi`` (lets the solver skip its derivative)."""
        return False

    def particle_coefficients(self, radii, local_phi=None):
        """Translational and rotational drag coefficients per particle (engine units).

        The default is Stokes drag scaled by ``R(phi_local)/R(0)``.
        """
        radii = np.asarray(radii, dtype=float)
        trans = 6.0 * math.pi * radii
        rot = 8.0 * math.pi * radii**3
        if self.needs_local_phi and local_phi is not None:
            f = self.resistance(np.asarray(local_phi)) / self.resistance(0.0)
            trans, rot = trans * f, rot * f
        return trans, rot

    def resolve(self, size_ratio: float) -> Drag:
        """Replace ``"auto"`` parameters that depend on the size mix; default: unchanged."""
        return self


_resistance_value = auto_or(positive, "a finite number > 0")


class StokesParameters(NamedTuple):
    resistance: float


@attrs.frozen
class Stokes(Drag):
    """Stokes drag on each particle: ``R = 6`` in 2D (the paper), or ``"auto"``
    (``3 a (1/a_s + 1/a_l)``, 6.17 for the 1.4 size ratio); per particle
    ``6 pi eta a_i`` on translation and ``8 pi eta a_i^3`` on rotation.
    """

    name = "stokes"
    kernel = "granflow.laws.compiled:constant_resistance"
    Parameters = StokesParameters

    resistance_: float | str = attrs.field(
        default=6.0, validator=_resistance_value, alias="resistance"
    )
    #: True for a law resolved from ``resistance = "auto"`` (its table says "auto" again)
    from_auto: bool = attrs.field(default=False, init=False, eq=False, repr=False)

    def kernel_parameters(self):
        return StokesParameters(float(self.resistance(0.0)))

    def resolve(self, size_ratio):
        if self.resistance_ == "auto":
            new = attrs.evolve(self, resistance=stokes_resistance_of_mix(size_ratio))
            object.__setattr__(new, "from_auto", True)
            return new
        return self

    def to_table(self):
        table = super().to_table()
        if self.from_auto:
            table["resistance"] = "auto"
        return table

    @property
    def is_constant(self):
        return True

    def resistance(self, phi):
        if self.resistance_ == "auto":
            raise SceneError("drag.resistance", "a resolved value (call resolve first)", "auto")
        return np.full(np.shape(phi), float(self.resistance_))

    def dresistance_dphi(self, phi):
        return np.zeros(np.shape(phi))
