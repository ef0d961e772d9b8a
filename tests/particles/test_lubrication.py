"""Pair lubrication: leading-order Jeffrey–Onishi resistances in the monolayer (2-D) form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granflow.particles.lubrication import (
    DELTA,
    GAP_CUTOFF,
    gap_functions,
    pair_resistance,
    pair_strain_force,
)

PI = math.pi

# Jeffrey & Onishi (1984) / Jeffrey (1992) leading singular coefficients, their normalisation:
# A_ab = 3 pi (a_a + a_b) X^A, B_ab = pi (a_a + a_b)^2 Y^B, C_ab = pi (a_a + a_b)^3 Y^C,
# G_ab = (2 pi / 3) (a_a + a_b)^2 X^G ..., H_ab = (pi / 6)... (written out dimensionally below).


def g1_xa(lam):
    return 2 * lam**2 / (1 + lam) ** 3


def g2_ya(lam):
    return 4 * lam * (2 + lam + 2 * lam**2) / (15 * (1 + lam) ** 3)


def g2_yb(lam):
    return -lam * (4 + lam) / (5 * (1 + lam) ** 2)


def g2_yc(lam):
    return 2 * lam / (5 * (1 + lam))


def g4_yc(lam):
    return 4 * lam**2 / (5 * (1 + lam) ** 4)


def g1_xg(lam):
    return 3 * lam**2 / (1 + lam) ** 3


def g2_yg(lam):
    return lam * (4 - lam + 7 * lam**2) / (10 * (1 + lam) ** 3)


def g2_yh(lam):
    return lam * (2 - lam) / (10 * (1 + lam) ** 2)


def g5_yh(lam):
    return lam**2 * (1 + 7 * lam) / (20 * (1 + lam) ** 2)


def g1_xm(lam):
    return 6 * lam**2 / (5 * (1 + lam) ** 3)


def g4_xm(lam):
    return 6 * lam**3 / (5 * (1 + lam) ** 3)


def g2_ym(lam):
    return 6 * lam * (1 - lam + 4 * lam**2) / (25 * (1 + lam) ** 3)


def g5_ym(lam):
    return 3 * lam**2 * (7 - 10 * lam + 7 * lam**2) / (50 * (1 + lam) ** 3)


def jo_block_along_x(ai, aj, lub, log_lub):
    """Dimensional JO resistances for n = +x (t = +y), in the order of pair_resistance."""
    lam = aj / ai
    s = ai + aj
    xa11 = 3 * PI * 2 * ai * g1_xa(lam) * lub
    xa12 = 3 * PI * s * (-2 / (1 + lam)) * g1_xa(lam) * lub
    xa22 = 3 * PI * 2 * aj * g1_xa(1 / lam) * lub
    ya11 = 3 * PI * 2 * ai * g2_ya(lam) * log_lub
    ya12 = 3 * PI * s * (-2 / (1 + lam)) * g2_ya(lam) * log_lub
    ya22 = 3 * PI * 2 * aj * g2_ya(1 / lam) * log_lub
    yb11 = PI * (2 * ai) ** 2 * g2_yb(lam) * log_lub
    yb12 = PI * s**2 * (-4 / (1 + lam) ** 2) * g2_yb(lam) * log_lub
    yb21 = PI * s**2 * (4 * lam**2 / (1 + lam) ** 2) * g2_yb(1 / lam) * log_lub
    yb22 = -PI * (2 * aj) ** 2 * g2_yb(1 / lam) * log_lub
    yc11 = PI * (2 * ai) ** 3 * g2_yc(lam) * log_lub
    yc12 = PI * s**3 * g4_yc(lam) * log_lub
    yc22 = PI * (2 * aj) ** 3 * g2_yc(1 / lam) * log_lub
    # force-on-fluid JO relations (eq. 1.6): F_a = A_ab U_b + Bt_ab W_b, T_a = B_ab U_b + C_ab W_b
    # with B_ab = Y^B_ab eps.n: torque_z = -Y^B_ab u_t,b; Bt_ab = B_ba^T: force_t = -Y^B_ba w_b.
    r = np.zeros((6, 6))
    r[0, 0], r[0, 3], r[3, 0], r[3, 3] = xa11, xa12, xa12, xa22
    r[1, 1], r[1, 4], r[4, 1], r[4, 4] = ya11, ya12, ya12, ya22
    r[2, 1], r[2, 4], r[5, 1], r[5, 4] = -yb11, -yb12, -yb21, -yb22
    r[1, 2], r[4, 2], r[1, 5], r[4, 5] = -yb11, -yb12, -yb21, -yb22
    r[2, 2], r[2, 5], r[5, 2], r[5, 5] = yc11, yc12, yc12, yc22
    return r


def rotation(theta):
    c, s = math.cos(theta), math.sin(theta)
    q = np.zeros((6, 6))
    for k in (0, 3):
        q[k : k + 2, k : k + 2] = [[c, -s], [s, c]]
        q[k + 2, k + 2] = 1.0
    return q


radius = st.floats(0.3, 3.0)
angle = st.floats(0.0, 2 * PI)
gap = st.floats(-0.04, 0.49)


def test_equal_sphere_squeeze_is_reynolds_three_pi_over_two_a_squared_over_gap():
    h = 1e-2
    sharp = pair_resistance(1.0, 1.0, 2.0 + h, 0.0, continuous=False)
    assert sharp[0, 0] == pytest.approx(1.5 * PI / (h + DELTA), rel=1e-13)
    assert sharp[0, 3] == pytest.approx(-1.5 * PI / (h + DELTA), rel=1e-13)
    smooth = pair_resistance(1.0, 1.0, 2.0 + h, 0.0)
    expected = 1.5 * PI * (1 / (h + DELTA) - 1 / (GAP_CUTOFF + DELTA))
    assert smooth[0, 0] == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4, 3.0, 0.2])
@pytest.mark.parametrize("theta", [0.0, 0.7, 2.5])
def test_shear_and_rotation_entries_match_jeffrey_onishi_leading_terms(lam, theta):
    ai, aj = 0.9, 0.9 * lam
    xi = 3e-3
    r = (ai + aj) * (1 + xi / 2)
    blk = pair_resistance(ai, aj, r * math.cos(theta), r * math.sin(theta), continuous=False)
    lub, log_lub = 1 / (xi + DELTA), math.log(1 / (xi + DELTA))
    q = rotation(theta)
    expected = q @ jo_block_along_x(ai, aj, lub, log_lub) @ q.T
    np.testing.assert_allclose(blk, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_sphere_wall_limit_recovers_goldman_cox_brenner_log_coefficients():
    # a sphere of radius 1 near a much larger one (a plane): F = 6 pi a U (8/15) ln(a/h),
    # T = 8 pi a^2 U (1/10) ln(a/h), T = 8 pi a^3 W (2/5) ln(a/h) (Goldman, Cox & Brenner 1967)
    blk = pair_resistance(1.0, 1e7, 1.0 + 1e7 + 1e2, 0.0, continuous=False)
    _, log_lub = gap_functions(2e2 / (1e7 + 1.0), DELTA, GAP_CUTOFF, False)
    assert blk[1, 1] / (6 * PI * log_lub) == pytest.approx(8 / 15, rel=1e-6)
    assert blk[2, 1] / (8 * PI * log_lub) == pytest.approx(1 / 10, rel=1e-6)
    assert blk[2, 2] / (8 * PI * log_lub) == pytest.approx(2 / 5, rel=1e-6)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4, 2.5])
@pytest.mark.parametrize("theta", [0.3, 1.1, 2.0, 4.0])
def test_strain_forces_match_jeffrey_1992_xg_yg_yh(lam, theta):
    ai, aj = 1.1, 1.1 * lam
    xi = 5e-3
    r = (ai + aj) * (1 + xi / 2)
    nx, ny = math.cos(theta), math.sin(theta)
    fe = pair_strain_force(ai, aj, r * nx, r * ny, continuous=False)
    lub, log_lub = 1 / (xi + DELTA), math.log(1 / (xi + DELTA))
    s = ai + aj
    # dimensional G~, H~ coefficients (Jeffrey 1992, leading order): force on i from the
    # strain is (XG11 + XG21) e n + 2 (YG11 + YG21) s_t t, torque 2 (YH11 + YH21) s_t
    xg11 = 4 * PI * ai**2 * g1_xg(lam) * lub
    xg21 = PI * s**2 * (4 * lam**2 / (1 + lam) ** 2) * g1_xg(1 / lam) * lub
    yg11 = 4 * PI * ai**2 * g2_yg(lam) * log_lub
    yg21 = PI * s**2 * (4 * lam**2 / (1 + lam) ** 2) * g2_yg(1 / lam) * log_lub
    yh11 = 8 * PI * ai**3 * g2_yh(lam) * log_lub
    yh21 = PI * s**3 * (8 * lam**3 / (1 + lam) ** 3) * g5_yh(1 / lam) * log_lub
    e = nx * ny  # n.E.n for E_xy = 1/2
    st_ = 0.5 * (nx * nx - ny * ny)  # t.E.n
    f_n = (xg11 + xg21) * e
    f_t = 2 * (yg11 + yg21) * st_
    expected_i = [f_n * nx - f_t * ny, f_n * ny + f_t * nx, 2 * (yh11 + yh21) * st_]
    np.testing.assert_allclose(fe[:3], expected_i, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fe[3:5], -fe[:2], rtol=0, atol=0)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4, 3.0])
@pytest.mark.parametrize("theta", [0.2, 0.9, 2.2])
def test_strain_stresslet_of_a_pair_is_the_contact_distance_dipole_of_its_strain_force(lam, theta):
    # Jeffrey (1992) M:E summed over the pair, (3/2) sum(X^M) e nn + sum(Y^M) s (nt + tn)
    # (trace terms dropped), equals -(a_i + a_j) sym(n (x) F_j) with F_j = (R_FE:E)_j: the
    # engine may compute the lubrication stress from the pair forces at contact distance
    ai, aj = 0.8, 0.8 * lam
    xi = 2e-3
    s = ai + aj
    r = s * (1 + xi / 2)
    n = np.array([math.cos(theta), math.sin(theta)])
    t = np.array([-n[1], n[0]])
    fe = pair_strain_force(ai, aj, *(r * n), continuous=False)
    dip = -s * 0.5 * (np.outer(n, fe[3:5]) + np.outer(fe[3:5], n))
    lub, log_lub = 1 / (xi + DELTA), math.log(1 / (xi + DELTA))
    xm = (20 * PI / 3) * (ai**3 * g1_xm(lam) + aj**3 * g1_xm(1 / lam)) * lub
    xm += 2 * (5 * PI / 6) * s**3 * (8 / (1 + lam) ** 3) * g4_xm(lam) * lub
    ym = (20 * PI / 3) * (ai**3 * g2_ym(lam) + aj**3 * g2_ym(1 / lam)) * log_lub
    ym += 2 * (5 * PI / 6) * s**3 * (8 / (1 + lam) ** 3) * g5_ym(lam) * log_lub
    e = n[0] * n[1]
    st_ = 0.5 * (n[0] ** 2 - n[1] ** 2)
    jo = 1.5 * xm * e * np.outer(n, n) + ym * st_ * (np.outer(n, t) + np.outer(t, n))
    np.testing.assert_allclose(dip, jo, rtol=1e-11, atol=1e-11 * np.abs(jo).max())


@settings(max_examples=60, deadline=None)
@given(ai=radius, aj=radius, theta=angle, xi=gap)
def test_swapping_the_two_spheres_gives_the_same_physics_bit_for_bit(ai, aj, theta, xi):
    r = (ai + aj) * (1 + xi / 2)
    dx, dy = r * math.cos(theta), r * math.sin(theta)
    perm = [3, 4, 5, 0, 1, 2]
    ij = pair_resistance(ai, aj, dx, dy)
    ji = pair_resistance(aj, ai, -dx, -dy)
    assert np.array_equal(ij[np.ix_(perm, perm)], ji)
    fij = pair_strain_force(ai, aj, dx, dy)
    fji = pair_strain_force(aj, ai, -dx, -dy)
    assert np.array_equal(fij[perm], fji)
    # translation rows: the force on j is exactly minus the force on i
    assert np.array_equal(ij[3:5], -ij[0:2])


@settings(max_examples=60, deadline=None)
@given(ai=radius, aj=radius, theta=angle, xi=gap)
def test_pair_block_is_symmetric_psd_and_spares_rigid_motions_at_contact(ai, aj, theta, xi):
    r = (ai + aj) * (1 + xi / 2)
    nx, ny = math.cos(theta), math.sin(theta)
    blk = pair_resistance(ai, aj, r * nx, r * ny)
    assert np.array_equal(blk, blk.T)
    scale = np.abs(blk).max()
    assert np.linalg.eigvalsh(blk).min() >= -1e-12 * scale
    c = ai + aj
    rigid = [
        [1, 0, 0, 1, 0, 0],
        [0, 1, 0, 0, 1, 0],
        # rotation about the centre of i with the spheres at contact distance
        [0, 0, 1, -c * ny, c * nx, 1],
    ]
    for v in rigid:
        assert np.abs(blk @ np.array(v, float)).max() <= 1e-12 * scale * max(1.0, c)
    # and it resists every other motion: rank 3
    assert np.sum(np.linalg.eigvalsh(blk) > 1e-9 * scale) == 3


@settings(max_examples=40, deadline=None)
@given(ai=radius, aj=radius, theta=angle, xi=gap)
def test_strain_force_is_the_lubrication_of_the_affine_straining_velocities(ai, aj, theta, xi):
    # R_FE:E = R_lub . (E.x_i, 0, E.x_j, 0) with the centres at contact distance: the gap
    # only sees the surfaces' rigid motions (an independent check of X^G, Y^G, Y^H vs A, B)
    r = (ai + aj) * (1 + xi / 2)
    nx, ny = math.cos(theta), math.sin(theta)
    blk = pair_resistance(ai, aj, r * nx, r * ny)
    fe = pair_strain_force(ai, aj, r * nx, r * ny)
    c = ai + aj
    u_aff = np.array([0, 0, 0, 0.5 * c * ny, 0.5 * c * nx, 0])  # E.x_j - E.x_i, E_xy = 1/2
    np.testing.assert_allclose(-blk @ u_aff, fe, rtol=1e-11, atol=1e-11 * np.abs(fe).max())


def test_continuous_cutoff_vanishes_at_the_cutoff_and_sharp_one_jumps():
    below = (2.0 + GAP_CUTOFF - 1e-9) * 1.0
    smooth = pair_resistance(1.0, 1.0, below, 0.0)
    sharp = pair_resistance(1.0, 1.0, below, 0.0, continuous=False)
    beyond = pair_resistance(1.0, 1.0, 2.0 + GAP_CUTOFF + 1e-9, 0.0)
    assert np.abs(smooth).max() < 1e-7
    assert sharp[0, 0] == pytest.approx(1.5 * PI / (GAP_CUTOFF + DELTA), rel=1e-6)
    assert not np.any(beyond)


def test_lubrication_in_contact_is_frozen_at_zero_gap_as_the_dashpot():
    touching = pair_resistance(1.0, 1.4, 2.4, 0.0)
    overlapping = pair_resistance(1.0, 1.4, 2.4 * (1 - 0.02), 0.0)
    np.testing.assert_array_equal(touching, overlapping)
    assert touching[0, 0] == pytest.approx(
        12 * PI * 1.4**2 / 2.4**3 * (1 / DELTA - 1 / (GAP_CUTOFF + DELTA)), rel=1e-13
    )
