"""Contract checks for law authors (plugins included).

Each ``check_*`` function raises ``AssertionError`` with a readable message when a law breaks
the contract granflow's engines rely on. granflow's own test-suite runs them over every
registered law, and a plugin author gets the same suite for free::

    from granflow.testing import check_closure
    def test_my_closure_honours_the_contract():
        check_closure(MyClosure(gamma0_c=0.3, alpha=2.0))
"""

from __future__ import annotations

import math

import numpy as np

from granflow.laws.closures import Closure
from granflow.laws.drags import Drag
from granflow.laws.rheology import PowerLaw, SteadyRheology
from granflow.laws.walls import Wall

#: viscous numbers the checks sweep (the engines see 1e-8 .. 1)
J_GRID = np.logspace(-8, 0, 33)


def _close(a, b, rtol, atol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    bad = ~np.isclose(a, b, rtol=rtol, atol=atol)
    if np.any(bad):
        i = np.flatnonzero(bad.ravel())[0]
        raise AssertionError(
            f"{what}: {a.ravel()[i]!r} != {b.ravel()[i]!r} (rtol={rtol}, atol={atol}, "
            f"first of {int(bad.sum())} mismatches, index {i})"
        )


def check_round_trip(law) -> None:
    """The law's scene table builds an equal law (``to_table`` -> ``from_table``)."""
    table = law.to_table()
    assert "law" in table, "to_table() must start with the 'law' key"
    params = {k: v for k, v in table.items() if k != "law"}
    again = type(law).from_table(params, "law")
    assert again == law, f"{law!r} does not round-trip through its scene table ({table})"


def check_rheology(law: SteadyRheology, J=None) -> None:
    """``phi_ss`` decreasing and below ``phi_c``, inverse round trip, derivative matches
    finite differences, vectorised calls match scalar ones, ``mu`` positive."""
    J = J_GRID if J is None else np.asarray(J, dtype=float)
    phi = law.phi_ss(J)
    assert np.all(np.isfinite(phi)), "phi_ss must be finite on J in [1e-8, 1]"
    assert np.all(phi < law.phi_c), "phi_ss(J) must stay below phi_c for J > 0"
    assert np.all(np.diff(phi) < 0), "phi_ss must decrease strictly with J"
    _close(law.J_of_phi(phi), J, 1e-9, 0.0, "J_of_phi(phi_ss(J)) round trip")
    h = 1e-6 * J
    fd = (law.phi_ss(J + h) - law.phi_ss(J - h)) / (2 * h)
    _close(law.dphi_ss_dJ(J), fd, 1e-5, 1e-12, "dphi_ss_dJ vs central difference")
    _close(law.phi_ss_of_P(1.0 / J), phi, 1e-12, 1e-15, "phi_ss_of_P(1/J) vs phi_ss(J)")
    fd_log = (law.phi_ss_of_P((1 + 1e-6) / J) - law.phi_ss_of_P((1 - 1e-6) / J)) / 2e-6
    _close(law.dphi_ss_dlogP(1.0 / J), fd_log, 1e-5, 1e-12, "dphi_ss_dlogP vs difference")
    scalar = [float(law.phi_ss(float(j))) for j in J[::8]]
    _close(phi[::8], scalar, 1e-14, 0.0, "vectorised phi_ss vs scalar calls")
    mu = law.mu(J)
    assert np.all(np.isfinite(mu)) and np.all(mu > 0), "mu(J) must be finite and positive"
    try:
        law.J_of_phi(law.phi_c)
    except ValueError:
        pass
    else:
        raise AssertionError("J_of_phi(phi_c) must raise ValueError (no steady flow at phi_c)")
    check_round_trip(law)


def check_closure(law: Closure, rheology: SteadyRheology | None = None, J=None) -> None:
    """The steady state is a fixed point (``F(phi_SS(J), 0, 1/J) = 0``), the partial
    derivatives match finite differences, vectorised calls match scalar ones, and the law
    round-trips through its scene table."""
    rheology = PowerLaw() if rheology is None else rheology
    J = np.logspace(-6, 0, 13) if J is None else np.asarray(J, dtype=float)
    P = 1.0 / J
    phi = rheology.phi_ss(J)
    zero = np.zeros_like(J)
    F = law.residual(phi, zero, P, rheology)
    _close(F, 0.0, 0.0, 1e-12, "residual at the steady state (must vanish)")
    # away from the steady state: a state off the curve, moving
    phi_off = phi - 0.01
    rate = np.linspace(-0.5, 0.5, J.size)
    F_off = law.residual(phi_off, rate, P, rheology)
    assert np.all(np.isfinite(F_off)), "residual must be finite off the steady state"
    Fphi, Fdot, FP = law.partials(phi_off, rate, P, rheology)
    hp, hd, hP = 1e-7, 1e-6, 1e-6 * P
    fd_phi = (
        law.residual(phi_off + hp, rate, P, rheology)
        - law.residual(phi_off - hp, rate, P, rheology)
    ) / (2 * hp)
    fd_dot = (
        law.residual(phi_off, rate + hd, P, rheology)
        - law.residual(phi_off, rate - hd, P, rheology)
    ) / (2 * hd)
    fd_P = (
        law.residual(phi_off, rate, P + hP, rheology)
        - law.residual(phi_off, rate, P - hP, rheology)
    ) / (2 * hP)
    _close(np.broadcast_to(Fphi, J.shape), fd_phi, 1e-5, 1e-8, "dF/dphi vs central difference")
    _close(np.broadcast_to(Fdot, J.shape), fd_dot, 1e-5, 1e-8, "dF/dphidot vs difference")
    scale = np.abs(fd_P) + 1e-300
    _close(np.broadcast_to(FP, J.shape) / scale, fd_P / scale, 1e-4, 1e-10, "dF/dP vs difference")
    if not law.uses_rate:
        _close(
            np.broadcast_to(Fdot, J.shape),
            0.0,
            0.0,
            0.0,
            "dF/dphidot of a closure declared uses_rate = False",
        )
    else:
        assert np.all(np.asarray(Fdot) != 0), "a rate closure must depend on phidot"
        # linearised about a steady state (phidot = 0), F = 0 gives
        # phidot = -(F_phi/F_phidot) (phi - phi_SS): phi must relax towards the steady state
        F0phi, F0dot, _ = law.partials(phi, zero, P, rheology)
        relax = np.broadcast_to(F0phi, J.shape) * np.broadcast_to(F0dot, J.shape)
        assert np.all(relax > 0), (
            "dF/dphi and dF/dphidot must have the same sign (phi relaxes towards phi_SS); "
            f"got dF/dphi * dF/dphidot = {float(np.min(relax))!r}"
        )
    # an algebraic or rate closure must pin the pressure: dF/dP != 0 (index-1 DAE)
    assert np.all(np.asarray(FP) != 0), "dF/dP must not vanish (the pressure must be determined)"
    scalar = [
        float(law.residual(float(a), float(b), float(c), rheology))
        for a, b, c in zip(phi_off[::4], rate[::4], P[::4])
    ]
    _close(F_off[::4], scalar, 1e-13, 1e-15, "vectorised residual vs scalar calls")
    if law.allows_jammed_start:
        F_j = law.residual(rheology.phi_c, 0.0, 1e300, rheology)
        assert math.isfinite(float(F_j)), (
            "a closure allowing a jammed start must be finite at phi_c"
        )
    check_round_trip(law)


def check_drag(law: Drag, size_ratio: float = 1.4) -> None:
    """``R(phi) > 0`` and finite on [0, 0.9], derivative matches finite differences,
    per-particle coefficients positive and shaped like the radii, table round trip."""
    law = law.resolve(size_ratio)
    phi = np.linspace(0.0, 0.9, 19)
    R = law.resistance(phi)
    assert np.shape(R) == phi.shape, "resistance(phi) must be vectorised"
    assert np.all(np.isfinite(R)) and np.all(R > 0), "R(phi) must be finite and positive"
    h = 1e-6
    fd = (law.resistance(phi[1:-1] + h) - law.resistance(phi[1:-1] - h)) / (2 * h)
    _close(law.dresistance_dphi(phi[1:-1]), fd, 1e-5, 1e-8, "dR/dphi vs central difference")
    if law.is_constant:
        _close(R, R[0], 0.0, 0.0, "a drag declared constant must not depend on phi")
    radii = np.array([0.8, 1.0, 1.2])
    local = np.array([0.7, 0.75, 0.8]) if law.needs_local_phi else None
    trans, rot = law.particle_coefficients(radii, local)
    assert np.shape(trans) == radii.shape and np.shape(rot) == radii.shape
    assert np.all(np.asarray(trans) > 0) and np.all(np.asarray(rot) > 0)
    check_round_trip(law)


def check_wall(law: Wall) -> None:
    """The wall has a position and round-trips; ``resolve`` gives a wall of the same kind."""
    assert law.position in ("top", "bottom"), "Wall.position must be 'top' or 'bottom'"
    resolved = law.resolve(0.5)
    assert type(resolved) is type(law)
    check_round_trip(law)
