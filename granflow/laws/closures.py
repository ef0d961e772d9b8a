"""Closures: the local constitutive law linking ``phi``, its material rate and ``P``.

A closure is one implicit residual per cell, ``F(phi, phidot, P) = 0``, where ``phidot`` is the
material (Lagrangian) derivative of ``phi`` with respect to strain and ``P`` the dimensionless
particle pressure (``J = 1/P``). The continuum solver needs nothing else, so a plugin closure
(a ``gamma0(phi)``, any local law) needs no solver change.
"""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import attrs
import numpy as np

from granflow.errors import SceneError
from granflow.laws.base import Law, positive
from granflow.laws.rheology import SteadyRheology


@attrs.frozen
class Closure(Law, abc.ABC):
    """``F(phi, phidot, P) = 0``: residual and partial derivatives, vectorised.

    Class attributes
    ----------------
    uses_rate : bool
        Whether ``F`` depends on ``phidot``. ``False`` makes the law algebraic (the
        steady-state closure); the solver then needs no consistent initialisation.
    allows_jammed_start : bool
        Whether an initial state at ``phi_c`` (``J_i = 0``) can be described.
    """

    uses_rate: ClassVar[bool] = True
    allows_jammed_start: ClassVar[bool] = True

    @abc.abstractmethod
    def residual(self, phi, phidot, P, rheology: SteadyRheology):
        """``F(phi, phidot, P)``, in units of ``phi`` (dimensionless)."""

    def partials(self, phi, phidot, P, rheology: SteadyRheology):
        """``(dF/dphi, dF/dphidot, dF/dP)``; the default uses central finite differences.

        Override with exact derivatives for speed and robustness; ``granflow.testing``
        checks them against finite differences.
        """
        phi = np.asarray(phi, dtype=float)
        phidot = np.asarray(phidot, dtype=float)
        P = np.asarray(P, dtype=float)
        h_phi = 1e-7 * np.maximum(1.0, np.abs(phi))
        h_dot = 1e-7 * np.maximum(1.0, np.abs(phidot))
        h_P = 1e-6 * P
        F_phi = (
            self.residual(phi + h_phi, phidot, P, rheology)
            - self.residual(phi - h_phi, phidot, P, rheology)
        ) / (2 * h_phi)
        F_dot = (
            self.residual(phi, phidot + h_dot, P, rheology)
            - self.residual(phi, phidot - h_dot, P, rheology)
        ) / (2 * h_dot)
        F_P = (
            self.residual(phi, phidot, P + h_P, rheology)
            - self.residual(phi, phidot, P - h_P, rheology)
        ) / (2 * h_P)
        return F_phi, F_dot, F_P

    def check_initial_state(self, phi_i: float, J_i: float, rheology: SteadyRheology) -> None:
        """Raise :class:`SceneError` if the closure cannot describe the initial state."""
        if J_i == 0 and not self.allows_jammed_start:
            raise SceneError(
                "protocol.J_initial",
                f"J_initial > 0 for the '{self.name}' closure (it is undefined at phi_c)",
                J_i,
                "a jammed start needs a rate closure such as 'darcy-reynolds'",
            )

    def relaxation_strain(self) -> float:
        """A strain scale of the closure (used to pick the first steps); 0 if none."""
        return 0.0


@attrs.frozen
class SteadyState(Closure):
    """Steady-state rheology at all times: ``F = phi - phi_SS(1/P)`` (algebraic).

    With it ``phi`` obeys a nonlinear diffusion equation (the suspension balance model).
    Undefined at and above ``phi_c``: a jammed start is an input error.
    """

    name = "steady-state"
    kernel = "granflow.laws.compiled:steady_state"
    uses_rate = False
    allows_jammed_start = False

    def residual(self, phi, phidot, P, rheology):
        return phi - rheology.phi_ss_of_P(P)

    def partials(self, phi, phidot, P, rheology):
        P = np.asarray(P, dtype=float)
        one = np.ones(np.broadcast(phi, P).shape)
        return one, np.zeros_like(one), -rheology.dphi_ss_dlogP(P) / P


class DarcyReynoldsParameters(NamedTuple):
    gamma0: float


@attrs.frozen
class DarcyReynolds(Closure):
    """Reynolds-like dilatancy (Pailha & Pouliquen 2009):
    ``gamma0 Dphi/Dgamma = -(phi - phi_SS(J))``, i.e. ``F = gamma0 phidot + phi - phi_SS(1/P)``.

    Parameters
    ----------
    gamma0 : float
        Relaxation strain (> 0): 0.48 fitted for dilation, 0.28 for compaction in the paper.
    """

    name = "darcy-reynolds"
    kernel = "granflow.laws.compiled:darcy_reynolds"
    Parameters = DarcyReynoldsParameters

    gamma0: float = attrs.field(default=0.48, validator=positive)

    def residual(self, phi, phidot, P, rheology):
        return self.gamma0 * phidot + phi - rheology.phi_ss_of_P(P)

    def partials(self, phi, phidot, P, rheology):
        P = np.asarray(P, dtype=float)
        shape = np.broadcast(phi, phidot, P).shape
        return (
            np.ones(shape),
            np.full(shape, self.gamma0),
            -rheology.dphi_ss_dlogP(P) / P,
        )

    def relaxation_strain(self):
        return self.gamma0
