"""The compiled kernels of granflow's own laws (interface: :mod:`granflow.laws.kernels`).

Each is ``kernel(p, c)``: ``p`` the law's :class:`typing.NamedTuple` of parameters, ``c`` the
:class:`~granflow.laws.kernels.Cells`. They are the same formulas as the laws' Python
methods, written per cell (:func:`granflow.laws.kernels.check_kernel` compares the two); the
order of their floating-point operations fixes the engine's trajectories to the last bit.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def power_law(p, c):
    """``phi_SS(1/P) = phi_c - K P^-beta`` (as ``K e^(-beta q)``) and
    ``d phi_SS / d ln P = K beta P^-beta``."""
    for i in range(c.q.size):
        Pb = math.exp(-p.beta * c.q[i])
        c.phi_ss[i] = p.phi_c - p.K * Pb
        c.dphi_ss_dlogP[i] = p.K * p.beta * Pb


@njit(cache=True, error_model="numpy")
def steady_state(p, c):
    """``F = phi - phi_SS(1/P)``."""
    for i in range(c.phi.size):
        c.F[i] = c.phi[i] - c.phi_ss[i]
        c.F_phi[i] = 1.0
        c.F_phidot[i] = 0.0
        c.F_P[i] = -c.dphi_ss_dlogP[i] / c.P[i]


@njit(cache=True, error_model="numpy")
def darcy_reynolds(p, c):
    """``F = gamma0 phidot + phi - phi_SS(1/P)``."""
    for i in range(c.phi.size):
        c.F[i] = c.phi[i] - c.phi_ss[i] + p.gamma0 * c.phidot[i]
        c.F_phi[i] = 1.0
        c.F_phidot[i] = p.gamma0
        c.F_P[i] = -c.dphi_ss_dlogP[i] / c.P[i]


@njit(cache=True, error_model="numpy")
def load_driven_darcy_reynolds(p, c):
    """``F = gamma0/(1 + alpha P) phidot + phi - phi_SS(1/P)`` and its partials per cell."""
    for i in range(c.phi.size):
        g = p.gamma0 / (1.0 + p.alpha * c.P[i])
        c.F[i] = c.phi[i] - c.phi_ss[i] + g * c.phidot[i]
        c.F_phi[i] = 1.0
        c.F_phidot[i] = g
        c.F_P[i] = -(p.alpha * g * g / p.gamma0) * c.phidot[i] - c.dphi_ss_dlogP[i] / c.P[i]


@njit(cache=True, error_model="numpy")
def constant_resistance(p, c):
    """``R = resistance``, ``dR/dphi = 0`` (Stokes drag)."""
    for i in range(c.phi.size):
        c.R[i] = p.resistance
        c.dR_dphi[i] = 0.0


@njit(cache=True, error_model="numpy")
def no_kernel(p, c):
    """Stands in for a law that has no kernel (the loop calls back into Python for it)."""
