"""Contact damping and the lubrication cut-off shift as scene keys.

``particles.contact_damping``: ``"lubrication"`` (the default: the lubrication frozen at zero
gap is the contact dashpot) or ``"relaxation_time"`` (LF_DEM's normal dashpot: the squeeze
function replaced in contact by ``L_c = 4 k_n t_r / (6 pi)``, ``t_r`` =
``particles.contact_relaxation_time``, the log terms frozen at contact as before);
``particles.lubrication_shift``: the gap functions shifted to vanish at the cut-off (the
default) or the unshifted, abruptly cut Mari et al. forms. The stress identities for every
model are in ``test_lubricated_stress.py``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import attrs
import numpy as np
import pytest

import granflow
from granflow.errors import SceneError
from granflow.particles import cells, forces, measure, stepper
from granflow.particles.lubrication import (
    DELTA,
    FROZEN_CONTACT,
    GAP_CUTOFF,
    contact_dashpot,
    contact_squeeze_function,
    gap_functions,
    pair_coefficients,
    pair_resistance,
    pair_strain_force,
    pair_stresslet,
)
from granflow.particles.resistance import LubricatedSystem
from granflow.particles.solver import PHASE_PRESHEAR, Simulation
from granflow.particles.stepper_lubricated import LubricatedStepper, contact_relaxation_rate

from .conftest import small_scene
from .test_stepper_lubricated import _contact_matrices

sys.path.insert(0, str(Path(__file__).parent))
from lubrication_packings import dense_packing, pair_list

PI = math.pi
A_S = 2.0 / 2.4  # the engine's radii at size ratio 1.4 (mean radius 1)
A_L = 1.4 * A_S
RELAX = {"particles.contact_damping": "relaxation_time"}


def relaxation_dashpot(ai, aj, k_n, t_r):
    """The normal dashpot ``6 pi a_i g1(lam) L_c`` of LF_DEM, ``g1 = 2 lam^2/(1+lam)^3``."""
    lam = aj / ai
    return 6 * PI * ai * 2 * lam**2 / (1 + lam) ** 3 * (4 * k_n * t_r / (6 * PI))


# ---------------------------------------------------------------------- the gap functions


def test_the_contact_squeeze_function_is_lf_dem_normal_dashpot_over_granflow_prefactor():
    k_n, t_r = 3.7e5, 1e-3
    lc = contact_squeeze_function(k_n, t_r)
    assert lc == pytest.approx(4 * k_n * t_r / (6 * PI), rel=1e-15)
    assert contact_squeeze_function(k_n, None) == FROZEN_CONTACT < 0
    # proportional to k_n: it must follow the auto stiffness
    assert contact_squeeze_function(2 * k_n, t_r) == pytest.approx(2 * lc, rel=1e-15)
    for ai, aj in ((1.0, 1.0), (A_S, A_L), (A_L, A_S), (0.5, 3.0)):
        # granflow's squeeze coefficient is 6 pi a_i g1(lam) L: the same prefactor as LF_DEM's
        xa = pair_coefficients(ai, aj, 1.0, 0.0)[0]
        lam = aj / ai
        assert xa == pytest.approx(6 * PI * ai * 2 * lam**2 / (1 + lam) ** 3, rel=1e-14)
        dash = contact_dashpot(ai, aj, contact_lub=lc)
        assert dash == pytest.approx(relaxation_dashpot(ai, aj, k_n, t_r), rel=1e-14)
        assert dash == pytest.approx(8 * ai**2 * aj**2 / (ai + aj) ** 3 * k_n * t_r, rel=1e-14)
    # equal disks of radius a: the dashpot a k_n t_r, the relaxation time a t_r
    assert contact_dashpot(A_S, A_S, contact_lub=lc) == pytest.approx(A_S * k_n * t_r, rel=1e-14)
    # about 120 times weaker than the frozen lubrication (1/delta against 4 k_n t_r/(6 pi))
    frozen = contact_dashpot(1.0, 1.0)
    assert frozen == pytest.approx(1.5 * PI * (1 / DELTA - 1 / (GAP_CUTOFF + DELTA)), rel=1e-14)
    assert 5 < frozen / contact_dashpot(1.0, 1.0, contact_lub=lc) < 50


@pytest.mark.parametrize("continuous", [True, False])
def test_in_contact_only_the_squeeze_function_is_replaced(continuous):
    lc = 12.5
    for xi in (-0.03, -1e-6, 0.0):
        frozen = gap_functions(xi, DELTA, GAP_CUTOFF, continuous)
        dashpot = gap_functions(xi, DELTA, GAP_CUTOFF, continuous, lc)
        assert dashpot[0] == lc
        assert dashpot[1] == frozen[1]  # the log terms stay frozen at contact
        assert frozen == gap_functions(0.0, DELTA, GAP_CUTOFF, continuous)
    for xi in (1e-9, 1e-3, 0.1, 0.49, 0.5, 0.7):  # out of contact: bit for bit the lubrication
        assert gap_functions(xi, DELTA, GAP_CUTOFF, continuous, lc) == gap_functions(
            xi, DELTA, GAP_CUTOFF, continuous
        )
    # the pair blocks of a contact: the normal entries scale, shear and rotation do not
    ai, aj = A_S, A_L
    d = (ai + aj) * (1 - 0.01) * np.array([0.6, 0.8])
    opts = {"continuous": continuous}
    r0 = pair_resistance(ai, aj, *d, **opts)
    r1 = pair_resistance(ai, aj, *d, contact_lub=lc, **opts)
    n = d / np.hypot(*d)
    bn = np.array([n[0], n[1], 0.0, -n[0], -n[1], 0.0])
    l0 = gap_functions(0.0, DELTA, GAP_CUTOFF, continuous)[0]
    xa_unit = pair_coefficients(ai, aj, 1.0, 0.0)[0]
    np.testing.assert_allclose(r1 - r0, (lc - l0) * xa_unit * np.outer(bn, bn), atol=1e-9)
    # R_FE:E_inf and the stresslets use the same squeeze function: the normal part of the
    # strain force scales with it, the tangential part and the torques do not
    f0 = pair_strain_force(ai, aj, *d, **opts)
    f1 = pair_strain_force(ai, aj, *d, contact_lub=lc, **opts)
    t = np.array([-n[1], n[0]])
    assert f1[:2] @ n == pytest.approx(lc / l0 * (f0[:2] @ n), rel=1e-12)
    assert f1[:2] @ t == pytest.approx(f0[:2] @ t, rel=1e-12)
    np.testing.assert_array_equal(f1[[2, 5]], f0[[2, 5]])
    vi, vj = (0.1, -0.3, 0.2), (-0.2, 0.1, 0.05)
    s0 = pair_stresslet(ai, aj, *d, vi, vj, **opts)
    s1 = pair_stresslet(ai, aj, *d, vi, vj, contact_lub=lc, **opts)
    assert not np.allclose(s0, s1)
    blk = pair_resistance(ai, aj, *d, contact_lub=lc, **opts)
    force_j = (-blk @ np.concatenate([vi, vj]) + f1)[3:5]  # the dipole identity holds
    dip = -(ai + aj) * np.array(
        [n[0] * force_j[0], 0.5 * (n[0] * force_j[1] + n[1] * force_j[0]), n[1] * force_j[1]]
    )
    np.testing.assert_allclose(s1[:3] + s1[3:], dip, rtol=1e-10, atol=1e-10)


def test_the_dashpot_at_the_frozen_value_gives_the_default_system_bit_for_bit(rng):
    pos, rad, nm, ts, width, _ = dense_packing(120, 0.78, rng)
    pairs = pair_list(pos, rad, nm, width)
    kw = {"shear": 1.0, "u_top": 3.0, "force": rng.normal(size=(nm, 2)), "kappa_lx": 10.0}
    systems = []
    for contact_lub in (FROZEN_CONTACT, 1 / DELTA - 1 / (GAP_CUTOFF + DELTA), 5.0):
        s = LubricatedSystem(nm, ts, len(rad), contact_lub=contact_lub)
        s.assemble(pos, rad, pairs, width, **kw)
        systems.append(s)
    default, same, weak = systems
    np.testing.assert_array_equal(same.data, default.data)
    np.testing.assert_array_equal(same.rhs, default.rhs)
    assert not np.array_equal(weak.data, default.data)
    # and the solve differs only through the contacts' normal dashpots
    u0, _ = default.solve()
    u1, _ = weak.solve()
    assert np.abs(u1 - u0).max() > 1e-6 * np.abs(u0).max()


def test_lubrication_shift_false_gives_the_unshifted_mari_forms_and_their_jump():
    for xi in (0.1, 0.49):
        lub, log_lub = gap_functions(xi, DELTA, GAP_CUTOFF, False)
        assert lub == pytest.approx(1 / (xi + DELTA), rel=1e-14)
        assert log_lub == pytest.approx(math.log(1 / (xi + DELTA)), rel=1e-14)
        s_lub, s_log = gap_functions(xi, DELTA, GAP_CUTOFF, True)
        assert s_lub == pytest.approx(1 / (xi + DELTA) - 1 / (GAP_CUTOFF + DELTA), rel=1e-14)
        assert s_log == pytest.approx(math.log((GAP_CUTOFF + DELTA) / (xi + DELTA)), rel=1e-14)
    # the numbers: unshifted (L, ln L) and shifted, at xi = 0.1 and 0.49
    table = {0.1: ((9.900990, 2.292635), (7.904982, 1.601486)),
             0.49: ((2.036660, 0.711311), (0.040652, 0.020162))}  # fmt: skip
    for xi, (sharp, smooth) in table.items():
        np.testing.assert_allclose(gap_functions(xi, DELTA, GAP_CUTOFF, False), sharp, rtol=1e-6)
        np.testing.assert_allclose(gap_functions(xi, DELTA, GAP_CUTOFF, True), smooth, rtol=1e-5)
    # at the cut-off: the unshifted forms jump from (1/(xi_c+delta), ln(1/(xi_c+delta))) to 0
    below = gap_functions(GAP_CUTOFF * (1 - 1e-12), DELTA, GAP_CUTOFF, False)
    assert below[0] == pytest.approx(1 / (GAP_CUTOFF + DELTA), rel=1e-9)  # 1.996
    assert below[1] == pytest.approx(-math.log(GAP_CUTOFF + DELTA), rel=1e-9)  # 0.691
    assert gap_functions(GAP_CUTOFF, DELTA, GAP_CUTOFF, False) == (0.0, 0.0)
    smooth = gap_functions(GAP_CUTOFF * (1 - 1e-12), DELTA, GAP_CUTOFF, True)
    assert abs(smooth[0]) < 1e-9 and abs(smooth[1]) < 1e-9
    # in contact the unshifted frozen values are 1/delta and ln(1/delta)
    assert gap_functions(-0.01, DELTA, GAP_CUTOFF, False) == (1 / DELTA, -math.log(DELTA))


# ---------------------------------------------------------------------- a pair in contact


def _pair_kernel(a1, a2, ov0, k_n, t_r, implicit, dt):
    """Two disks overlapping by ``ov0`` along x, far from both walls, no flow: the engine's
    lubricated kernel (Heun or ROS2) with LF_DEM's dashpot; returns a function that advances
    to a time and returns the overlap."""
    n_wall, width, H = 10, 20.0, 12.0
    pos = np.zeros((2 + 2 * n_wall, 2))
    pos[0] = (8.0, 6.0)
    pos[1] = (8.0 + a1 + a2 - ov0, 6.0)
    xw = np.arange(n_wall) * 2.0 + 1.0
    pos[2 : 2 + n_wall, 0] = xw
    pos[2 + n_wall :, 0] = xw
    pos[2 + n_wall :, 1] = H
    radii = np.concatenate([[a1, a2], np.ones(2 * n_wall)])
    top_start = 2 + n_wall
    pairs = cells.neighbour_pairs(pos, 2, width, 3.8)
    prm = stepper.record(
        stepper.PARAM_DTYPE, width=width, k_n=k_n, k_t=k_n / 2, mu=0.0, P_ext=0.0, kappa=1.0,
        dmax=1.0, dt_c=dt, shear=0.0, skin=1.0, reach=2.8, abort=np.inf,
    )  # fmt: skip
    pf, sr = forces.make_pair_forces(False)
    lub = LubricatedStepper(2, top_start, len(pos), implicit=implicit, contact_relaxation_time=t_r)
    wall = stepper.record(stepper.WALL_DTYPE, H=H)
    out = stepper.record(stepper.OUT_DTYPE)
    c_t = 6 * PI * radii[:2]
    c_r = 8 * PI * radii[:2] ** 3
    xi = np.zeros((len(pairs), 2))
    na = np.zeros((len(pos), 2))

    def overlap_at(t):
        layer = stepper.Layer(pos, radii, c_t, c_r, 2, top_start, xw.copy(), pairs,
                              cells.top_wall_pairs(pairs, top_start), xi, na)  # fmt: skip
        lub.advance(pf, sr, layer, wall, prm, t, 10**6, out)
        assert out.status == stepper.STATUS_GOAL
        return a1 + a2 - (pos[1, 0] - pos[0, 0])

    return overlap_at, lub


@pytest.mark.parametrize(
    "a2, k_n, implicit",
    [(1.0, 1e5, False), (1.4, 1e5, False), (1.0, 4e5, False), (1.0, 1e5, True), (1.4, 4e5, True)],
)
def test_a_pressed_pair_relaxes_in_a_t_r_with_the_relaxation_time_dashpot(a2, k_n, implicit):
    """The overlap of two disks of radii 1 and a2 decays as exp(-t/tau) with tau =
    (d_1 d_2/(d_1 + d_2) + X_c)/k_n, X_c = 8 a_1^2 a_2^2/(a_1+a_2)^3 k_n t_r (a t_r plus the
    drag's share for equal disks), whatever k_n: the fitted tau, through the engine's kernels
    (both ROS2 stages too), and 40 times shorter than with the frozen lubrication."""
    a1, t_r, ov0 = 1.0, 1e-3, 1e-3
    d1, d2 = 6 * PI * a1, 6 * PI * a2
    x_c = 8 * a1**2 * a2**2 / (a1 + a2) ** 3 * k_n * t_r
    tau = (d1 * d2 / (d1 + d2) + x_c) / k_n
    overlap_at, lub = _pair_kernel(a1, a2, ov0, k_n, t_r, implicit, tau / 200)
    times = tau * np.arange(0.25, 3.01, 0.25)
    ov = np.array([overlap_at(t) for t in times])
    assert lub.system.contact_lub == contact_squeeze_function(k_n, t_r)
    slope, intercept = np.polyfit(times, np.log(ov), 1)
    tau_fit = -1.0 / slope
    assert tau_fit == pytest.approx(tau, rel=2e-4)
    assert math.exp(intercept) == pytest.approx(ov0, rel=1e-3)
    np.testing.assert_allclose(ov, ov0 * np.exp(-times / tau), rtol=1e-3)
    # the stated time a t_r (equal disks; 8 lam^2/(1+lam)^3 a_1 t_r else) plus the drag share
    assert tau_fit == pytest.approx(8 * a2**2 / (1 + a2) ** 3 * t_r, rel=0.1)
    frozen = (d1 * d2 / (d1 + d2) + contact_dashpot(a1, a2)) / k_n
    assert frozen > 40 * tau_fit * 1e5 / k_n


# ---------------------------------------------------------------------- the time-step bound


def test_the_contact_rate_against_the_relaxation_time_dashpot():
    """The normal spring against L_c relaxes at (a_i+a_j)^3/(8 a_i^2 a_j^2 t_r), fastest for
    two small disks: 1/(a_s t_r) whatever k_n; with friction the tangential springs against
    the frozen log terms, unchanged, bind once k_n is large."""
    t_r = 1e-3
    for k_n in (1e4, 1e5, 1e6):
        lc = contact_squeeze_function(k_n, t_r)
        rate = contact_relaxation_rate([A_S, A_L], friction=False, contact_lub=lc)
        assert rate * k_n == pytest.approx(1 / (A_S * t_r), rel=1e-9)
    frozen = contact_relaxation_rate([A_S, A_L], friction=False)
    # the frozen dashpot relaxes two small disks 4.7 times slower at k_n = 1e6 (X_0/k_n =
    # 3.9e-3 against a_s t_r = 8.3e-4), 47 times at 1e5
    assert frozen * 1e6 == pytest.approx(1 / float(contact_dashpot(A_S, A_S)) * 1e6, rel=1e-9)
    assert 4 < 1 / (A_S * t_r) / (frozen * 1e6) < 5
    k_n = 1e6
    lc = contact_squeeze_function(k_n, t_r)
    tangential = contact_relaxation_rate([A_S, A_L])
    assert contact_relaxation_rate([A_S, A_L], contact_lub=lc) == pytest.approx(
        tangential, rel=1e-9
    )
    # the unshifted log terms are larger: slower tangential modes
    unshifted = contact_relaxation_rate([A_S, A_L], continuous=False, contact_lub=lc)
    assert unshifted < 0.95 * tangential


def _bound_sim(**over):
    sim = Simulation(small_scene(**{"particles.lubrication": True, **over}))
    sim.start_phase(PHASE_PRESHEAR)  # the lubricated kernel's bound (no preparation needed)
    sim.prm.shear = 1.0
    sim.prm.dmax = sim.part.displacement_limit
    return sim


def test_the_engine_bound_follows_the_dashpot_the_shift_and_the_stiffness():
    cap = 1e-3 / (2 * float(np.max(_bound_sim().radii)))
    # frictionless, small t_r: the normal spring against a t_r sets the step, 0.8 * 2 a_s t_r
    t_r = 1e-5
    frictionless = {"particles.friction": 0.0, "engine.springs": "explicit"}
    sim = _bound_sim(**RELAX, **frictionless, **{"particles.contact_relaxation_time": t_r})
    a_min = float(sim.radii.min())  # (the inserted disks, not yet grown to A_S)
    for k_n in (1e5, 1e7):
        sim.control.set_stiffness(k_n)
        assert sim.prm.dt_c == pytest.approx(0.8 * 2 * a_min * t_r, rel=1e-9)
        assert sim.prm.dt_c < 0.05 * cap
        # the typical relaxation time of the auto stiffness: median(c)/k_n + 2 a_med t_r
        c = float(np.median(sim.c_t))
        a = float(np.median(sim.radii[: sim.layout.n_mobile]))
        assert sim.control.relaxation_time() == pytest.approx(c / k_n + 2 * a * t_r, rel=1e-12)
    # the default at the same stiffness: the frozen lubrication, a 30 times longer bound (capped)
    dflt = _bound_sim(**frictionless)
    dflt.control.set_stiffness(1e7)
    rate = contact_relaxation_rate(dflt.radii, 0.5, False)
    assert dflt.prm.dt_c == pytest.approx(min(0.8 * 2 / (1e7 * rate), cap), rel=1e-12)
    assert dflt.prm.dt_c > 30 * sim.prm.dt_c
    # with friction and the unshifted functions: the tangential rate against ln(1/delta)
    fr = _bound_sim(**RELAX, **{"particles.lubrication_shift": False, "engine.springs": "explicit"})
    fr.control.set_stiffness(1e6)
    rate = contact_relaxation_rate(
        fr.radii, 0.5, True, continuous=False, contact_lub=contact_squeeze_function(1e6, 1e-3)
    )
    assert fr.prm.dt_c == pytest.approx(0.8 * 2 / (1e6 * rate), rel=1e-12)
    assert rate < 0.95 * contact_relaxation_rate(fr.radii, 0.5, True)


@pytest.fixture(scope="module")
def relax_sheared():
    """A small layer sheared 0.3 with the relaxation-time dashpot at J = 1e-2 (auto stiffness)."""
    sim = Simulation(small_scene(**{"particles.lubrication": True, **RELAX}))
    sim.compress()
    sim.advance_to(0.3, 1e-2)
    return sim


def test_the_contact_rate_bounds_the_stiffest_mode_with_the_relaxation_time_dashpot(
    relax_sheared,
):
    import scipy.linalg as sla

    sim = relax_sheared
    lc = sim._contact_lub()
    assert lc == contact_squeeze_function(sim.k_n, 1e-3)
    for tangential in (True, False):
        bound = sim.k_n * contact_relaxation_rate(sim.radii, 0.5, tangential, contact_lub=lc)
        K, R = _contact_matrices(sim, tangential, contact_lub=lc)
        lam = sla.eigh(K, R, eigvals_only=True)[-1]
        assert 0.3 * bound < lam <= bound * (1 + 1e-9)
        # the frozen lubrication's bound would not hold for these modes
        frozen = sim.k_n * contact_relaxation_rate(sim.radii, 0.5, tangential)
        if not tangential:
            assert lam > 5 * frozen


def test_the_dashpot_follows_every_change_of_the_stiffness(relax_sheared):
    sim = Simulation.from_state(relax_sheared.scene, relax_sheared.state_dict())
    sim.control.auto = False
    for k_n in (3e4, 1.2e5):
        sim.control.set_stiffness(k_n)
        sim.advance_to(sim.strain + 2e-3, 1e-2)
        lc = contact_squeeze_function(k_n, 1e-3)
        assert sim._lubricated.system.contact_lub == lc  # what the kernel was given
        assert sim._contact_lub() == lc  # what the measurements use
        rate = contact_relaxation_rate(sim.radii, 0.5, True, contact_lub=lc)
        assert sim.prm.dt_c == pytest.approx(
            min(0.8 * 2 / (k_n * rate), 1e-3 / (2 * float(sim.radii.max()))), rel=1e-12
        )


# ---------------------------------------------------------------------- stability of the kernel


def _run_kernel(sim, goal, J):
    """The engine's loop without its bound: the step bound is whatever ``prm`` holds."""
    sim.prm.P_ext = 1.0 / J
    worst = 0.0
    while sim.out.strain < goal:
        sim.call_kernel(sim._lubricated.advance, goal)
        worst = max(worst, sim.out.overlap)
        assert np.all(np.isfinite(sim.pos)) and np.isfinite(sim.H)
        if sim.out.status in (stepper.STATUS_REBUILD, stepper.STATUS_OVERLAP):
            sim.rebuild()
    return worst


def test_the_explicit_kernel_is_stable_at_the_auto_fraction_with_the_new_dashpot():
    """Frictionless, k_n = 1e7, t_r = 1e-5 (the normal modes relax in a t_r, far below the
    affine cap): a compaction step J 1e-2 -> 3e-3 over 0.01 strain (750 steps). At the auto
    fraction of the new bound the overlaps are those of half the step (converged, no growth,
    no NaN); at the bound of the frozen lubrication (capped by the affine limit, 32 times
    longer) the contacts rattle and the largest overlap is several times larger."""
    over = {**RELAX, "particles.contact_relaxation_time": 1e-5, "particles.friction": 0.0,
            "particles.stiffness": 1e7, "engine.springs": "explicit",
            "particles.lubrication": True}  # fmt: skip
    base = Simulation(small_scene(**over))
    base.compress()
    base.advance_to(0.02, 1e-2)
    state = base.state_dict()
    worst = {}
    for case in ("half", "auto", "frozen"):
        sim = Simulation.from_state(base.scene, state)
        if case == "half":
            sim.opts = attrs.evolve(sim.opts, contact_time_fraction=0.4)
        start = sim.strain
        sim.advance_to(start + 1e-9, 3e-3)  # sets up the stepper and the bound
        if case == "frozen":
            rate = contact_relaxation_rate(sim.radii, 0.5, False)
            cap = 1e-3 / (2 * float(sim.radii.max()))
            sim.prm.dt_c = min(0.8 * 2 / (sim.k_n * rate), cap)
        if case == "auto":
            assert sim.prm.dt_c == pytest.approx(0.8 * 2 * A_S * 1e-5, rel=1e-9)
        steps0 = sim.out.steps
        worst[case] = _run_kernel(sim, start + 0.01, 3e-3)
        if case == "auto":
            assert sim.out.steps - steps0 > 700  # the bound set the step
            assert sim.out.dt == pytest.approx(sim.prm.dt_c, rel=1e-12)
    assert worst["auto"] == pytest.approx(worst["half"], rel=0.1)
    assert worst["auto"] < 0.01 * 2 * A_S  # far below the 2 % bound: no growth
    assert worst["frozen"] > 2 * worst["half"]


# ---------------------------------------------------------------------- the engine's plumbing


def test_the_engine_runs_the_scene_contact_model_in_the_solve_and_the_measurements():
    """lubrication_shift = false and the relaxation-time dashpot reach the kernel's solve
    state, the measurement's solve and the stresslets; a run resumed from a checkpoint (its
    stepper restored without them) continues bit for bit."""
    over = {"particles.lubrication": True, "particles.lubrication_shift": False,
            "particles.contact_relaxation_time": 2e-3, **RELAX}  # fmt: skip
    sim = Simulation(small_scene(**over))
    sim.compress()
    sim.advance_to(0.005, 1e-2)
    lub = sim._lubricated
    assert lub.system.continuous is False and not lub.state.prm.continuous
    assert lub.contact_relaxation_time == 2e-3
    sim.lubrication_forces(1e-2)
    lay = sim.layout
    u_na, v_y = sim.last_lubricated_solve
    args = (sim.pos, sim.radii, sim.pairs, lay.width, lay.n_mobile, lay.top_start, u_na, v_y)
    kw = {"shear": 1.0, "u_top": sim.H}
    got = sim.last_lubricated_stresslets
    want = measure.pair_lubrication_stresslets(
        *args, **kw, continuous=False, contact_lub=contact_squeeze_function(sim.k_n, 2e-3)
    )
    np.testing.assert_array_equal(got, want)
    for other in ({"continuous": True}, {"continuous": False}):
        assert not np.array_equal(got, measure.pair_lubrication_stresslets(*args, **kw, **other))
    # resume: the same steps from a checkpoint as without it
    state = sim.state_dict()
    sim.advance_to(0.012, 1e-2)
    again = Simulation.from_state(sim.scene, state)
    assert again._lubricated.system.continuous is True  # (restored with the defaults ...)
    again.advance_to(0.012, 1e-2)
    assert again._lubricated.system.continuous is False  # (... and given the scene's)
    np.testing.assert_array_equal(again.pos, sim.pos)
    assert again.H == sim.H


# ---------------------------------------------------------------------- the scene keys


def _scene(**over):
    return small_scene(**{"particles.lubrication": True, **over})


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("contact_damping", "lf_dem", 'one of "lubrication", "relaxation_time"'),
        ("contact_damping", "", 'one of "lubrication", "relaxation_time"'),
        ("contact_damping", 1, "a string"),
        ("contact_damping", True, "a string"),
        ("contact_relaxation_time", 0.0, "contact relaxation time > 0"),
        ("contact_relaxation_time", -1e-3, "contact relaxation time > 0"),
        ("contact_relaxation_time", float("inf"), "contact relaxation time > 0"),
        ("contact_relaxation_time", float("nan"), "contact relaxation time > 0"),
        ("contact_relaxation_time", "1e-3", "a number"),
        ("contact_relaxation_time", True, "a number"),
        ("lubrication_shift", "false", "true or false"),
        ("lubrication_shift", 0, "true or false"),
        ("lubrication_shift", 1.0, "true or false"),
    ],
)
def test_bad_contact_model_values_are_one_line_errors_naming_the_key(key, value, expected):
    with pytest.raises(SceneError) as err:
        _scene(**{f"particles.{key}": value})
    assert err.value.key == f"particles.{key}"
    text = str(err.value)
    assert "\n" not in text and f"'particles.{key}'" in text and expected in text


def test_the_contact_model_keys_default_to_todays_model_and_round_trip():
    part = _scene().particles
    assert (part.contact_damping, part.contact_relaxation_time, part.lubrication_shift) == (
        "lubrication",
        1e-3,
        True,
    )
    scene = _scene(**RELAX, **{"particles.contact_relaxation_time": 2,
                               "particles.lubrication_shift": False})  # fmt: skip
    assert scene.particles.contact_relaxation_time == 2.0  # TOML's integer taken as a number
    again = granflow.load_scene(scene.to_dict())
    assert again.particles == scene.particles
    table = scene.to_dict()["particles"]
    assert table["contact_damping"] == "relaxation_time" and table["lubrication_shift"] is False
