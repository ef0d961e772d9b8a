"""Lubricated steps with implicit contact springs (ROS2): stiffness, order, stability, choice."""

from __future__ import annotations

import attrs
import numpy as np
import pytest
import scipy.sparse as sp

from granflow.errors import SceneError
from granflow.particles import stepper
from granflow.particles.contact_stiffness import (
    APART,
    NORMAL_ONLY,
    STICKING,
    add_contact_stiffness,
    apply_contact_stiffness,
)
from granflow.particles.forces import spring_rates_frictional
from granflow.particles.resistance import LubricatedSystem
from granflow.particles.solver import Simulation
from granflow.particles.stepper_implicit import GAMMA, GAMMA_SMALL
from granflow.particles.stepper_lubricated import LubricatedStepper, contact_relaxation_rate

from .conftest import small_scene
from .test_stepper_lubricated import _contact_matrices


@pytest.fixture(scope="module")
def sheared():
    """A small layer sheared with lubrication for 0.3 strain at J = 1e-2 (N = 80)."""
    sim = Simulation(small_scene(**{"particles.lubrication": True}))
    sim.compress()
    sim.advance_to(0.3, 1e-2)
    return sim


def copy_sim(sim):
    return Simulation.from_state(sim.scene, sim.state_dict())


def fixed_steps(sim, strain, dt, implicit, J=1e-2, gamma=None):
    """``strain`` of lubricated steps of exactly ``dt`` (contact bound ``dt``, no displacement
    limit), with either spring scheme. Returns the number of steps taken."""
    lay = sim.layout
    lub = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total, implicit=implicit)
    lub.gamma = gamma
    sim.prm.P_ext = 1.0 / J
    sim.prm.shear = 1.0
    sim.prm.dmax = 1.0
    sim.prm.dt_c = dt
    sim.prm.abort = np.inf
    reach = LubricatedStepper.required_reach(sim.radii)
    sim.prm.reach = reach
    sim.prm.skin = sim.cutoff + sim.opts.skin - reach
    sim.out.dt = 0.0
    goal = sim.strain + strain
    n0 = sim.out.steps
    while sim.out.strain < goal:
        sim.call_kernel(lub.advance, goal)
        assert np.isfinite(sim.wall.H)
        if sim.out.status == stepper.STATUS_REBUILD:
            sim.rebuild()
    return int(sim.out.steps - n0)


def explicit_bound(sim):
    """The Heun stability bound of the stiffest lubricated contact, ``2 / (k_n mu_c)``."""
    return 2.0 / (sim.k_n * contact_relaxation_rate(sim.radii, 0.5, True))


def positions(sim):
    return sim.pos[: sim.layout.n_mobile].copy()


def distance(sim, p, q):
    d = p - q
    d[:, 0] -= sim.layout.width * np.rint(d[:, 0] / sim.layout.width)
    return float(np.abs(d).max())


