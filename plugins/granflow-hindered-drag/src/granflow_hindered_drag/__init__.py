"""A Richardson–Zaki hindered-settling drag for both granflow engines (a granflow plugin).

``R(phi) = R0 (1 - phi)^(-n)``: the continuum resistance in ``-d_y P = phi R(phi) u`` and, on
the particle side, each disk's Stokes drag scaled by ``R(phi_i)/R(0)`` with ``phi_i`` the
local area fraction around it. Registered in the ``granflow.drags`` group as ``hindered``.
The continuum engine runs the law's compiled kernel (``hindered_kernel``, see
:mod:`granflow.laws.kernels`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import attrs
import numpy as np
from numba import njit

from granflow.errors import SceneError
from granflow.laws import Drag
from granflow.laws.base import positive, unit_interval
from granflow.laws.drags import stokes_resistance_of_mix

__all__ = ["HinderedDrag"]


class HinderedParameters(NamedTuple):
    R0: float
    n: float


@njit(cache=True, error_model="numpy")
def hindered_kernel(p, c):
    """``R = R0 (1 - phi)^(-n)`` and its derivative in every cell of ``c``."""
    for i in range(c.phi.size):
        c.R[i] = p.R0 * (1.0 - c.phi[i]) ** (-p.n)
        c.dR_dphi[i] = p.n * p.R0 * (1.0 - c.phi[i]) ** (-p.n - 1.0)


def _r0_value(inst, attribute, value):
    if value == "auto":
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f'a number > 0 or "auto"|{value!r}')


@attrs.frozen
class HinderedDrag(Drag):
    """Richardson–Zaki drag ``R(phi) = R0 (1 - phi)^(-n)``.

    Parameters
    ----------
    R0 : float or "auto"
        Resistance of a dilute suspension (2D, units ``eta_f / a``): 6 as the paper's Stokes
        drag, or ``"auto"`` for ``3 a (1/a_s + 1/a_l)`` of the size mix.
    n : float
        Richardson–Zaki exponent (> 0).
    phi_clip : float
        Largest local area fraction used on the particle side (in (0, 1)).
    """

    name = "hindered"
    needs_local_phi = True
    kernel = hindered_kernel

    R0: float | str = attrs.field(default=6.0, validator=_r0_value)
    n: float = attrs.field(default=3.0, validator=positive)
    phi_clip: float = attrs.field(default=0.9, validator=unit_interval)

    def resolve(self, size_ratio):
        if self.R0 == "auto":
            return attrs.evolve(self, R0=stokes_resistance_of_mix(size_ratio))
        return self

    def kernel_parameters(self):
        return HinderedParameters(self._R0(), float(self.n))

    def _R0(self) -> float:
        if self.R0 == "auto":
            raise SceneError("drag.R0", "a resolved value (call resolve first)", "auto")
        return float(self.R0)

    def resistance(self, phi):
        """``R0 (1 - phi)^(-n)``, vectorised (``phi < 1``)."""
        phi = np.asarray(phi, dtype=float)
        return self._R0() * np.power(1.0 - phi, -self.n)

    def dresistance_dphi(self, phi):
        """``n R0 (1 - phi)^(-n - 1)``."""
        phi = np.asarray(phi, dtype=float)
        return self.n * self._R0() * np.power(1.0 - phi, -self.n - 1.0)

    def particle_coefficients(self, radii, local_phi=None):
        """Stokes drag of each disk times ``(1 - phi_i)^(-n)`` (``phi_i`` clipped at
        ``phi_clip``; without local fractions, the dilute Stokes drag)."""
        radii = np.asarray(radii, dtype=float)
        trans = 6.0 * math.pi * radii
        rot = 8.0 * math.pi * radii**3
        if local_phi is None:
            return trans, rot
        phi = np.clip(np.asarray(local_phi, dtype=float), 0.0, self.phi_clip)
        f = np.power(1.0 - phi, -self.n)
        return trans * f, rot * f
