"""Two-body contact law: normal spring, tangential spring with Coulomb cap, torques, symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granflow.particles import forces

WIDTH = 50.0


def pair_state(xi_, xj_, ai, aj, xi_spring=(0.0, 0.0)):
    pos = np.array([xi_, xj_], dtype=float)
    radii = np.array([ai, aj], dtype=float)
    pairs = np.array([[0, 1]], dtype=np.int64)
    xi = np.array([xi_spring], dtype=float)
    return pos, radii, pairs, xi


def evaluate(kernel, pos, radii, pairs, xi, k_n=100.0, mu=0.5):
    force = np.zeros((2, 2))
    torque = np.zeros(2)
    fpair = np.zeros((1, 2))
    worst = kernel(pos, radii, pairs, xi, WIDTH, k_n, 0.5 * k_n, mu, force, torque, fpair)
    return force, torque, fpair, worst


def test_normal_spring_pushes_overlapping_disks_apart_with_k_n_times_overlap():
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (11.9, 10.0), 1.0, 1.0)
    force, torque, _, worst = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi)
    assert force[1] == pytest.approx([100.0 * 0.1, 0.0], abs=1e-12)
    assert force[0] == pytest.approx([-10.0, 0.0], abs=1e-12)
    assert worst == pytest.approx(0.1 / 2.0)
    assert torque == pytest.approx([0.0, 0.0], abs=1e-15)


def test_disks_apart_feel_nothing_and_lose_their_tangential_spring():
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (12.5, 10.0), 1.0, 1.0, (0.0, 0.01))
    force, torque, fpair, _ = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi)
    assert not force.any() and not torque.any() and not fpair.any()
    assert not xi.any()


def test_contact_across_the_periodic_boundary_uses_the_minimum_image():
    pos, radii, pairs, xi = pair_state((0.3, 5.0), (WIDTH - 1.6, 5.0), 1.0, 1.0)
    force, _, _, _ = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi)
    # j sits at x = -1.6 relative to i: pushed in -x by 100 * 0.1
    assert force[1] == pytest.approx([-10.0, 0.0], abs=1e-9)


def test_tangential_spring_below_the_coulomb_cap_gives_k_t_xi_and_torques():
    k_n, delta, ai, aj = 100.0, 0.1, 0.8, 1.2
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (10.0 + ai + aj - delta, 10.0), ai, aj)
    xi[0] = (0.0, 0.004)  # k_t xi = 0.2 < mu k_n delta = 5
    force, torque, _, _ = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi, k_n)
    k_t = 0.5 * k_n
    assert force[0] == pytest.approx([-k_n * delta, k_t * 0.004])
    assert force[1] == pytest.approx([k_n * delta, -k_t * 0.004])
    # (a_i n) x (k_t xi) with n = x: a_i * k_t * xi_y, same sign on j (rolling pair)
    assert torque[0] == pytest.approx(ai * k_t * 0.004)
    assert torque[1] == pytest.approx(aj * k_t * 0.004)
    assert xi[0] == pytest.approx([0.0, 0.004])


def test_coulomb_slider_caps_the_tangential_force_and_shortens_the_spring():
    k_n, delta, mu = 100.0, 0.1, 0.5
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (11.9, 10.0), 1.0, 1.0, (0.0, 1.0))
    force, _, _, _ = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi, k_n, mu)
    assert abs(force[0, 1]) == pytest.approx(mu * k_n * delta)
    assert xi[0, 1] == pytest.approx(mu * k_n * delta / (0.5 * k_n))


def test_spring_is_rotated_with_the_pair_keeping_its_length():
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (11.9, 10.0), 1.0, 1.0, (0.001, 0.002))
    evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi)
    assert xi[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert xi[0, 1] == pytest.approx(math.hypot(0.001, 0.002))


def test_frictionless_kernel_has_no_tangential_force_or_torque():
    pos, radii, pairs, xi = pair_state((10.0, 10.0), (11.9, 10.0), 1.0, 1.0, (0.0, 0.004))
    force, torque, _, _ = evaluate(forces.pair_forces_frictionless, pos, radii, pairs, xi)
    assert force[0, 1] == 0.0 and not torque.any()


def test_sliding_rate_is_the_tangential_velocity_of_the_contact_points():
    pos, radii, pairs, _ = pair_state((10.0, 10.0), (11.9, 10.0), 1.0, 1.0)
    vel = np.array([[0.0, 0.0], [0.0, 0.3]])
    omega = np.array([0.1, 0.2])
    rate = np.zeros((1, 2))
    forces.spring_rates_frictional(pos, radii, pairs, vel, omega, WIDTH, rate)
    # n = x: v_c,y = 0.3 - (a_i w_i + a_j w_j) = 0.3 - 0.3
    assert rate[0] == pytest.approx([0.0, 0.0], abs=1e-15)
    omega[:] = 0.0
    forces.spring_rates_frictional(pos, radii, pairs, vel, omega, WIDTH, rate)
    assert rate[0] == pytest.approx([0.0, 0.3])


coord = st.floats(-1.5, 1.5, allow_nan=False)
radius = st.floats(0.5, 2.0, allow_nan=False)
small = st.floats(-0.05, 0.05, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    ai=radius,
    aj=radius,
    dx=coord,
    dy=coord,
    s0=small,
    s1=small,
    v=st.lists(small, min_size=6, max_size=6),
)
def test_pair_law_is_exactly_antisymmetric_for_unequal_radii(ai, aj, dx, dy, s0, s1, v):
    """Swapping i and j negates every pair force and spring rate bit-for-bit."""
    if math.hypot(dx, dy) < 1e-3:
        dx = 0.1
    a = (10.0, 10.0)
    b = (10.0 + dx, 10.0 + dy)
    vel = np.array([[v[0], v[1]], [v[2], v[3]]])
    om = np.array([v[4], v[5]])
    results = []
    for order, spring in (((0, 1), (s0, s1)), ((1, 0), (-s0, -s1))):
        pos, radii, pairs, xi = pair_state(b if order[0] else a, a if order[0] else b, 0, 0)
        radii[:] = (aj, ai) if order[0] else (ai, aj)
        xi[0] = spring
        force, torque, fpair, _ = evaluate(forces.pair_forces_frictional, pos, radii, pairs, xi)
        rate = np.zeros((1, 2))
        vv = vel[::-1].copy() if order[0] else vel
        oo = om[::-1].copy() if order[0] else om
        forces.spring_rates_frictional(pos, radii, pairs, vv, oo, WIDTH, rate)
        if order[0]:
            force, torque = force[::-1], torque[::-1]
        results.append((force, torque, fpair[0], xi[0], rate[0]))
    (f1, t1, p1, x1, r1), (f2, t2, p2, x2, r2) = results
    assert np.array_equal(f1, f2)
    assert np.array_equal(p1, -p2)
    assert np.array_equal(x1, -x2)
    assert np.array_equal(r1, -r2)
    assert np.array_equal(t1, t2)
    assert np.array_equal(f1[0], -f1[1])  # action = reaction
    if t1[0] != 0.0:  # tangential torques: T_i / a_i = T_j / a_j
        assert t1[0] / ai == pytest.approx(t1[1] / aj, rel=1e-12)