def test_the_stiffness_added_to_the_resistance_is_that_of_the_contact_springs(sheared):
    # against an independent dense assembly of sum k b b^T over the contacts (normal springs,
    # tangential ones where they stick), on the same unknowns as the resistance matrix
    sim = copy_sim(sheared)
    sim.contact_forces()  # the springs as the contact kernel leaves them (projected, capped)
    K, R = _contact_matrices(sim, with_tangential=True)
    lay, nm = sim.layout, sim.layout.n_mobile
    system = LubricatedSystem(nm, lay.top_start, lay.n_total)
    system.assemble(
        sim.pos, sim.radii, sim.pairs, lay.width, drag_t=sim.c_t[:nm], drag_r=sim.c_r[:nm],
        kappa_lx=sim.kappa * lay.width,
    )  # fmt: skip
    data, rhs = system.data.copy(), system.rhs.copy()
    kind = np.zeros(len(sim.pairs), np.int8)
    h, u_top = 0.37, sim.H
    n_contacts = add_contact_stiffness(
        sim.pos, sim.radii, sim.pairs, sim.xi, lay.width, nm, lay.top_start, sim.k_n,
        sim.prm.k_t, sim.part.friction, True, h, 1.0, u_top, system.slots, data, rhs,
        kind,
    )  # fmt: skip
    counts = np.bincount(kind, minlength=3)
    assert counts[NORMAL_ONLY] > 0 and counts[STICKING] > 0  # both kinds are exercised
    assert n_contacts == counts[NORMAL_ONLY] + counts[STICKING] == len(kind) - counts[APART]
    A = sp.csr_matrix((data, system.indices, system.indptr), shape=R.shape).toarray()
    assert np.abs(A - (R + h * K)).max() < 1e-12 * np.abs(K).max()
    # the right-hand side: minus h K on the affine velocities of the unknowns, plus the top
    # wall's imposed sliding u_top on the tangential springs of its sticking contacts
    u_aff = np.zeros(R.shape[0])
    u_aff[0 : 3 * nm : 3] = sim.pos[:nm, 1]
    u_aff[2 : 3 * nm : 3] = -0.5
    expected = -h * K @ u_aff
    sliding = 0
    for p, (i, j) in enumerate(sim.pairs):
        if max(i, j) < lay.top_start or kind[p] != STICKING:
            continue
        rx = sim.pos[j, 0] - sim.pos[i, 0]
        rx -= lay.width * np.rint(rx / lay.width)
        nv = np.array([rx, sim.pos[j, 1] - sim.pos[i, 1]])
        nv /= np.hypot(*nv)
        tv = np.array([-nv[1], nv[0]])
        bt = np.zeros(R.shape[0])  # b_t on the unknowns (as in _contact_matrices)
        for k, sgn in ((i, -1.0), (j, 1.0)):
            if k < nm:
                bt[3 * k : 3 * k + 2] += sgn * tv
                bt[3 * k + 2] -= sim.radii[k]
            else:
                bt[-1] += sgn * tv[1]
                wall_rate = sgn * tv[0] * u_top  # the wall disk's imposed x velocity
        expected -= h * sim.prm.k_t * wall_rate * bt
        sliding += 1
    assert sliding > 0  # a sticking top-wall contact is exercised
    shift = rhs - system.rhs
    assert np.abs(shift - expected).max() < 1e-12 * np.abs(expected).max()
    # K applied to a velocity field (imposed ones zero) and its spring rates
    r = np.random.default_rng(1).normal(size=R.shape[0])
    vel, om = np.zeros((lay.n_total, 2)), np.zeros(lay.n_total)
    vel[:nm, 0], vel[:nm, 1], om[:nm] = r[0 : 3 * nm : 3], r[1 : 3 * nm : 3], r[2 : 3 * nm : 3]
    vel[lay.top_start :, 1] = r[-1]
    rate = np.zeros((len(sim.pairs), 2))
    spring_rates_frictional(sim.pos, sim.radii, sim.pairs, vel, om, lay.width, rate)
    out = np.zeros(R.shape[0])
    apply_contact_stiffness(
        sim.pos, sim.radii, sim.pairs, lay.width, nm, lay.top_start, sim.k_n,
        sim.prm.k_t, kind, vel, om, r[-1], rate, out,
    )  # fmt: skip
    assert np.abs(out - K @ r).max() < 1e-12 * np.abs(K @ r).max()
    # SPD: the stiffness only adds h k b b^T >= 0
    assert np.linalg.eigvalsh(A)[0] > 0


