"""Time-step kernel: background flow, top-wall force balance, second order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granflow.particles import cells, forces, stepper
from granflow.particles.resistance import solve_drag_only


def lone_particle_system(y=5.0, kappa=0.0, P_ext=0.0, H=10.0, width=20.0):
    n_wall = 10
    radii = np.ones(1 + 2 * n_wall)
    pos = np.zeros((1 + 2 * n_wall, 2))
    pos[0] = (7.0, y)
    xw = np.arange(n_wall) * 2.0 + 1.0
    pos[1 : 1 + n_wall, 0] = xw
    pos[1 + n_wall :, 0] = xw
    pos[1 + n_wall :, 1] = H
    pairs = cells.neighbour_pairs(pos, 1, width, 2.4)
    prm = stepper.record(
        stepper.PARAM_DTYPE, width=width, k_n=1e3, k_t=5e2, mu=0.5, P_ext=P_ext, kappa=kappa,
        dmax=1e-3, dt_c=1e-3, shear=1.0, skin=0.4, reach=2.0, abort=np.inf,
    )  # fmt: skip
    wall = stepper.record(stepper.WALL_DTYPE, H=H)
    return dict(
        pos=pos,
        radii=radii,
        c_t=np.array([6 * math.pi]),
        c_r=np.array([8 * math.pi]),
        top_base_x=xw.copy(),
        wall=wall,
        pairs=pairs,
        top_pairs=cells.top_wall_pairs(pairs, 1 + n_wall),
        xi=np.zeros((len(pairs), 2)),
        na=np.zeros((len(pos), 2)),
        prm=prm,
    )


def advance(s, goal, max_steps=10**6, friction=True):
    adv = stepper.make_advance(friction)
    out = stepper.record(stepper.OUT_DTYPE)
    n_mob = 1
    top = (len(s["pos"]) - n_mob) // 2 + n_mob
    while True:
        layer = stepper.Layer(
            s["pos"], s["radii"], s["c_t"], s["c_r"], n_mob, top, s["top_base_x"], s["pairs"],
            s["top_pairs"], s["xi"], s["na"],
        )  # fmt: skip
        adv(layer, s["wall"], s["prm"], goal, max_steps, out)
        if out.status != stepper.STATUS_REBUILD:
            return out
        s["na"][:] = 0.0  # the pairs of these small systems never change
        s["wall"].strain_since_build = 0.0
        s["wall"].na_y = 0.0


def test_lone_particle_is_carried_by_the_background_shear_flow():
    s = lone_particle_system(y=5.0)
    out = advance(s, 0.05)
    assert out.status == stepper.STATUS_GOAL
    assert s["pos"][0] == pytest.approx([7.0 + 5.0 * 0.05, 5.0], abs=1e-12)
    assert not s["na"][0].any()


def test_top_wall_moves_with_the_shear_rate_times_H_and_keeps_its_height_without_load():
    s = lone_particle_system(kappa=3.0)
    advance(s, 0.05)
    assert s["wall"].offset == pytest.approx(10.0 * 0.05)
    assert s["wall"].H == 10.0


def test_loaded_wall_without_contact_falls_with_its_own_drag_P_ext_over_kappa():
    s = lone_particle_system(y=2.0, kappa=4.0, P_ext=2.0)
    advance(s, 0.1)
    assert s["wall"].H == pytest.approx(10.0 - 0.1 * 2.0 / 4.0, rel=1e-12)


def test_unresisted_wall_falls_at_most_one_displacement_limit_per_step():
    s = lone_particle_system(y=2.0, kappa=0.0, P_ext=2.0)
    out = advance(s, 1e-2, max_steps=5)
    assert s["wall"].H == pytest.approx(10.0 - 5 * 1e-3, rel=1e-9)
    assert out.capped == 5


def test_top_wall_force_balance_holds_at_every_step(sheared_sim):
    """kappa l_x v_y = F_w + dt (G - K_w v_y) - P_ext l_x, the wall's linearised end-of-step
    force balance, to round-off, step after step."""
    sim = sheared_sim
    lay = sim.layout
    lx = lay.width
    for _ in range(20):
        sim.out.overlap = 0.0
        stepper.advance(
            sim.pair_forces, sim.spring_rates, sim.layer(), sim.wall, sim.prm, 10.0, 1, sim.out
        )
        o = sim.out
        dt, vy = o.dt, o.v_y
        lhs = sim.kappa * lx * vy
        rhs = o.F_w + dt * (o.G - o.K_w * vy) - 100.0 * lx
        assert lhs == pytest.approx(rhs, abs=1e-9 * 100.0 * lx)
        assert o.F_w > 0
        if o.status == stepper.STATUS_REBUILD:
            sim.rebuild()


def test_heun_steps_are_second_order_in_dt():
    """Halving dt divides the error of a relaxing contact by about 4."""

    def final(dt):
        s = lone_particle_system(y=1.7)  # overlaps the bottom-wall disk below it by 0.3
        s["pos"][0, 0] = 7.0
        s["prm"].shear = 0.0
        s["prm"].dt_c = dt
        s["prm"].dmax = 1.0
        advance(s, 0.02, friction=False)
        return s["pos"][0].copy()

    ref = final(1e-5)
    assert ref[1] > 1.7 + 0.1  # it was pushed out
    e1 = np.linalg.norm(final(4e-4) - ref)
    e2 = np.linalg.norm(final(2e-4) - ref)
    assert 3.0 < e1 / e2 < 5.0


def test_particle_pinched_between_the_walls_rolls_with_their_velocity_at_contact():
    """Friction sticks a disk squeezed between the two rough walls: its contact points move
    with the walls (bottom at rest, top at H): it rolls, Omega = -2, instead of turning with
    the background rotation -1/2."""
    H = 3.9
    s = lone_particle_system(y=H / 2, kappa=1e3, P_ext=2.0, H=H)
    s["pos"][0, 0] = 7.0  # between bottom disk 7 and top disk 7
    s["prm"].mu = 10.0  # no sliding
    advance(s, 0.1)  # the springs charge over a slip of about 0.013 a (strain 0.02)
    # state after the transient: forces, velocities, contact-point slip
    pf, sr = forces.make_pair_forces(True)
    pos, radii, pairs, xi = s["pos"], s["radii"], s["pairs"], s["xi"].copy()
    n = len(pos)
    force, torque, fpair = np.zeros((n, 2)), np.zeros(n), np.zeros((len(pairs), 2))
    pf(pos, radii, pairs, xi, 20.0, 1e3, 5e2, 10.0, force, torque, fpair)
    vel, om = np.zeros((n, 2)), np.zeros(n)
    solve_drag_only(force, torque, pos, s["c_t"], s["c_r"], 1, 1.0, vel, om)
    top = 1 + (n - 1) // 2
    vel[top:, 0] = s["wall"].H
    rate = np.zeros((len(pairs), 2))
    sr(pos, radii, pairs, vel, om, 20.0, rate)
    touching = np.flatnonzero(np.abs(fpair).sum(axis=1) > 0)
    assert len(touching) == 2  # one contact with each wall
    assert np.abs(rate[touching]).max() < 1e-2 * H  # 17 % of H without friction
    # rolling on contacts a_c = H/4 from the centre: Omega = -(V/2) / a_c, V = H the top speed
    assert om[0] == pytest.approx(-(s["wall"].H / 2) / (H / 4), rel=0.06)
