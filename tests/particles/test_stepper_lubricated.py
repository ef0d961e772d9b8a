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
    sim.prm[stepper.P_PEXT] = 1.0 / J
    sim.prm[stepper.P_SHEAR] = shear
    sim.prm[stepper.P_DMAX] = sim.part.displacement_limit
    lay = sim.layout
    kernel = stepper.advance if lubricated is None else lubricated.advance
    while sim.out[stepper.O_STRAIN] < goal:
        sim.out[stepper.O_OVERLAP] = 0.0
        kernel(
            sim.pair_forces, sim.spring_rates, sim.pos, sim.radii, sim.c_t, sim.c_r,
            lay.n_mobile, lay.top_start, sim.top_base, sim.wall, sim.pairs, sim.top_pairs,
            sim.xi, sim.na, sim.prm, goal, 200_000, sim.out,
        )  # fmt: skip
        assert np.isfinite(sim.wall[stepper.W_H])
        if sim.out[stepper.O_STATUS] in (stepper.STATUS_REBUILD, stepper.STATUS_OVERLAP):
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
    prm = np.zeros(stepper.PARAM_SIZE)
    prm[[stepper.P_WIDTH, stepper.P_KN, stepper.P_KT, stepper.P_MU]] = (width, 1e3, 5e2, 0.5)
    prm[[stepper.P_PEXT, stepper.P_KAPPA, stepper.P_DMAX]] = (0.5, 2.0, 1e-3)
    prm[[stepper.P_DTC, stepper.P_SHEAR, stepper.P_SKIN]] = (1e-3, 1.0, 0.6)
    prm[[stepper.P_REACH, stepper.P_ABORT]] = (2.0, np.inf)
    pf, sr = forces.make_pair_forces(True)
    results = []
    for lub in (None, LubricatedStepper(1, 1 + n_wall, len(pos))):
        p, wall = pos.copy(), np.zeros(stepper.WALL_STATE_SIZE)
        wall[stepper.W_H] = H
        out = np.zeros(stepper.OUT_SIZE)
        kernel = stepper.advance if lub is None else lub.advance
        kernel(
            pf, sr, p, radii, np.array([6 * math.pi]), np.array([8 * math.pi]), 1, 1 + n_wall,
            xw.copy(), wall, pairs, cells.top_wall_pairs(pairs, 1 + n_wall),
            np.zeros((len(pairs), 2)), np.zeros((len(p), 2)), prm, 0.05, 10**6, out,
        )  # fmt: skip
        results.append((p[0].copy(), wall[stepper.W_H]))
    np.testing.assert_allclose(results[1][0], results[0][0], rtol=1e-12)
    assert results[1][1] == pytest.approx(results[0][1], rel=1e-12)  # falls at P_ext/kappa


def test_lubricated_shear_keeps_overlaps_bounded_and_the_wall_balanced(prepared):
    sim = copy_sim(prepared)
    lay = sim.layout
    lub = LubricatedStepper(lay.n_mobile, lay.top_start, lay.n_total)
    start = sim.strain
    run_kernel(sim, start + 0.02, lub)
    assert sim.out[stepper.O_OVERLAP] < 0.02
    assert np.all(np.isfinite(sim.pos)) and sim.H > 0
    # the wall velocity of the last stage balances load, contacts and lubrication exactly
    assert lub.state[-1][-1] < 1e-8  # L_RESIDUAL of the last solve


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
    sim = Simulation(small_scene(**{"particles.lubrication": True, "engine.skin": 0.8}))
    sim.compress()  # the preparation is drag-only ...
    assert getattr(sim, "_lubricated", None) is None
    sim.out[stepper.O_OVERLAP] = 0.0
    sim.advance_to(0.02, 1e-2)
    assert sim._lubricated.state is not None  # ... the shear is lubricated
    assert np.all(np.isfinite(sim.pos)) and sim.H > 0
    assert sim.out[stepper.O_OVERLAP] < 0.02


def test_a_lubricated_scene_with_a_short_pair_list_is_refused_up_front():
    with pytest.raises(SceneError, match=r"particles.lubrication.*engine.skin"):
        Simulation(small_scene(**{"particles.lubrication": True, "engine.skin": 0.3}))


def test_the_lubricated_kernel_refuses_a_pair_list_shorter_than_the_cutoff(prepared):
    sim = copy_sim(prepared)
    lay = sim.layout
    sim.prm[stepper.P_SKIN] = 0.3
    with pytest.raises(SceneError, match="engine.skin"):
        run_kernel(sim, sim.strain + 1e-3, LubricatedStepper(lay.n_mobile, lay.top_start,
                                                             lay.n_total))  # fmt: skip
