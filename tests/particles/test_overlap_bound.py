"""The "auto" stiffness holds the largest overlap under the 2 % bound (issue 3): at steady
J = 1e-4 (the stiffest springs), through a 1e-4 -> 1e-1 dilation step and through a 1000-fold
compaction step onto the dilute layer of J = 1 (phi ~ 0.15: the top wall falls through the
layer and the load on its first contacts grows 1000-fold while the springs are still soft).

The overlap is the largest ``overlap / pair mean diameter`` over every Heun stage of the
pre-shear and the run (``Simulation.control.tune.record_max``, the ``max_overlap`` series), the
preparation by disk growth (fixed stiffness, no shear) excepted.
"""

from __future__ import annotations

import pytest

from granflow.particles.solver import PHASE_RUN, Simulation

from .conftest import small_scene

BOUND = 0.02

#: case: (J_initial, J_final, run strain reduced / full); the pre-shear at J_initial is
#: PRESHEAR reduced / full (the cost per strain grows ~ 1/J; the compaction step costs
#: 0.1 s per seed, so it runs over SEEDS_COMPACTION)
CASES = {
    "steady J=1e-4": (1e-4, 1e-4, (0.1, 0.5)),
    "dilation 1e-4 to 1e-1": (1e-4, 1e-1, (0.3, 2.0)),
    "compaction 1 to 1e-3": (1.0, 1e-3, (0.3, 1.0)),
}
PRESHEAR = {1e-4: (0.1, 0.5), 1.0: (0.3, 1.0)}
SEEDS = ((1,), (1, 2))
SEEDS_COMPACTION = (range(1, 9), range(1, 17))
#: measured (drag-only, N = 80, seeds 1-8): before the stiffness was raised at once on a rise
#: of P_ext, the first 0.3 strain after the 1000-fold step reached 1.96-2.17 % in 7 of 8
#: seeds (the springs kept the stiffness of J = 1 while the loaded wall fell onto the first
#: disks, and each x4 retune overshot the abort threshold by a step of wall travel).


def presheared(J_i: float, pre: float, seed: int) -> tuple[dict, float]:
    """Checkpoint of a layer pre-sheared at ``J_i`` for ``pre`` and its largest overlap."""
    sc = small_scene(**{"protocol.J_initial": J_i, "particles.preshear_strain": pre,
                        "particles.seed": seed})  # fmt: skip
    sim = Simulation(sc)
    sim.compress()
    sim.control.tune.record_max = 0.0
    sim.advance_to(pre, J_i)
    sim.check_inside()
    ov = sim.measure(J_i)["max_overlap"]
    sim.start_phase(PHASE_RUN)
    return sim.state_dict(), ov


@pytest.fixture(scope="module")
def preshear_cache():
    """Pre-sheared layers by ``(J_i, pre, seed)`` (the J = 1e-4 cases share theirs)."""
    return {}


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    list(CASES),
)
def test_auto_stiffness_keeps_the_overlap_under_two_percent_of_the_diameter(
    case, full_checks, preshear_cache
):
    J_i, J_f, runs = CASES[case]
    form = 1 if full_checks else 0
    pre, run = PRESHEAR[J_i][form], runs[form]
    seeds = (SEEDS_COMPACTION if case.startswith("compaction") else SEEDS)[form]
    worst_pre, worst_run = [], []
    for seed in seeds:
        key = (J_i, pre, seed)
        if key not in preshear_cache:
            preshear_cache[key] = presheared(J_i, pre, seed)
        state, ov_pre = preshear_cache[key]
        sc = small_scene(**{"protocol.J_initial": J_i, "particles.preshear_strain": pre,
                            "particles.seed": seed})  # fmt: skip
        sim = Simulation.from_state(sc, state)
        sim.advance_to(run, J_f)
        sim.check_inside()
        worst_pre.append(ov_pre)
        worst_run.append(sim.measure(J_f)["max_overlap"])
    assert max(worst_pre) < BOUND
    assert max(worst_run) < BOUND, [round(w, 5) for w in worst_run]


@pytest.mark.slow
@pytest.mark.parametrize("J", [1.6e-3, 1e-4], ids=["explicit springs", "implicit springs"])
def test_the_bound_holds_over_a_lubricated_preshear_from_the_grown_layer(J, full_checks):
    # the growth preparation leaves overlaps up to 3-3.5 % (frictionless, fixed stiffness);
    # the lubricated pre-shear starts from them (its dashpots slow their relaxation) and must
    # stay under the bound; at J = 1e-4 the stiff springs run implicitly ("auto")
    seeds = (1, 2, 3, 4) if full_checks else (1,)
    pre = 0.3 if J > 1e-3 else 0.1
    for seed in seeds:
        sc = small_scene(**{"particles.lubrication": True, "protocol.J_initial": J,
                            "particles.preshear_strain": pre, "particles.seed": seed})  # fmt: skip
        sim = Simulation(sc)
        sim.compress()
        sim.control.tune.record_max = 0.0
        sim.advance_to(pre, J)
        assert sim.control.implicit_springs is (J < 1e-3)
        assert sim.control.tune.record_max < BOUND, (seed, sim.control.tune.record_max)