def test_implicit_steps_converge_at_second_order_to_the_explicit_trajectory(sheared):
    # stiff springs (the explicit bound 2/(k mu_c) sets the step): halving dt divides the
    # change by ~4 (first order, e.g. without the wall's sliding in stage 1, would give 2)
    base = copy_sim(sheared)
    base.control.set_stiffness(5e5)
    h = 0.4 * explicit_bound(base)
    strain = 0.005
    ends = []
    for scale in (1, 2, 4):
        sim = copy_sim(base)
        n = fixed_steps(sim, strain, h / scale, implicit=True)
        assert n == pytest.approx(strain / (h / scale), rel=0.02)
        ends.append((positions(sim), sim.H))
    ref = copy_sim(base)
    fixed_steps(ref, strain, h / 4, implicit=False)
    (p1, H1), (p2, _), (p3, H3) = ends
    d12, d23 = distance(base, p1, p2), distance(base, p2, p3)
    assert d12 / d23 > 3.0
    # (the wall height changes by ~1e-8 a between the three: at the solver's tolerance)
    assert abs(H1 - H3) < 1e-6
    # and to the explicit (Heun) trajectory at the same order
    assert distance(base, p3, positions(ref)) < 2 * d23
    assert d12 < 1e-5  # a (the disks move ~0.005 a affinely meanwhile)


def test_implicit_steps_stay_stable_and_accurate_far_beyond_the_explicit_bound(sheared):
    # 30 times the explicit stability bound: the implicit step follows the resolved trajectory
    # within a few % of the layer's motion, while the explicit step at 3 times its bound is
    # unstable (its oscillation saturates as contacts chatter open and slide: a wrong layer)
    base = copy_sim(sheared)
    base.control.set_stiffness(5e6)
    hb = explicit_bound(base)
    strain = 0.01
    ref = copy_sim(base)
    H0 = ref.H
    fixed_steps(ref, strain, 0.25 * hb, implicit=False)
    big = copy_sim(base)
    n = fixed_steps(big, strain, 30 * hb, implicit=True)
    assert n < strain / (25 * hb)
    assert abs(big.H - ref.H) < 0.05 * abs(ref.H - H0)
    assert distance(base, positions(big), positions(ref)) < 0.05
    assert big.out.overlap < 1.5 * ref.out.overlap
    unstable = copy_sim(base)
    with np.errstate(all="ignore"):
        fixed_steps(unstable, strain, 3 * hb, implicit=False)
    assert abs(unstable.H - ref.H) > 0.2 * abs(ref.H - H0)


def test_each_root_of_gamma_is_the_more_accurate_in_its_range_of_steps(sheared):
    # both roots of g^2 - 2 g + 1/2 are L-stable: at 3 explicit bounds 1 - 1/sqrt(2) errs less,
    # at 30 Verwer's 1 + 1/sqrt(2) (its stage values do not overshoot the stiff limit)
    base = copy_sim(sheared)
    base.control.set_stiffness(5e6)
    hb = explicit_bound(base)
    ref = copy_sim(base)
    H0 = ref.H
    fixed_steps(ref, 0.01, 0.25 * hb, implicit=False)
    for m, better, worse in ((3, GAMMA_SMALL, GAMMA), (30, GAMMA, GAMMA_SMALL)):
        err = {}
        for g in (better, worse):
            sim = copy_sim(base)
            fixed_steps(sim, 0.01, m * hb, implicit=True, gamma=g)
            err[g] = abs(sim.H - ref.H) / abs(ref.H - H0)
        assert err[better] < 0.5 * err[worse], m


def test_auto_springs_are_implicit_only_where_the_explicit_contact_bound_is_short(sheared):
    sim = copy_sim(sheared)
    sim.prm.dmax = sim.part.displacement_limit
    sim.prm.shear = 1.0
    cap = sim.part.displacement_limit / (2.0 * sim.radii.max())
    f = sim.opts.contact_fraction(True)
    soft = f * explicit_bound(sim) * sim.k_n / (10 * cap)  # the explicit bound: 10 cap
    for k, implicit in ((soft, False), (soft * 1000, True)):
        sim.control.set_stiffness(k)
        assert sim.control.implicit_springs is implicit
        rate = contact_relaxation_rate(sim.radii, 0.5, not implicit)
        assert sim.prm.dt_c == pytest.approx(min(f * 2 / (k * rate), cap), rel=1e-12)
    for springs, implicit in (("explicit", False), ("implicit", True)):
        forced = copy_sim(sheared)
        forced.opts = attrs.evolve(forced.opts, springs=springs)
        forced.control.set_stiffness(soft * 1000 if springs == "explicit" else soft)
        assert forced.control.implicit_springs is implicit


