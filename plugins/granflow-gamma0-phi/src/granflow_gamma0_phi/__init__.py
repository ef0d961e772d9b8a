"""A Darcy–Reynolds closure with a phi-dependent relaxation strain (a granflow plugin).

``F = gamma0(phi) phidot + phi - phi_SS(1/P)`` with ``gamma0(phi) = gamma0_c (phi_c/phi)^alpha``:
looser packings relax over a longer strain when ``alpha > 0``. Registered in the
``granflow.closures`` entry-point group as ``darcy-reynolds-phi``.

The law carries its compiled kernel (``gamma0_of_phi_kernel``, the residual and partials per
cell, see :mod:`granflow.laws.kernels`), so the continuum engine runs it at the speed of its
built-in closures.
"""

from __future__ import annotations

from typing import NamedTuple

import attrs
import numpy as np
from numba import njit

from granflow.laws import Closure
from granflow.laws.base import non_negative, positive

__all__ = ["Gamma0OfPhi"]


class Gamma0Parameters(NamedTuple):
    gamma0_c: float
    alpha: float


@njit(cache=True, error_model="numpy")
def gamma0_of_phi_kernel(p, c):
    """The residual and partials of :class:`Gamma0OfPhi` in every cell of ``c``."""
    for i in range(c.phi.size):
        phi = c.phi[i]
        g = p.gamma0_c * (c.phi_c / phi) ** p.alpha
        c.F[i] = g * c.phidot[i] + phi - c.phi_ss[i]
        c.F_phi[i] = 1.0 + (-p.alpha * g / phi) * c.phidot[i]
        c.F_phidot[i] = g
        c.F_P[i] = -c.dphi_ss_dlogP[i] / c.P[i]


@attrs.frozen
class Gamma0OfPhi(Closure):
    """Darcy–Reynolds with ``gamma0(phi) = gamma0_c (phi_c / phi)^alpha``.

    Parameters
    ----------
    gamma0_c : float
        Relaxation strain at jamming, ``gamma0(phi_c)`` (> 0; Pailha et al. found about 0.3).
    alpha : float
        Exponent (>= 0); 0 gives the constant-gamma0 ``darcy-reynolds`` closure.
    """

    name = "darcy-reynolds-phi"
    kernel = gamma0_of_phi_kernel
    Parameters = Gamma0Parameters

    gamma0_c: float = attrs.field(default=0.3, validator=positive)
    alpha: float = attrs.field(default=1.0, validator=non_negative)

    def gamma0(self, phi, rheology):
        return self.gamma0_c * np.power(rheology.phi_c / np.asarray(phi, dtype=float), self.alpha)

    def residual(self, phi, phidot, P, rheology):
        return self.gamma0(phi, rheology) * phidot + phi - rheology.phi_ss_of_P(P)

    def partials(self, phi, phidot, P, rheology):
        phi = np.asarray(phi, dtype=float)
        P = np.asarray(P, dtype=float)
        g = self.gamma0(phi, rheology)
        shape = np.broadcast(phi, phidot, P).shape
        dg_dphi = -self.alpha * g / phi
        return (
            np.broadcast_to(1.0 + dg_dphi * phidot, shape),
            np.broadcast_to(g, shape),
            np.broadcast_to(-rheology.dphi_ss_dlogP(P) / P, shape),
        )

    def relaxation_strain(self):
        return self.gamma0_c
