"""Darcy–Reynolds with a load-driven relaxation: the packing rearranges under the shear and
under its own pressure.

The paper's closure ties every change of phi to the shear, ``gamma0 Dphi/Dgamma = -(phi -
phi_SS(J))``: at rate ``gammadot/gamma0``. After a large compaction step granflow's particles
compact as fast as the fluid drains, on a time proportional to ``eta a/P_f`` whatever the
shear rate (``benchmarks/compaction_cause.py``), far faster than one gamma0 of shear allows: the
packing's rearrangement rate grows with its pressure. With a rate proportional to ``P`` added,

    Dphi/Dt = -(gammadot + alpha P/(eta a)) (phi - phi_SS(J)) / gamma0

(``a`` the mean radius; in 2-D a pressure is a force per length), which per unit strain, in
engine units (``J = 1/P``), reads ``F = g(P) phidot + phi - phi_SS(1/P)`` with ``g(P) = gamma0 /
(1 + alpha P)``. ``alpha = 0`` is the ``darcy-reynolds`` closure, a large ``alpha`` tends to the
steady-state closure; the load term matters where ``alpha/J`` is not small: after large
compaction steps (``J_f`` below about ``alpha``), hardly in the paper's dilations.
"""

from __future__ import annotations

from typing import NamedTuple

import attrs
import numpy as np

from granflow.laws.base import non_negative, positive
from granflow.laws.closures import DarcyReynolds


class LoadDrivenParameters(NamedTuple):
    gamma0: float
    alpha: float


@attrs.frozen
class LoadDrivenDarcyReynolds(DarcyReynolds):
    """Darcy–Reynolds whose relaxation runs at ``(gammadot + alpha P/(eta a))/gamma0``.

    Parameters
    ----------
    gamma0 : float
        Relaxation strain of the shear-driven part (> 0), as in ``darcy-reynolds``.
    alpha : float
        Weight of the load-driven part (>= 0, dimensionless): without shear the packing
        relaxes in the time ``gamma0 eta a/(alpha P)``. 0 is ``darcy-reynolds``.
    """

    name = "darcy-reynolds-load"
    kernel = "granflow.laws.compiled:load_driven_darcy_reynolds"
    Parameters = LoadDrivenParameters

    gamma0: float = attrs.field(default=0.28, validator=positive)
    alpha: float = attrs.field(default=0.0, validator=non_negative)

    def relaxation(self, P):
        """``g(P) = gamma0 / (1 + alpha P)``, the relaxation strain at pressure ``P``."""
        return self.gamma0 / (1.0 + self.alpha * np.asarray(P, dtype=float))

    def residual(self, phi, phidot, P, rheology):
        return self.relaxation(P) * phidot + phi - rheology.phi_ss_of_P(P)

    def partials(self, phi, phidot, P, rheology):
        P = np.asarray(P, dtype=float)
        g = self.relaxation(P)
        shape = np.broadcast(phi, phidot, P).shape
        return (
            np.ones(shape),
            np.broadcast_to(g, shape),
            -(self.alpha * g * g / self.gamma0) * np.asarray(phidot, dtype=float)
            - rheology.dphi_ss_dlogP(P) / P,
        )


__all__ = ["LoadDrivenDarcyReynolds"]