def test_the_auto_choice_does_not_follow_the_users_fraction(sheared):
    # a smaller fraction asks for shorter steps: it must not switch to the implicit springs
    sim = copy_sim(sheared)
    sim.prm.dmax = sim.part.displacement_limit
    sim.prm.shear = 1.0
    cap = sim.part.displacement_limit / (2.0 * sim.radii.max())
    # the explicit bound at the auto fraction: 1/8 of the cap (explicit under "auto")
    k = 0.8 * explicit_bound(sim) * sim.k_n / (cap / 8)
    sim.control.set_stiffness(k)
    assert not sim.control.implicit_springs
    sim.opts = attrs.evolve(sim.opts, contact_time_fraction=0.1)
    sim.control.contact_time()
    assert not sim.control.implicit_springs
    assert sim.prm.dt_c == pytest.approx(0.1 * explicit_bound(sim), rel=1e-12)


def test_an_explicit_step_never_takes_a_fraction_above_one():
    # a fraction above 1 is for the implicit springs: the drag-only preparation keeps 1
    sim = Simulation(
        small_scene(**{"particles.lubrication": True, "engine.springs": "implicit",
                       "engine.contact_time_fraction": 4.0})
    )  # fmt: skip
    assert sim.prm.dt_c == pytest.approx(sim.c_t.min() / sim.k_n, rel=1e-12)


def test_a_frictionless_auto_scene_keeps_explicit_springs():
    sim = Simulation(small_scene(**{"particles.lubrication": True, "particles.friction": 0.0}))
    sim.compress()
    sim.advance_to(0.05, 1e-2)
    sim.control.set_stiffness(1e9)
    assert not sim.control.implicit_springs


def test_a_dilation_with_implicit_springs_follows_the_explicit_one_with_longer_steps():
    # through the engine (pre-shear at J = 1e-3, stiff springs; step to 1e-2): the same H(t)
    # to a few % of its change, within the overlap bound, with longer steps at the end (the
    # recorded dt of both kernels is their last full step)
    from .test_solver import run

    series = {}
    for springs in ("explicit", "implicit"):
        sc = small_scene(**{"particles.lubrication": True, "engine.springs": springs,
                            "protocol.J_initial": 1e-3, "protocol.J_final": 1e-2,
                            "particles.preshear_strain": 0.3, "protocol.strain": 0.1,
                            "protocol.record_profiles_at": [0.0, 0.1]})  # fmt: skip
        series[springs] = s = run(sc).series
        assert np.all(np.isfinite(s["H_over_a"]))
        assert np.max(s["max_overlap"]) <= sc.particles.max_overlap * 1.005
    e, i = series["explicit"], series["implicit"]
    change = e["H_over_a"][-1] - e["H_over_a"][0]
    assert change > 0.3  # a (the layer dilates)
    assert np.abs(i["H_over_a"] - e["H_over_a"]).max() < 0.03 * change
    assert i["dt"][-1] > 1.5 * e["dt"][-1]


@pytest.mark.parametrize(
    "over, expected",
    [
        ({"engine.springs": "semi"}, "engine.springs"),
        ({"engine.springs": "explicit", "engine.contact_time_fraction": 4.0},
         "engine.contact_time_fraction"),
        ({"engine.contact_time_fraction": 50.0}, "contact_time_fraction"),
        ({"engine.contact_time_fraction": 4.0}, "engine.contact_time_fraction"),  # "auto"
    ],
)  # fmt: skip
def test_bad_spring_options_are_refused_naming_the_key(over, expected):
    with pytest.raises(SceneError, match=expected):
        Simulation(small_scene(**{"particles.lubrication": True, **over}))
