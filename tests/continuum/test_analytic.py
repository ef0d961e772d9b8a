"""The closed forms of granflow.continuum.analytic against independent numerical solutions.

The reference is scipy's ``solve_bvp`` on the elliptic problem of the Darcy–Reynolds model at
strain 0+ (paper eq. PP_ODE, constant R), written for ``(ln P, P')`` so that P stays positive::

    P'' = -R (phi_i - phi_c + K P^-beta) / gamma0,   P'(0) = 0,
    P(H) + kappa/(phi_i R) P'(H) = 1/J_f.

It shares no code with the module under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_bvp

from granflow.continuum import analytic as an
from granflow.laws.rheology import PowerLaw

PHI_C = 0.80
K = 0.67
R = 6.0


def solve_elliptic(H, J_f, phi_i, gamma0, beta, kappa=0.0, P_guess=None, n=200, tol=1e-10):
    """solve_bvp reference: returns a callable ``P(y)`` and the bottom pressure."""
    k_top = kappa / (phi_i * R)

    def rhs(y, Y):
        P = np.exp(Y[0])
        return np.vstack([Y[1] / P, -R * (phi_i - PHI_C + K * P**-beta) / gamma0])

    def bc(Ya, Yb):
        return np.array([Ya[1] * J_f, (np.exp(Yb[0]) + k_top * Yb[1]) * J_f - 1.0])

    y = np.linspace(0.0, H, n)
    P0 = np.full_like(y, 1.0 / J_f) if P_guess is None else np.asarray(P_guess(y), dtype=float)
    Y0 = np.vstack([np.log(P0), np.gradient(P0, y)])
    sol = solve_bvp(rhs, bc, y, Y0, tol=tol, bc_tol=1e-12, max_nodes=200_000)
    assert sol.success, sol.message

    def P(yy):
        return np.exp(sol.sol(np.asarray(yy, dtype=float))[0])

    P.slope = lambda yy: sol.sol(np.asarray(yy, dtype=float))[1]
    return P, float(P(0.0))


def phi_ss(J, beta):
    return PHI_C - K * J**beta


def linear_case(J_i, J_f, H_over_ell, gamma0=0.48, beta=0.44, kappa=0.0):
    """Parameters of a step with a given H/ell and the BVP's and linear theory's profiles."""
    ell = an.nonlocal_length(J_i, gamma0, K, beta, R)
    H = H_over_ell * ell
    phi_i = phi_ss(J_i, beta)
    guess = lambda y: np.full_like(y, 1.0 / J_i)  # noqa: E731 the initial state
    P_bvp, _ = solve_elliptic(H, J_f, phi_i, gamma0, beta, kappa, P_guess=guess)
    y = np.linspace(0.0, H, 201)
    P_lin = an.linear_initial_profile(y, J_i, J_f, H, ell, kappa, phi_i, R)
    return y, P_bvp(y), P_lin, ell, H, phi_i


# ----------------------------------------------------------------------------- linear theory


def test_nonlocal_length_is_the_linearised_phi_ss_slope():
    law = PowerLaw(phi_c=PHI_C, K=K, beta=0.44)
    J = np.array([1e-4, 1.6e-3, 1e-2, 1e-1])
    slope = law.dphi_ss_dJ(J)
    expected = np.sqrt(-0.48 / (R * J**2 * slope))
    np.testing.assert_allclose(an.nonlocal_length(J, 0.48, K, 0.44, R), expected, rtol=1e-13)


@settings(max_examples=50, deadline=None)
@given(
    phi_gap=st.floats(1e-4, 0.3),
    beta=st.floats(0.2, 1.5),
    gamma0=st.floats(0.05, 2.0),
    Kx=st.floats(0.1, 2.0),
)
def test_ell_squared_over_diffusivity_is_gamma0(phi_gap, beta, gamma0, Kx):
    phi = PHI_C - phi_gap
    J = (phi_gap / Kx) ** (1.0 / beta)
    ell = an.nonlocal_length(J, gamma0, Kx, beta, R)
    D = an.diffusivity(phi, Kx, beta, R, PHI_C)
    assert ell**2 / D == pytest.approx(gamma0, rel=1e-10)


@pytest.mark.parametrize("direction", [+1, -1], ids=["dilation", "compaction"])
@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi])
def test_linear_profile_error_is_first_order_in_step_size(direction, kappa):
    J_i = 1e-2
    errors = []
    for eps in (1e-3, 1e-2):
        J_f = J_i * (1.0 + direction * eps)
        _y, P_bvp, P_lin, *_ = linear_case(J_i, J_f, 1.5, kappa=kappa)
        errors.append(np.max(np.abs(P_lin - P_bvp)) / abs(1 / J_i - 1 / J_f))
    assert errors[0] < 2e-3
    assert 5.0 < errors[1] / errors[0] < 20.0  # O(step size)


@pytest.mark.parametrize("J_f", [0.3, 1e-4], ids=["dilation", "compaction"])
def test_linear_profile_is_no_oracle_for_large_steps(J_f):
    J_i = 1e-2
    _y, P_bvp, P_lin, *_ = linear_case(J_i, J_f, 1.5)
    assert np.max(np.abs(P_lin - P_bvp)) / abs(1 / J_i - 1 / J_f) > 0.05


def test_small_step_profile_is_cosh_and_the_paper_printed_sign_is_not():
    J_i, J_f, kappa = 1e-2, 1.001e-2, 3 * math.pi
    y, P_bvp, P_lin, ell, H, phi_i = linear_case(J_i, J_f, 1.2, kappa=kappa)
    dP = 1 / J_i - 1 / J_f
    k = kappa / (phi_i * R * ell)
    # the paper's eq. PP_ODE_lin (dP'' + dP/ell^2 = 0) with the same boundary conditions
    P_cos = 1 / J_i - dP * np.cos(y / ell) / (np.cos(H / ell) - k * np.sin(H / ell))
    scale = abs(dP)
    assert np.max(np.abs(P_lin - P_bvp)) / scale < 2e-3
    assert np.max(np.abs(P_cos - P_bvp)) / scale > 0.3


@pytest.mark.parametrize("J_f", [1.001e-2, 0.999e-2], ids=["dilation", "compaction"])
def test_bottom_pressure_ratio_sign_matches_bvp_and_paper_sign_does_not(J_f):
    J_i, kappa = 1e-2, 2.0
    _, P_bvp, _, ell, H, phi_i = linear_case(J_i, J_f, 0.8, kappa=kappa)
    measured = P_bvp[0] * J_f
    ours = an.linear_bottom_pressure_ratio(J_i, J_f, H, ell, kappa, phi_i, R)
    Dn = np.cosh(H / ell) + kappa / (phi_i * R * ell) * np.sinh(H / ell)
    paper = J_f / J_i + (J_f / J_i - 1) / Dn
    step = abs(J_f / J_i - 1)
    assert abs(ours - measured) < 2e-3 * step
    assert abs(paper - measured) > 0.5 * step


@settings(max_examples=200, deadline=None)
@given(x=st.floats(0.0, 1e3), k=st.floats(0.0, 1e3))
def test_linear_rescaled_bottom_pressure_lies_in_unit_interval(x, k):
    d = an.linear_rescaled_bottom_pressure(x, k)
    assert 0.0 <= d <= 1.0


@settings(max_examples=50, deadline=None)
@given(k=st.floats(0.0, 1e2))
def test_linear_rescaled_bottom_pressure_limits_zero_and_one(k):
    assert an.linear_rescaled_bottom_pressure(1e-9, k) < 1e-7 * (1 + k)
    assert an.linear_rescaled_bottom_pressure(60.0, k) == pytest.approx(1.0, abs=1e-20)


@settings(max_examples=50, deadline=None)
@given(
    J_i=st.floats(1e-4, 1e-1),
    q=st.floats(0.01, 100.0).filter(lambda q: abs(q - 1) > 1e-3),
    x=st.floats(0.0, 50.0),
    kappa=st.floats(0.0, 100.0),
)
def test_rescaled_bottom_pressure_of_linear_ratio_is_one_minus_inverse_Dn(J_i, q, x, kappa):
    J_f = q * J_i
    ell = an.nonlocal_length(J_i, 0.48, K, 0.44, R)
    phi_i = phi_ss(J_i, 0.44)
    ratio = an.linear_bottom_pressure_ratio(J_i, J_f, x * ell, ell, kappa, phi_i, R)
    d = an.rescaled_bottom_pressure(ratio, J_i, J_f)
    expected = an.linear_rescaled_bottom_pressure(x, kappa / (phi_i * R * ell))
    assert d == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    ("J_i", "J_f", "H_over_ell", "kappa"),
    [(1e-2, 1e-1, 0.3, 0.0), (1e-3, 1e-1, 3.0, 10.0), (1e-2, 1e-4, 1.0, 3 * math.pi)],
)
def test_nonlinear_rescaled_bottom_pressure_lies_in_unit_interval(J_i, J_f, H_over_ell, kappa):
    _, P_bvp, *_ = linear_case(J_i, J_f, H_over_ell, kappa=kappa)
    d = an.rescaled_bottom_pressure(P_bvp[0] * J_f, J_i, J_f)
    assert 0.0 < d < 1.0


def test_linear_bottom_ratio_tends_to_steady_state_model_for_thick_layers():
    J_i, J_f = 1e-2, 2e-2
    ell = an.nonlocal_length(J_i, 0.48, K, 0.44, R)
    ratio = an.linear_bottom_pressure_ratio(J_i, J_f, 40 * ell, ell, 3.0, 0.7, R)
    assert ratio == pytest.approx(an.steady_state_bottom_pressure_ratio(J_i, J_f), rel=1e-15)
    thin = an.linear_bottom_pressure_ratio(J_i, J_f, 1e-6 * ell, ell, 0.0, 0.7, R)
    assert thin == pytest.approx(1.0, abs=1e-10)


# ----------------------------------------------------------------------------- jammed start

GAMMA0_J = 0.48
A_J = R * K / GAMMA0_J  # 8.375: far from 1, so a missing factor A^2 shows


@pytest.mark.parametrize("H", [10.0, 33.0, 140.0])
def test_jammed_profile_satisfies_ode_by_finite_differences(H):
    P0 = an.jammed_bottom_pressure(H, 1e-2, A_J)
    r0 = math.sqrt(P0)
    h = 1e-2
    y = np.linspace(h, H - h, 101)
    P = lambda y: an.jammed_profile(y, r0, A_J)  # noqa: E731
    d2 = (P(y + h) - 2 * P(y) + P(y - h)) / h**2
    np.testing.assert_allclose(d2, -A_J / np.sqrt(P(y)), rtol=1e-5)


def test_jammed_profile_is_flat_at_bottom_with_curvature_minus_A_over_r0():
    r0, h = 30.0, 1e-3
    P = lambda y: an.jammed_profile(y, r0, A_J)  # noqa: E731
    assert P(0.0) == pytest.approx(r0**2, rel=1e-15)
    # P is even in y: the one-sided difference (P(h) - P(0))/h is O(h) and -> 0
    assert abs(P(h) - P(0.0)) / h < 1e-2
    curvature = 2 * (P(h) - P(0.0)) / h**2
    assert curvature == pytest.approx(-A_J / r0, rel=1e-5)


def test_jammed_depth_inverts_profile():
    r0 = 12.0
    y_max = 4.0 / 3.0 * r0**1.5 / math.sqrt(A_J)
    y = np.linspace(0, y_max, 57)
    np.testing.assert_allclose(
        an.jammed_depth(an.jammed_profile(y, r0, A_J), r0, A_J), y, rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi, 300.0])
@pytest.mark.parametrize("H", [5.0, 68.0])
def test_jammed_bottom_pressure_satisfies_top_condition(H, kappa):
    J_f = 1e-2
    P0 = an.jammed_bottom_pressure(H, J_f, A_J, kappa=kappa, phi_c=PHI_C, R=R)
    r0 = math.sqrt(P0)
    h = 1e-4
    P_H = an.jammed_profile(H, r0, A_J)
    dP_H = (an.jammed_profile(H + h, r0, A_J) - an.jammed_profile(H - h, r0, A_J)) / (2 * h)
    top = P_H + kappa / (PHI_C * R) * dP_H
    assert top * J_f == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi, 1e3])
@pytest.mark.parametrize(("H", "J_f"), [(10.0, 1e-2), (33.0, 1e-1), (140.0, 1e-3)])
def test_jammed_closed_form_matches_solve_bvp(H, J_f, kappa):
    P_bvp, P0_bvp = solve_elliptic(H, J_f, PHI_C, GAMMA0_J, 0.5, kappa)
    P0 = an.jammed_bottom_pressure(H, J_f, A_J, kappa=kappa, phi_c=PHI_C, R=R)
    assert P0 == pytest.approx(P0_bvp, rel=1e-6)
    y = np.linspace(0, H, 41)
    np.testing.assert_allclose(an.jammed_profile(y, math.sqrt(P0), A_J), P_bvp(y), rtol=1e-6)


def test_jammed_bottom_pressure_follows_the_H_four_thirds_law():
    H = np.array([1e2, 1e3, 1e4, 1e5])
    P0 = an.jammed_bottom_pressure(H, 1e-2, A_J)
    ratio = P0 / an.jammed_bottom_pressure_large_H(H, A_J)
    assert np.all(np.diff(np.abs(ratio - 1)) < 0)  # approaches the law
    assert abs(ratio[-1] - 1) < 1e-2
    slope = np.diff(np.log(P0)) / np.diff(np.log(H))
    assert abs(slope[-1] - 4 / 3) < 1e-2
    assert abs(slope[0] - 4 / 3) > abs(slope[-1] - 4 / 3)


def test_paper_cubic_without_A_squared_does_not_solve_the_ode():
    r0 = math.sqrt(an.jammed_bottom_pressure(33.0, 1e-2, A_J))
    y = np.linspace(1.0, 20.0, 20)
    h = 1e-2

    def paper_P(y):
        # paper's Q(r) = 0 with C = 2 A r0: r^3 + 3 r0 r^2 - 4 r0^3 + 9 y^2 / (4 A) = 0
        out = []
        for yy in np.atleast_1d(y):
            roots = np.roots([1.0, 3 * r0, 0.0, -4 * r0**3 + 9 * yy**2 / (4 * A_J)])
            out.append(max(r.real for r in roots if abs(r.imag) < 1e-9) ** 2)
        return np.array(out)

    def residual(P):
        d2 = (P(y + h) - 2 * P(y) + P(y - h)) / h**2
        return np.max(np.abs(d2 / (-A_J / np.sqrt(P(y))) - 1))

    assert residual(paper_P) > 0.5
    assert residual(lambda y: an.jammed_profile(y, r0, A_J)) < 1e-5


# ----------------------------------------------------------------------------- flowing start


def flowing_case(J_i, J_f, H_over_ell, kappa):
    gamma0 = 0.48 if J_f > J_i else 0.28
    ell = an.nonlocal_length(J_i, gamma0, K, 0.5, R)
    phi_i = phi_ss(J_i, 0.5)
    H = H_over_ell * ell
    guess = lambda y: np.full_like(y, 1.0 / J_i)  # noqa: E731 the initial state
    P_bvp, P0_bvp = solve_elliptic(H, J_f, phi_i, gamma0, 0.5, kappa, P_guess=guess)
    return P_bvp, P0_bvp, H, gamma0, phi_i, R * K / gamma0


STEPS = [(1e-2, 1e-1), (1e-3, 0.3), (1e-2, 1e-4), (1e-1, 1e-3)]
STEP_IDS = ["dilation", "dilation-x300", "compaction", "compaction-x100"]


@pytest.mark.parametrize(("J_i", "J_f"), STEPS, ids=STEP_IDS)
def test_flowing_first_integral_holds_on_the_bvp_solution(J_i, J_f):
    P_bvp, P0, H, _, _, A = flowing_case(J_i, J_f, 2.0, 3 * math.pi)
    y = np.linspace(0, H, 50)
    P = P_bvp(y)
    rhs = A * (2 * (np.sqrt(P0) - np.sqrt(P)) + np.sqrt(J_i) * (P - P0))
    np.testing.assert_allclose(0.5 * P_bvp.slope(y) ** 2, rhs, rtol=1e-6, atol=1e-9 * A / J_i)
    # and the sign of the slope: P' <= 0 in a dilation, >= 0 in a compaction
    assert np.all(np.sign(J_i - J_f) * P_bvp.slope(y[1:]) > 0)


@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi, 1e3])
@pytest.mark.parametrize("H_over_ell", [0.1, 2.0, 15.0])
@pytest.mark.parametrize(("J_i", "J_f"), STEPS, ids=STEP_IDS)
def test_flowing_bottom_pressure_matches_solve_bvp(J_i, J_f, H_over_ell, kappa):
    _, P0_bvp, H, gamma0, phi_i, _ = flowing_case(J_i, J_f, H_over_ell, kappa)
    P0 = an.flowing_bottom_pressure_beta_half(H, J_i, J_f, gamma0, K, R, kappa, phi_i)
    assert P0 == pytest.approx(P0_bvp, rel=1e-8)


@pytest.mark.parametrize(("J_i", "J_f"), STEPS, ids=STEP_IDS)
def test_flowing_profile_matches_solve_bvp(J_i, J_f):
    kappa = 3 * math.pi
    P_bvp, _, H, gamma0, phi_i, A = flowing_case(J_i, J_f, 3.0, kappa)
    P0 = an.flowing_bottom_pressure_beta_half(H, J_i, J_f, gamma0, K, R, kappa, phi_i)
    y = np.linspace(0, H, 41)
    np.testing.assert_allclose(an.flowing_profile_beta_half(y, P0, J_i, A), P_bvp(y), rtol=1e-8)
    np.testing.assert_allclose(
        an.flowing_depth_beta_half(P_bvp(y[1:]), P0, J_i, A), y[1:], rtol=1e-6
    )


@pytest.mark.parametrize(("J_i", "J_f"), STEPS, ids=STEP_IDS)
def test_paper_printed_flowing_solution_misses_the_bvp(J_i, J_f):
    P_bvp, P0, H, gamma0, _, A = flowing_case(J_i, J_f, 3.0, 0.0)
    y = np.linspace(0.2 * H, H, 9)
    P = P_bvp(y)
    g = np.sqrt(2 * (np.sqrt(P0) - np.sqrt(P)) + np.sqrt(J_i) * (P - P0))
    sign = -1.0 if J_f > J_i else 1.0  # the paper's -+ (upper sign for a dilation)
    q = J_i**0.25
    paper = np.sqrt(gamma0 / (2 * R * K * J_i)) * (
        g + np.log((sign * q * g + np.sqrt(P * J_i) - 1) / (np.sqrt(P0 * J_i) - 1)) / q
    )
    assert np.max(np.abs(paper / y - 1)) > 0.3
    # the corrected formula as documented: prefactor sqrt(2 gamma0/(R K J_i)), -+ g
    corrected = np.sqrt(2 * gamma0 / (R * K * J_i)) * (
        sign * g + np.log((sign * q * g + np.sqrt(P * J_i) - 1) / (np.sqrt(P0 * J_i) - 1)) / q
    )
    np.testing.assert_allclose(corrected, y, rtol=1e-6)
    np.testing.assert_allclose(an.flowing_depth_beta_half(P, P0, J_i, A), y, rtol=1e-6)


@pytest.mark.parametrize("direction", [+1, -1], ids=["dilation", "compaction"])
def test_flowing_solution_tends_to_linear_theory_for_small_steps(direction):
    J_i, kappa, gamma0 = 1e-2, 3 * math.pi, 0.48
    ell = an.nonlocal_length(J_i, gamma0, K, 0.5, R)
    phi_i = phi_ss(J_i, 0.5)
    errors = []
    for eps in (1e-4, 1e-3):
        J_f = J_i * (1 + direction * eps)
        P0 = an.flowing_bottom_pressure_beta_half(1.3 * ell, J_i, J_f, gamma0, K, R, kappa, phi_i)
        d = an.rescaled_bottom_pressure(P0 * J_f, J_i, J_f)
        d_lin = an.linear_rescaled_bottom_pressure(1.3, kappa / (phi_i * R * ell))
        errors.append(abs(d - d_lin))
    assert errors[0] < 1e-4
    assert 5.0 < errors[1] / errors[0] < 20.0


@pytest.mark.parametrize("kappa", [0.0, 3 * math.pi])
def test_flowing_solution_tends_to_jammed_solution_as_J_i_vanishes(kappa):
    J_f, H, J_i = 1e-2, 33.0, 1e-10
    phi_i = phi_ss(J_i, 0.5)
    flowing = an.flowing_bottom_pressure_beta_half(H, J_i, J_f, 0.48, K, R, kappa, phi_i)
    jammed = an.jammed_bottom_pressure(H, J_f, A_J, kappa=kappa, phi_c=PHI_C, R=R)
    assert flowing == pytest.approx(jammed, rel=1e-3)


@settings(max_examples=60, deadline=None)
@given(
    J_i=st.floats(1e-4, 1e-1),
    log_q=st.floats(-3.0, 3.0).filter(lambda x: abs(x) > 1e-2),
    x=st.floats(1e-2, 1e2),
    kappa=st.floats(0.0, 1e3),
)
def test_nonlinear_rescaled_bottom_pressure_in_unit_interval_and_grows_with_H(J_i, log_q, x, kappa):
    J_f = J_i * 10.0**log_q
    ell = an.nonlocal_length(J_i, 0.48, K, 0.5, R)
    phi_i = phi_ss(J_i, 0.5)
    P0 = an.flowing_bottom_pressure_beta_half(
        np.array([0.5, 1.0]) * x * ell, J_i, J_f, 0.48, K, R, kappa, phi_i
    )
    d = an.rescaled_bottom_pressure(P0 * J_f, J_i, J_f)
    assert np.all((d >= -1e-12) & (d <= 1 + 1e-12))  # up to round-off
    assert d[1] >= d[0] - 1e-12


@pytest.mark.parametrize(("J_i", "J_f"), STEPS, ids=STEP_IDS)
def test_nonlinear_rescaled_bottom_pressure_limits(J_i, J_f):
    ell = an.nonlocal_length(J_i, 0.48, K, 0.5, R)
    phi_i = phi_ss(J_i, 0.5)
    P0 = an.flowing_bottom_pressure_beta_half(
        np.array([1e-4, 60.0]) * ell, J_i, J_f, 0.48, K, R, 3 * math.pi, phi_i
    )
    d = an.rescaled_bottom_pressure(P0 * J_f, J_i, J_f)
    assert d[0] < 1e-3
    assert d[1] == pytest.approx(1.0, abs=1e-12)


# ----------------------------------------------------------------------------- scenes


def test_from_scene_gives_the_dilation_scene_numbers():
    from granflow.scene import load_scene

    numbers = an.from_scene(load_scene("dilation"))
    assert numbers.kappa == pytest.approx(3 * math.pi)  # "auto": one touching wall layer
    assert numbers.ell == pytest.approx(an.nonlocal_length(1.6e-3, 0.48, K, 0.44, R), rel=1e-14)
    assert numbers.H_over_ell == pytest.approx(33.0 / numbers.ell)
    expected = an.linear_rescaled_bottom_pressure(
        numbers.H_over_ell, 3 * math.pi / (numbers.phi_i * R * numbers.ell)
    )
    assert numbers.linear_rescaled_bottom_pressure == pytest.approx(expected, rel=1e-14)


def test_from_scene_rejects_a_closure_without_gamma0():
    from granflow.scene import load_scene

    scene = load_scene("dilation", {"closure.law": "steady-state"})
    with pytest.raises(an.AnalyticDomainError, match="gamma0"):
        an.from_scene(scene)


def test_docstring_examples_run():
    import doctest

    result = doctest.testmod(an, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 3
    assert result.failed == 0


def test_from_scene_jammed_start_bottom_pressure_matches_solve_bvp():
    from granflow.scene import load_scene

    numbers = an.from_scene(load_scene("jammed"))
    assert (numbers.J_i, numbers.beta, numbers.phi_i) == (0.0, 0.5, numbers.phi_c)
    assert (numbers.K, numbers.R, numbers.phi_c) == (K, R, PHI_C)
    assert math.isnan(numbers.linear_bottom_pressure_ratio)  # no linear theory at J_i = 0
    _, P0_bvp = solve_elliptic(numbers.H, numbers.J_f, PHI_C, numbers.gamma0, 0.5, numbers.kappa)
    assert numbers.bottom_pressure_ratio_beta_half == pytest.approx(P0_bvp * numbers.J_f, rel=1e-8)
