"""Lubricated Heun steps (the twin of the drag-only kernel) on the engine's own state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granflow.errors import SceneError, SolverError
from granflow.particles import cells, forces, stepper
from granflow.particles.solver import Simulation
from granflow.particles.stepper_lubricated import LubricatedStepper

from .conftest import small_scene


def run_kernel(sim, goal, lubricated: LubricatedStepper | None, J=1e-2, shear=1.0):
    """``Simulation.advance_to`` with either kernel (the call site the engine would switch)."""
    sim.prm.P_ext = 1.0 / J
    sim.prm.shear = shear
    sim.prm.dmax = sim.part.displacement_limit
    kernel = stepper.advance if lubricated is None else lubricated.advance
    while sim.out.strain < goal:
        sim.call_kernel(kernel, goal)
        assert np.isfinite(sim.wall.H)
        if sim.out.status in (stepper.STATUS_REBUILD, stepper.STATUS_OVERLAP):
            sim.rebuild()


@pytest.fixture(scope="module")
def prepared():
    """A compressed, briefly sheared small layer (drag only), with a lubrication-wide list."""
    sim = Simulation(small_scene(**{"engine.skin": 0.8}))
    sim.compress()
    sim.advance_to(0.2, 1e-2)
    sim.rebuild()
    assert sim.cutoff + sim.opts.skin >= LubricatedStepper.required_reach(sim.radii)
    return sim


def copy_sim(sim):
    return Simulation.from_state(sim.scene, sim.state_dict())


def test_lubricated_kernel_without_lubricated_pairs_follows_the_drag_only_kernel():
    # one disk far from two walls (no pair within the lubrication range): same trajectory
    n_wall, width, H = 10, 20.0, 10.0
    pos = np.zeros((1 + 2 * n_wall, 2))
    pos[0] = (7.0, 5.0)
    xw = np.arange(n_wall) * 2.0 + 1.0
    pos[1 : 1 + n_wall, 0] = xw
    pos[1 + n_wall :, 0] = xw
    pos[1 + n_wall :, 1] = H
    radii = np.ones(len(pos))
    pairs = cells.neighbour_pairs(pos, 1, width, 2.4)
    prm = stepper.record(
        stepper.PARAM_DTYPE, width=width, k_n=1e3, k_t=5e2, mu=0.5, P_ext=0.5, kappa=2.0,
        dmax=1e-3, dt_c=1e-3, shear=1.0, skin=0.6, reach=2.0, abort=np.inf,
    )  # fmt: skip
    pf, sr = forces.make_pair_forces(True)
    results = []
    for lub in (None, LubricatedStepper(1, 1 + n_wall, len(pos))):
        p, wall = pos.copy(), stepper.record(stepper.WALL_DTYPE, H=H)
        out = stepper.record(stepper.OUT_DTYPE)
        kernel = stepper.advance if lub is None else lub.advance
        layer = stepper.Layer(
            p, radii, np.array([6 * math.pi]), np.array([8 * math.pi]), 1, 1 + n_wall, xw.copy(),
            pairs, cells.top_wall_pairs(pairs, 1 + n_wall), np.zeros((len(pairs), 2)),
            np.zeros((len(p), 2)),
        )  # fmt: skip
        kernel(pf, sr, layer, wall, prm, 0.05, 10**6, out)
        results.append((p[0].copy(), wall.H))
    np.testing.assert_allclose(results[1][0], results[0][0], rtol=1e-12)
    assert results[1][1] == pytest.approx(results[0][1], rel=1e-12)  # falls at P_ext/kappa


def test_lubricated_shear_keeps_overlaps_bounded_and_the_wall_balanced(prepared):
    sim = copy_sim(prepared)
    lay = sim.layout
    lub = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total)
    start = sim.strain
    run_kernel(sim, start + 0.02, lub)
    assert sim.out.overlap < 0.02
    assert np.all(np.isfinite(sim.pos)) and sim.H > 0
    # the wall velocity of the last stage balances load, contacts and lubrication to the
    # solve's tolerance (the relative residual of the last solve: CG, or a direct one)
    prm = lub.state.prm
    assert prm.residual <= max(prm.reuse_tol, prm.check_tol)


def test_lubrication_slows_the_compaction_of_a_loaded_layer(prepared):
    # no shear, the load doubled: the squeeze films resist the expulsion of fluid
    heights = []
    for lub in (None, "lub"):
        sim = copy_sim(prepared)
        lay = sim.layout
        stepper_ = None if lub is None else LubricatedStepper(lay.n_mobile, lay.top_start,
                                                              lay.n_total)  # fmt: skip
        H0 = sim.H
        run_kernel(sim, sim.strain + 0.05, stepper_, J=0.5e-2, shear=0.0)
        heights.append(H0 - sim.H)
    drag_only, lubricated = heights
    assert drag_only > 0 and lubricated > 0
    assert lubricated < 0.9 * drag_only  # more resistance: a smaller wall mobility


def test_a_failed_lubricated_solve_raises_a_clear_error(prepared):
    sim = copy_sim(prepared)
    lay = sim.layout
    lub = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total)
    sim.c_t = sim.c_t.copy()
    sim.c_t[3] = -1e6  # an impossible drag: the matrix is not positive definite
    with pytest.raises(SolverError, match="lubricated velocity solve failed"):
        run_kernel(sim, sim.strain + 1e-3, lub)


def test_a_lubricated_scene_runs_through_the_engine_with_its_wall_and_overlap_bound():
    sim = Simulation(small_scene(**{"particles.lubrication": True}))
    sim.compress()  # the preparation is drag-only ...
    assert getattr(sim, "_lubricated", None) is None
    sim.out.overlap = 0.0
    sim.advance_to(0.02, 1e-2)
    assert sim._lubricated.state is not None  # ... the shear is lubricated
    assert np.all(np.isfinite(sim.pos)) and sim.H > 0
    assert sim.out.overlap < 0.02


def test_a_lubricated_scene_with_a_short_pair_list_is_refused_up_front():
    with pytest.raises(SceneError, match=r"engine.skin.*particles.lubrication") as err:
        Simulation(small_scene(**{"particles.lubrication": True, "engine.skin": 0.6}))
    assert err.value.key == "engine.skin"


def test_the_auto_skin_lists_every_pair_within_the_lubrication_cutoff():
    # "auto": 0.4 beyond the contacts with drag only, 0.4 beyond the lubrication reach with it
    from granflow.particles.lubrication import GAP_CUTOFF

    dry = Simulation(small_scene())
    wet = Simulation(small_scene(**{"particles.lubrication": True}))
    a_max = float(wet.radii.max())
    assert dry.opts.skin == 0.4
    assert wet.opts.skin == pytest.approx(GAP_CUTOFF * a_max + 0.4, rel=1e-12)
    wet.compress()
    wet.advance_to(0.2, 1e-2)  # rebuilds on the lubrication reach: no lubricated pair missing
    lay = wet.layout
    full = cells.neighbour_pairs(wet.pos, lay.n_mobile, lay.width,
                                 LubricatedStepper.required_reach(wet.radii))  # fmt: skip
    listed = {tuple(p) for p in np.sort(wet.pairs, axis=1)}
    for i, j in np.sort(full, axis=1):
        rx = wet.pos[j, 0] - wet.pos[i, 0]
        rx -= lay.width * np.rint(rx / lay.width)
        gap = 2 * math.hypot(rx, wet.pos[j, 1] - wet.pos[i, 1]) / (wet.radii[i] + wet.radii[j])
        assert (i, j) in listed or gap - 2 >= GAP_CUTOFF


def test_the_lubricated_kernel_refuses_a_pair_list_shorter_than_the_cutoff(prepared):
    sim = copy_sim(prepared)
    lay = sim.layout
    sim.prm.skin = 0.3
    with pytest.raises(SceneError, match="engine.skin"):
        run_kernel(sim, sim.strain + 1e-3, LubricatedStepper(lay.n_mobile, lay.top_start,
                                                             lay.n_total))  # fmt: skip


# ---------------------------------------------------------------------- the time step (issue 4)


def _contact_matrices(sim, with_tangential=True, **gap):
    """``(K, R)``: the linearised spring matrix of the present contacts (normal ``k_n``,
    tangential ``k_t`` on sticking contacts) and the lubricated resistance matrix, on the
    unknowns of the lubricated solve (``3 N`` non-affine velocities + the wall's ``v_y``);
    ``gap``: the gap-function options of :class:`LubricatedSystem` (``continuous``,
    ``contact_lub``)."""
    from granflow.particles.resistance import LubricatedSystem

    lay, radii, pos = sim.layout, sim.radii, sim.pos
    nm = lay.n_mobile
    n = 3 * nm + 1
    K = np.zeros((n, n))
    for p, (i, j) in enumerate(sim.pairs):
        rx = pos[j, 0] - pos[i, 0]
        rx -= lay.width * np.rint(rx / lay.width)
        ry = pos[j, 1] - pos[i, 1]
        d = math.hypot(rx, ry)
        if d >= radii[i] + radii[j]:
            continue
        nv = np.array([rx, ry]) / d
        tv = np.array([-nv[1], nv[0]])
        bn, bt = np.zeros(n), np.zeros(n)
        for k, sgn in ((i, -1.0), (j, 1.0)):
            if k < nm:
                bn[3 * k : 3 * k + 2] += sgn * nv
                bt[3 * k : 3 * k + 2] += sgn * tv
                bt[3 * k + 2] -= radii[k]
            elif k >= lay.top_start:
                bn[-1] += sgn * nv[1]
                bt[-1] += sgn * tv[1]
        K += sim.k_n * np.outer(bn, bn)
        fn = sim.k_n * (radii[i] + radii[j] - d)
        sticking = np.hypot(*sim.xi[p]) * sim.prm.k_t < 0.999 * sim.part.friction * fn
        if with_tangential and sticking:
            K += sim.prm.k_t * np.outer(bt, bt)
    system = LubricatedSystem(nm, lay.top_start, lay.n_total, **gap)
    system.assemble(
        pos, radii, sim.pairs, lay.width, drag_t=sim.c_t[:nm], drag_r=sim.c_r[:nm],
        kappa_lx=sim.kappa * lay.width,
    )  # fmt: skip
    return K, system.matrix().toarray()


@pytest.fixture(scope="module")
def lubricated_sheared():
    """A small layer sheared with lubrication for 0.3 strain at J = 1e-2 (auto stiffness)."""
    sim = Simulation(small_scene(**{"particles.lubrication": True}))
    sim.compress()
    sim.advance_to(0.3, 1e-2)
    return sim


def test_a_frictionless_contact_relaxes_on_its_squeeze_dashpot():
    # normal spring against the frozen-gap squeeze resistance X_0 of the pair: rate k_n / X_0
    from granflow.particles.lubrication import contact_dashpot
    from granflow.particles.stepper_lubricated import contact_relaxation_rate

    a_s, a_l = 2 / 2.4, 1.4 * 2 / 2.4
    rate = contact_relaxation_rate([a_s, a_l], friction=False)
    assert rate == pytest.approx(1.0 / float(contact_dashpot(a_s, a_s)), rel=1e-9)
    # with friction the tangential spring against the ln(1/delta) resistances is faster
    assert contact_relaxation_rate([a_s, a_l]) > 50 * rate


def test_the_contact_rate_bounds_the_stiffest_mode_of_a_lubricated_packing(lubricated_sheared):
    # every linearised contact mode relaxes at most at k_n max mu_c (Rayleigh quotients of the
    # pair blocks), and that bound is close to the stiffest mode (it sets the step usefully)
    import scipy.linalg as sla

    from granflow.particles.stepper_lubricated import contact_relaxation_rate

    sim = lubricated_sheared
    bound = sim.k_n * contact_relaxation_rate(sim.radii, 0.5, True)
    K, R = _contact_matrices(sim)
    lam = sla.eigh(K, R, eigvals_only=True)[-1]
    assert 0.3 * bound < lam <= bound * (1 + 1e-9)
    # against the Stokes drag alone the same springs relax > 10 times faster
    D = np.diag(np.diag(R) * 0 + 1.0)
    lay = sim.layout
    D[np.arange(0, 3 * lay.n_mobile, 3), np.arange(0, 3 * lay.n_mobile, 3)] = sim.c_t
    D[np.arange(1, 3 * lay.n_mobile, 3), np.arange(1, 3 * lay.n_mobile, 3)] = sim.c_t
    D[np.arange(2, 3 * lay.n_mobile, 3), np.arange(2, 3 * lay.n_mobile, 3)] = sim.c_r
    D[-1, -1] = sim.kappa * lay.width
    assert sla.eigh(K, D, eigvals_only=True)[-1] > 10 * lam


def test_the_lubricated_step_bound_is_the_dashpot_slowed_contact_time(lubricated_sheared):
    from granflow.particles.stepper_lubricated import contact_relaxation_rate

    sim = copy_sim(lubricated_sheared)
    sim.control.set_stiffness(2e5)  # stiff enough that the drag-only contact time would bind
    f = sim.opts.contact_fraction(True)
    rate = contact_relaxation_rate(sim.radii, 0.5, True)
    assert sim.prm.dt_c == pytest.approx(f * 2.0 / (sim.k_n * rate), rel=1e-12)
    drag_only = sim.opts.contact_fraction(False) * sim.c_t.min() / sim.k_n
    assert sim.prm.dt_c > 4 * drag_only
    # at this state the steps actually taken are longer than the drag-only bound allows
    steps0, strain0 = sim.out.steps, sim.strain
    sim.advance_to(sim.strain + 0.01, 1e-2)
    mean_dt = (sim.strain - strain0) / (sim.out.steps - steps0)
    assert mean_dt > 2 * drag_only


def test_the_preparation_keeps_the_drag_only_step_bound():
    # the growth of the disks is drag-only (the lubricated kernel is not used there)
    sim = Simulation(small_scene(**{"particles.lubrication": True}))
    assert sim.prm.dt_c == pytest.approx(
        sim.opts.contact_fraction(False) * sim.c_t.min() / sim.k_n, rel=1e-15
    )


def test_dashpot_delayed_overlaps_do_not_drive_the_auto_stiffness_up():
    # the first strain of a lubricated pre-shear: overlaps build up on the dashpot time; the
    # auto stiffness must end near the drag-only one (it ran away to 10x before the fix)
    ks = {}
    for lub in (False, True):
        sim = Simulation(small_scene(**{"particles.lubrication": lub}))
        sim.compress()
        top = 0.0
        for g in np.arange(0.1, 1.0001, 0.1):
            sim.advance_to(g, 1e-2)
            top = max(top, sim.k_n)
        ks[lub] = (top, sim.k_n)
    assert ks[True][0] < 1.5 * ks[False][0]
    assert ks[True][1] < 3.0 * ks[False][1]


def test_a_lubricated_compaction_step_keeps_overlaps_under_the_bound(lubricated_sheared):
    # J 1e-2 -> 1e-3: the load grows tenfold; the auto stiffness follows within the 2 % bound
    sim = copy_sim(lubricated_sheared)
    sim.control.tune.record_max = 0.0
    k0 = sim.k_n
    sim.advance_to(sim.strain + 0.3, 1e-3)
    assert sim.k_n > 3 * k0
    # within the bound up to the last step before a kernel call stops (0.05 % of it here;
    # the overlaps grew to 1 % past it before the retune knew the dashpot delay)
    assert sim.control.tune.record_max <= 1.005 * sim.control.bound


def test_halving_the_lubricated_step_leaves_the_trajectory_unchanged(lubricated_sheared):
    # second-order steps well inside the stability bound: the layer height and the disks'
    # positions after 0.05 strain move by far less than the step-size-independent motion
    import attrs

    ends = []
    for scale in (1.0, 0.5):
        sim = copy_sim(lubricated_sheared)
        frac = sim.opts.contact_fraction(True) * scale
        sim.opts = attrs.evolve(sim.opts, contact_time_fraction=frac, springs="explicit")
        # the contact bound sets the step (not the displacement limit)
        sim.control.set_stiffness(5e5)
        sim.control.contact_time()
        H0 = sim.H
        steps0 = sim.out.steps
        sim.advance_to(sim.strain + 0.05, 1e-2)
        ends.append((sim.H, sim.pos[: sim.layout.n_mobile].copy(), sim.out.steps - steps0))
    (H1, p1, n1), (H2, p2, n2) = ends
    assert n2 > 1.5 * n1  # the step was halved where the contact bound set it
    assert abs(H1 - H2) < 1e-3 * abs(H1 - H0) + 1e-6
    d = p1 - p2
    d[:, 0] -= lubricated_sheared.layout.width * np.rint(d[:, 0] / lubricated_sheared.layout.width)
    assert np.abs(d).max() < 1e-4  # a (the disks move ~0.05 a affinely meanwhile)
