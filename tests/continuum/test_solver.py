"""The continuum solver: steady states, conservation, convergence orders, relaxation, records."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

import granflow
from granflow.continuum.solver import (
    EXTRA_SERIES,
    ContinuumEngine,
    ContinuumSolver,
    initial_state,
)
from granflow.errors import SolverError
from granflow.hooks import SERIES, MemoryHook
from granflow.laws.closures import Closure

CLOSURES = ["darcy-reynolds", "steady-state"]


def run(overrides, scene="dilation"):
    sc = granflow.load_scene(scene, overrides)
    hook = MemoryHook()
    engine = ContinuumEngine(sc)
    engine.run(hook)
    return hook, engine


def final_only(strain):
    """Overrides that record only at strain 0 and at the end (clean fixed-step studies)."""
    return [
        f"protocol.strain={strain!r}",
        f"protocol.first_record={strain!r}",
        f"protocol.record_profiles_at=[0, {strain!r}]",
    ]


def observed_orders(values):
    """Orders ``log2(|Q_h - Q_h/2| / |Q_h/2 - Q_h/4|)`` from results at halved resolutions."""
    d = np.abs(np.diff(np.asarray(values), axis=0))
    return np.log2(d[:-1] / d[1:])


# ----------------------------------------------------------------------------- steady states


@pytest.mark.parametrize("closure", CLOSURES)
def test_constant_J_ext_keeps_the_layer_exactly_in_its_steady_state(closure):
    hook, _ = run(
        [f"closure.law={closure}", "protocol.J_final=1.6e-3", "engine.cells=40"],
    )
    s = hook.series
    sc = granflow.load_scene("dilation")
    assert np.all(np.abs(s["Pp_bottom_over_Pext"] - 1) < 1e-12)
    assert np.all(np.abs(s["Pp_mean_over_Pext"] - 1) < 1e-12)
    assert np.all(np.abs(s["H_over_a"] / 33.0 - 1) < 1e-12)
    assert np.all(np.abs(s["phi_mean"] - sc.phi_initial) < 1e-12)
    for prof in hook.profiles:
        assert np.all(np.abs(prof.phi - sc.phi_initial) < 1e-12)


def test_steady_state_closure_starts_at_the_pressure_ratio_J_f_over_J_i():
    hook, _ = run(["closure.law=steady-state", "engine.cells=40", "protocol.strain=0.01"])
    s = hook.series
    assert s["strain"][0] == 0.0
    assert s["Pp_bottom_over_Pext"][0] == pytest.approx(0.1 / 1.6e-3, rel=1e-12)


# ----------------------------------------------------------------------------- conservation


@pytest.mark.parametrize("closure", CLOSURES)
@pytest.mark.parametrize(
    "protocol",
    [
        ["protocol.J_final=0.1"],
        ["protocol.J_initial=1e-2", "protocol.J_final=1e-4"],
        ["protocol.schedule=[{strain=0, J=0.1}, {strain=0.5, J=1e-3}, {strain=2, J=0.03}]"],
    ],
)
def test_particle_content_is_conserved_and_H_is_the_integrated_wall_velocity(closure, protocol):
    hook, engine = run(
        [f"closure.law={closure}", "engine.cells=60", "protocol.strain=10", *protocol]
    )
    s = hook.series
    Z = engine.grid.Z
    # particle content phi_mean * H is the grid's Z in every record
    assert np.max(np.abs(s["phi_mean"] * s["H_over_a"] / Z - 1)) < 1e-14
    # H = sum v dz follows the BDF formula of the integrated top-wall velocity to round-off
    assert np.max(np.abs(s["H_over_a"] / s["H_wall_over_a"] - 1)) < 1e-12
    # ... and the profiles hold the same content: sum phi dy = Z
    for prof in hook.profiles:
        y = prof.y_over_a
        widths = np.empty_like(y)
        widths[0] = 2 * y[0]
        for i in range(1, y.size):
            widths[i] = 2 * (y[i] - y[i - 1]) - widths[i - 1]
        assert np.sum(prof.phi * widths) == pytest.approx(Z, rel=1e-12)


# ----------------------------------------------------------------------------- convergence


@pytest.mark.parametrize("closure", CLOSURES)
def test_space_discretisation_converges_at_second_order(closure):
    values = []
    for cells in (25, 50, 100, 200):
        hook, _ = run(
            [
                f"closure.law={closure}",
                f"engine.cells={cells}",
                "engine.rtol=1e-10",
                "engine.atol=1e-12",
                *final_only(1.0),
            ]
        )
        s = hook.series
        values.append((s["Pp_bottom_over_Pext"][-1], s["H_over_a"][-1]))
    assert np.all(observed_orders(values) >= 1.9)


@pytest.mark.parametrize(
    ("closure", "cells", "strain", "steps"),
    [
        ("darcy-reynolds", 50, 0.4, (0.02, 0.01, 0.005, 0.0025)),
        # the steady-state step has a fast initial layer: the asymptotic range needs small steps
        ("steady-state", 10, 0.02, (1e-4, 5e-5, 2.5e-5)),
    ],
)
@pytest.mark.parametrize("max_order", [2, 3])  # order 3: the backward-Euler start limits to 2
def test_fixed_strain_steps_converge_at_second_order(closure, cells, strain, steps, max_order):
    values = []
    for h in steps:
        hook, _ = run(
            [
                f"closure.law={closure}",
                f"engine.cells={cells}",
                f"engine.max_order={max_order}",
                f"engine.fixed_step={h!r}",
                *final_only(strain),
            ]
        )
        s = hook.series
        assert s["strain"][-1] == strain
        values.append((s["Pp_bottom_over_Pext"][-1], s["H_over_a"][-1]))
    assert np.all(observed_orders(values) >= 1.9)


def test_adaptive_steps_meet_the_tolerance_against_a_converged_run():
    ref, _ = run(["engine.cells=50", "engine.rtol=1e-9", "engine.atol=1e-11"])
    loose, _ = run(["engine.cells=50", "engine.rtol=1e-4", "engine.atol=1e-6"])
    tight, _ = run(["engine.cells=50", "engine.rtol=1e-6", "engine.atol=1e-8"])

    def err(h):
        return np.max(
            np.abs(h.series["Pp_bottom_over_Pext"] / ref.series["Pp_bottom_over_Pext"] - 1)
        )

    assert err(tight) < 1e-4
    assert err(tight) < 0.2 * err(loose)


def test_third_order_takes_fewer_steps_than_second_order_at_tight_tolerance():
    common = ["engine.cells=50", "protocol.records_per_decade=2"]
    ref, _ = run([*common, "engine.rtol=1e-10", "engine.atol=1e-12"])
    out = {}
    for order in (2, 3):
        hook, eng = run(
            [*common, "engine.rtol=1e-7", "engine.atol=1e-9", f"engine.max_order={order}"]
        )
        e = np.max(
            np.abs(hook.series["Pp_bottom_over_Pext"] / ref.series["Pp_bottom_over_Pext"] - 1)
        )
        out[order] = (e, eng.steps)
    assert out[3][0] < 2 * out[2][0]
    assert out[3][1] < 0.7 * out[2][1]


# ----------------------------------------------------------------------------- relaxation


def test_both_closures_agree_at_large_strain_and_relax_to_the_final_steady_height():
    runs = {
        c: run([f"closure.law={c}", "engine.cells=50", "protocol.strain=1000"])[0].series
        for c in CLOSURES
    }
    sc = granflow.load_scene("dilation")
    H_f = sc.phi_initial * sc.layer.height_over_a / float(sc.rheology.phi_ss(0.1))
    a, b = runs["darcy-reynolds"], runs["steady-state"]
    np.testing.assert_array_equal(a["strain"], b["strain"])
    diff = np.abs(a["H_over_a"] - b["H_over_a"]) / H_f
    gamma0 = sc.closure.gamma0
    late = a["strain"] > 100 * gamma0
    assert np.max(diff[late]) < 0.1 * np.max(diff)  # they differ at strains ~ gamma0 only
    assert diff[-1] < 1e-6
    for s in (a, b):
        assert s["H_over_a"][-1] == pytest.approx(H_f, rel=1e-6)
        assert s["Pp_bottom_over_Pext"][-1] == pytest.approx(1.0, abs=1e-6)


# ----------------------------------------------------------------------------- extremes


EXTREMES = [(1e-6, 1e-2), (1e-2, 1e-6), (1e-4, 1.0), (1.0, 1e-4)]


@pytest.mark.slow
@pytest.mark.parametrize("closure", CLOSURES)
@pytest.mark.parametrize(("J_i", "J_f"), EXTREMES)
def test_extreme_steps_stay_finite_positive_and_converge_in_few_newton_iterations(
    closure, J_i, J_f, full_checks
):
    for cells in (10, 2000) if full_checks else (10, 400):
        hook, engine = run(
            [
                f"closure.law={closure}",
                f"protocol.J_initial={J_i!r}",
                f"protocol.J_final={J_f!r}",
                f"engine.cells={cells}",
                "protocol.strain=1000",
                "protocol.record_profiles_at=[0, 1, 1000]",
            ]
        )
        s = hook.series
        for name in SERIES:
            assert np.all(np.isfinite(s[name])), name
        for prof in hook.profiles:
            assert np.all(prof.Pp_over_Pext > 0) and np.all(np.isfinite(prof.Pp_over_Pext))
        assert engine.newton_iterations <= 4 * (engine.steps + engine.rejected)
        assert engine.rejected <= 0.2 * engine.steps
        sc = engine.scene
        H_i = sc.layer.height_over_a
        H_f = sc.phi_initial * H_i / float(sc.rheology.phi_ss(J_f))
        # the height moves monotonically from H_i towards H_f (dilation up, compaction down)
        dH = np.diff(s["H_over_a"]) * np.sign(H_f - H_i)
        assert np.all(dH >= -1e-6 * H_i)  # to the local error tolerance
        tol = 1e-6 * H_i  # the local error tolerance
        assert min(H_i, H_f) - tol <= s["H_over_a"][-1] <= max(H_i, H_f) + tol


def test_fixed_steps_too_large_for_newton_raise_a_clear_solver_error():
    with pytest.raises(SolverError, match=r"engine\.fixed_step"):
        run(
            [
                "closure.law=steady-state",
                "protocol.J_initial=1e-6",
                "protocol.J_final=1",
                "engine.fixed_step=5",
                "engine.max_newton=2",
                "engine.cells=50",
            ]
        )


@attrs.frozen
class _NoSolution(Closure):
    """A closure whose constraint has no root: ``F = 1 + P`` never vanishes."""

    name = "no-solution"

    def residual(self, phi, phidot, P, rheology):
        return 1.0 + np.asarray(P) + 0.0 * np.asarray(phidot)


def test_a_closure_without_a_consistent_pressure_raises_a_clear_solver_error():
    sc = attrs.evolve(granflow.load_scene("dilation", ["engine.cells=20"]), closure=_NoSolution())
    with pytest.raises(SolverError, match="no consistent initial pressure"):
        initial_state(sc)


# ----------------------------------------------------------------------------- plugins


@attrs.frozen
class _PluginDarcyReynolds(Closure):
    """Darcy–Reynolds with a phi-dependent gamma0, written as a plugin would: residual only."""

    name = "gamma0-phi"
    gamma0: float = 0.48
    slope: float = 0.0

    def residual(self, phi, phidot, P, rheology):
        g = self.gamma0 * (1.0 + self.slope * (np.asarray(phi) - 0.7))
        return g * phidot + phi - rheology.phi_ss_of_P(P)


def test_a_residual_only_plugin_closure_runs_and_matches_the_builtin_it_reproduces():
    base = granflow.load_scene("dilation", ["engine.cells=60", "protocol.strain=20"])
    ref = MemoryHook()
    ContinuumEngine(base).run(ref)
    plug = MemoryHook()
    ContinuumEngine(attrs.evolve(base, closure=_PluginDarcyReynolds())).run(plug)
    np.testing.assert_allclose(plug.series["H_over_a"], ref.series["H_over_a"], rtol=1e-5)
    np.testing.assert_allclose(
        plug.series["Pp_bottom_over_Pext"], ref.series["Pp_bottom_over_Pext"], rtol=1e-4
    )
    # a genuinely phi-dependent gamma0 runs too, and changes the transient
    other = MemoryHook()
    ContinuumEngine(attrs.evolve(base, closure=_PluginDarcyReynolds(slope=5.0))).run(other)
    assert other.series["H_over_a"][-1] == pytest.approx(ref.series["H_over_a"][-1], rel=0.05)
    assert np.max(np.abs(other.series["H_over_a"] - ref.series["H_over_a"])) > 1e-3


# ----------------------------------------------------------------------------- schedules


def test_schedule_with_steps_and_a_ramp_lands_on_every_jump_and_follows_J_ext():
    table = (
        "protocol.schedule=[{strain=0, J=0.1}, {strain=1, J=0.01}, "
        "{strain=3, J=0.05, kind='ramp'}, {strain=5, J=1e-3}]"
    )
    hook, engine = run(
        [
            table,
            "engine.cells=60",
            "protocol.strain=8",
            "protocol.record_profiles_at=[0, 1, 2, 5, 8]",
        ]
    )
    s = hook.series
    sched = engine.schedule
    # in the ramp the engine evaluates the log-linear J_ext by its own coefficients: a few ulp
    np.testing.assert_allclose(s["J_ext"], [sched(t) for t in s["strain"]], rtol=1e-14)
    by_strain = {p.strain: p for p in hook.profiles}
    assert sorted(by_strain) == [0.0, 1.0, 2.0, 5.0, 8.0]
    # at a jump the pressure is re-initialised: the top cell is near the new P_ext at once
    for t in (1.0, 5.0):
        top = by_strain[t].Pp_over_Pext[-1]
        assert 0.5 < top < 2.0, (t, top)
    assert np.max(np.abs(s["H_over_a"] / s["H_wall_over_a"] - 1)) < 1e-12


# ----------------------------------------------------------------------------- records


def test_records_have_the_schema_names_and_land_on_every_requested_strain():
    hook, engine = run(["engine.cells=30", "protocol.strain=5"])
    s = hook.series
    assert set(s) == set(SERIES) | set(EXTRA_SERIES)
    assert hook.info.extra_series == EXTRA_SERIES
    assert hook.info.profile_length == 30
    proto = engine.scene.protocol
    np.testing.assert_array_equal(s["strain"], proto.record_strains())
    assert [p.strain for p in hook.profiles] == list(proto.record_profiles_at)
    assert all(p.phi.shape == (30,) for p in hook.profiles)
    # the vectorised record rows equal the single-state observables of the same state
    v, q = engine.initial()
    single = engine.observables(0.0, v, q, engine.schedule(0.0))
    for name in SERIES:
        assert s[name][0] == pytest.approx(single[name], rel=1e-13), name


def test_solver_class_runs_through_its_hooks_and_never_calls_finish():
    hook = MemoryHook()
    ContinuumSolver().run(
        granflow.load_scene("dilation", ["engine.cells=20", "protocol.strain=1"]), [hook]
    )
    assert hook.status is None
    assert hook.series["strain"][-1] == 1.0


def test_bottom_pressure_uses_the_second_order_extrapolation_to_the_wall():
    sc = granflow.load_scene("dilation", ["protocol.J_initial=1e-2", "protocol.J_final=1e-4"])
    y, _, P = initial_state(sc, cells=50)
    hook, _ = run(
        [
            "protocol.J_initial=1e-2",
            "protocol.J_final=1e-4",
            "engine.cells=50",
            "protocol.strain=1e-3",
        ]
    )
    assert hook.series["Pp_bottom_over_Pext"][0] == pytest.approx(
        (9 * P[0] - P[1]) / 8 * 1e-4, rel=1e-14
    )
    assert math.isclose(y[0], 0.5 * 33.0 / 50, rel_tol=1e-12)


# ----------------------------------------------------------------------------- compiled laws


@pytest.mark.parametrize("closure", CLOSURES)
@pytest.mark.parametrize("max_order", [1, 2, 3, 5])
def test_compiled_kernels_reproduce_the_python_fallback_of_the_laws(closure, max_order):
    schedule = (
        "protocol.schedule=[{strain=0, J=0.1}, {strain=1, J=0.01}, "
        "{strain=2, J=0.05, kind='ramp'}, {strain=3, J=2e-3}]"
    )
    common = [f"closure.law={closure}", "engine.cells=40", "protocol.strain=6", schedule]
    fast, eng_fast = run([*common, "engine.jit=true", f"engine.max_order={max_order}"])
    slow, eng_slow = run([*common, "engine.jit=false", f"engine.max_order={max_order}"])
    assert all(eng_fast.compiled_laws().values())
    assert eng_slow.compiled_laws() == {"rheology": False, "closure": False, "drag": True}
    assert eng_fast.steps == eng_slow.steps
    for name in SERIES:
        np.testing.assert_allclose(fast.series[name], slow.series[name], rtol=1e-10, err_msg=name)


def test_quick_runs_cap_the_grid_for_demos_and_tests():
    hook = MemoryHook()
    scene = granflow.load_scene("dilation", ["engine.cells=400", "protocol.strain=1"])
    ContinuumSolver().run(scene, [hook], quick=True)
    assert hook.info.profile_length == 50
    assert all(p.phi.shape == (50,) for p in hook.profiles)


@pytest.mark.parametrize(
    ("override", "key"),
    [("engine.max_order=6", "engine.max_order"), ("engine.jit=1", "engine.jit")],
)
def test_bad_engine_options_name_the_key(override, key):
    with pytest.raises(granflow.SceneError, match=key.replace(".", r"\.")):
        granflow.load_scene("dilation", [override])


# ----------------------------------------------------------------------------- order selection


@pytest.mark.parametrize("dense", ["true", "false"])
def test_order_selection_climbs_to_high_order_on_smooth_relaxation_and_restarts_after_a_jump(
    dense,
):
    schedule = "protocol.schedule=[{strain=0, J=0.1}, {strain=20, J=0.01}]"
    hook, _ = run(
        ["engine.cells=50", schedule, "protocol.strain=40", f"engine.dense_output={dense}"]
    )
    s = hook.series
    strain, order = np.asarray(s["strain"]), np.asarray(s["bdf_order"])
    smooth = (strain > 2) & (strain <= 20)  # the relaxing layer: smooth, slowly varying
    assert np.all(order[smooth] >= 4)
    just_after = (strain > 20) & (strain < 20.001)  # the jump: a new boundary layer
    assert just_after.sum() >= 5 and np.all(order[just_after] <= 2)
    assert np.any(order[(strain > 20) & (strain < 21)] >= 4)  # and climbs back
    assert np.median(order[(strain > 25) & (strain <= 40)]) >= 4


@pytest.mark.parametrize("closure", CLOSURES)
@pytest.mark.parametrize(("dense", "factor"), [("false", 5), ("true", 30)])
def test_fifth_order_errors_stay_proportional_to_the_tolerance(closure, dense, factor):
    """Landing on every record bounds the steps (errors within 5 rtol); with dense output the
    steps follow the error control alone and the records carry the integrator's global error,
    up to ~20 rtol in P for Darcy-Reynolds (P is steep in phi near phi_c)."""
    common = [f"closure.law={closure}", "engine.cells=50"]
    # an independent reference: tight tolerance at a fixed-ramp low order, landing on records
    ref, _ = run(
        [*common, "engine.rtol=1e-10", "engine.atol=1e-12", "engine.max_order=3",
         "engine.dense_output=false"]
    )  # fmt: skip
    for rtol in (1e-4, 1e-5, 1e-6, 1e-7):
        hook, _ = run(
            [*common, f"engine.rtol={rtol!r}", f"engine.atol={rtol * 1e-2!r}", "engine.max_order=5",
             f"engine.dense_output={dense}"]
        )  # fmt: skip
        for name in ("Pp_bottom_over_Pext", "H_over_a"):
            err = np.max(np.abs(hook.series[name] / ref.series[name] - 1))
            assert err < factor * rtol, (name, rtol, err)


@pytest.mark.parametrize(
    "laws",
    [
        ["closure.law=darcy-reynolds-phi", "closure.alpha=2"],
        ["drag.law=hindered", "drag.n=3"],
    ],
    ids=["gamma0-phi-closure", "hindered-drag"],
)
def test_plugin_laws_with_kernels_run_compiled_and_match_their_python_fallback(laws):
    pytest.importorskip("granflow_gamma0_phi")
    pytest.importorskip("granflow_hindered_drag")
    common = [*laws, "engine.cells=40", "protocol.strain=2"]
    fast, eng_fast = run([*common, "engine.jit=true"])
    slow, eng_slow = run([*common, "engine.jit=false"])
    assert all(eng_fast.compiled_laws().values())
    assert not eng_slow.compiled_laws()["closure"]
    assert eng_fast.steps == eng_slow.steps
    for name in SERIES:
        np.testing.assert_allclose(fast.series[name], slow.series[name], rtol=1e-10, err_msg=name)
