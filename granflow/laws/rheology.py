"""Steady-state rheology: ``phi_SS(J)``, its inverse and the friction ``mu(J)``.

``J = eta_f gammadot / P_p`` is the viscous number; in engine units ``J = 1/P``.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

import attrs
import numpy as np

from granflow.errors import SceneError
from granflow.laws.base import Law, non_negative, positive, unit_interval


@attrs.frozen
class SteadyRheology(Law, abc.ABC):
    """The steady-state flow rules ``phi_SS(J)`` and ``mu(J)`` of a sheared suspension.

    All methods are vectorised over numpy arrays. ``phi_c`` is the jamming fraction
    ``phi_SS(0)``; every subclass must have ``phi_ss`` strictly decreasing in ``J``.
    """

    # Subclasses provide ``phi_c``, the jamming fraction phi_SS(J -> 0), as a field or property.

    @abc.abstractmethod
    def phi_ss(self, J):
        """Steady-state area fraction at viscous number ``J`` (>= 0)."""

    @abc.abstractmethod
    def dphi_ss_dJ(self, J):
        """Derivative of :meth:`phi_ss` with respect to ``J`` (< 0)."""

    @abc.abstractmethod
    def J_of_phi(self, phi):
        """Inverse of :meth:`phi_ss`; raises ``ValueError`` for ``phi >= phi_c``."""

    @abc.abstractmethod
    def mu(self, J):
        """Steady friction coefficient ``tau / P_p`` at viscous number ``J``."""

    def phi_ss_of_P(self, P):
        """``phi_SS(1/P)`` for a dimensionless pressure ``P`` (``P = inf`` gives phi_c)."""
        P = np.asarray(P, dtype=float)
        with np.errstate(divide="ignore"):
            return self.phi_ss(1.0 / P)

    def dphi_ss_dlogP(self, P):
        """``d phi_SS(1/P) / d ln P = -J phi_SS'(J)`` at ``J = 1/P`` (> 0)."""
        J = 1.0 / np.asarray(P, dtype=float)
        return -J * self.dphi_ss_dJ(J)


class PowerLawParameters(NamedTuple):
    """The power law's kernel parameters (``mu`` is not needed by the step loop)."""

    phi_c: float
    K: float
    beta: float


@attrs.frozen
class PowerLaw(SteadyRheology):
    """``phi_SS(J) = phi_c - K J^beta`` and
    ``mu(J) = mu_c + (mu_2 - mu_c)/(1 + J_0/J) + J + 2.5 phi_c sqrt(J)``.

    Defaults: ``K = 0.67, beta = 0.44`` (the paper's 2D DEM fit), ``phi_c = 0.80`` (not given
    in the paper), and the 3-D friction law ``mu_c = 0.32, mu_2 = 0.7, J_0 = 0.005``.
    """

    name = "power-law"
    kernel = "granflow.laws.compiled:power_law"
    Parameters = PowerLawParameters

    phi_c: float = attrs.field(default=0.80, validator=unit_interval)
    K: float = attrs.field(default=0.67, validator=positive)
    beta: float = attrs.field(default=0.44, validator=positive)
    mu_c: float = attrs.field(default=0.32, validator=non_negative)
    mu_2: float = attrs.field(default=0.7, validator=non_negative)
    J_0: float = attrs.field(default=0.005, validator=positive)

    def validate(self):
        if self.mu_2 < self.mu_c:
            raise SceneError("mu_2", f"a number >= mu_c = {self.mu_c}", self.mu_2)

    def phi_ss(self, J):
        return self.phi_c - self.K * np.power(J, self.beta)

    def dphi_ss_dJ(self, J):
        J = np.asarray(J, dtype=float)
        with np.errstate(divide="ignore"):
            return -self.K * self.beta * np.power(J, self.beta - 1.0)

    def J_of_phi(self, phi):
        phi = np.asarray(phi, dtype=float)
        if np.any(phi >= self.phi_c):
            raise ValueError(
                f"phi = {np.max(phi)!r} is at or above phi_c = {self.phi_c}: no steady flow"
            )
        return np.power((self.phi_c - phi) / self.K, 1.0 / self.beta)

    def phi_ss_of_P(self, P):
        # K J^beta = K P^-beta: no division, exact at P = inf
        return self.phi_c - self.K * np.power(np.asarray(P, dtype=float), -self.beta)

    def dphi_ss_dlogP(self, P):
        return self.K * self.beta * np.power(np.asarray(P, dtype=float), -self.beta)

    def mu(self, J):
        J = np.asarray(J, dtype=float)
        with np.errstate(divide="ignore"):
            return (
                self.mu_c
                + (self.mu_2 - self.mu_c) / (1.0 + self.J_0 / J)
                + J
                + 2.5 * self.phi_c * np.sqrt(J)
            )
