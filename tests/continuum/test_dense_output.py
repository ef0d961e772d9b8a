"""Dense output (``engine.dense_output = true``): the records are filled from the BDF
polynomial of the step that crosses them, with the pressure solved from the constraint at the
interpolated state, and do not bound the steps; the steps still land on every jump, kink of
``J_ext`` and the final strain."""

from __future__ import annotations

import numpy as np
import pytest

import granflow
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook

SCHEDULE = (
    "protocol.schedule=[{strain=0, J=0.1}, {strain=1, J=0.01}, "
    "{strain=2, J=0.05, kind='ramp'}, {strain=3, J=2e-3}]"
)
QUANTITIES = ("H_over_a", "Pp_bottom_over_Pext", "Pp_mean_over_Pext", "tau_mean_over_Pext")


def run(overrides, scene="dilation", budget=None):
    """A run with dense output unless ``overrides`` say otherwise."""
    engine = ContinuumEngine(granflow.load_scene(scene, ["engine.dense_output=true", *overrides]))
    engine.step_budget = budget
    hook = MemoryHook()
    engine.run(hook)
    return hook, engine


def shared(a, b):
    """Indices into ``a`` and ``b`` of the strains both series recorded."""
    sa, sb = np.asarray(a["strain"]), np.asarray(b["strain"])
    common = np.intersect1d(sa, sb)
    return np.searchsorted(sa, common), np.searchsorted(sb, common)


@pytest.mark.parametrize(
    ("scene", "closure"),
    [
        ("dilation", "darcy-reynolds"),
        ("dilation", "steady-state"),
        ("compaction", "darcy-reynolds"),
        ("jammed", "darcy-reynolds"),
    ],
)
def test_dense_records_agree_with_records_landed_on_to_the_tolerance(scene, closure):
    common = [f"closure.law={closure}", "engine.cells=50", "engine.rtol=1e-7", "engine.atol=1e-9"]
    dense, eng_d = run([*common, "engine.dense_output=true"], scene)
    landed, eng_l = run([*common, "engine.dense_output=false"], scene)
    assert np.array_equal(dense.series["strain"], landed.series["strain"])
    assert eng_d.steps < eng_l.steps  # the records no longer bound the steps
    for name in QUANTITIES:
        np.testing.assert_allclose(
            dense.series[name], landed.series[name], rtol=300 * 1e-7, err_msg=name
        )
    assert [p.strain for p in dense.profiles] == [p.strain for p in landed.profiles]
    for a, b in zip(dense.profiles, landed.profiles, strict=True):
        np.testing.assert_allclose(a.phi, b.phi, rtol=1e-6)
        np.testing.assert_allclose(a.Pp_over_Pext, b.Pp_over_Pext, rtol=300 * 1e-7)


def test_the_records_do_not_change_the_steps_and_many_fit_inside_one_step():
    common = ["engine.cells=40", "protocol.strain=5"]
    few, eng_few = run([*common, "protocol.records_per_decade=1"])
    many, eng_many = run([*common, "protocol.records_per_decade=500"])
    assert eng_many.steps == eng_few.steps and eng_many.rejected == eng_few.rejected
    # many records inside one step: the accepted-step counter repeats
    steps = np.asarray(many.series["steps"])
    _, counts = np.unique(steps, return_counts=True)
    assert counts.max() > 50
    # the values at the strains both record are the same (the same polynomial)
    i, j = shared(few.series, many.series)
    assert i.size >= 5
    for name in QUANTITIES:
        assert np.array_equal(np.asarray(few.series[name])[i], np.asarray(many.series[name])[j])
    # the strain is increasing and the dilating layer rises smoothly between the steps
    s = np.asarray(many.series["strain"])
    assert np.all(np.diff(s) > 0)
    H = np.asarray(many.series["H_over_a"])
    assert np.all(np.diff(H) >= -1e-6 * H[0])


def test_a_record_on_a_step_boundary_is_the_step_state():
    """The first step goes from strain 0 to ``first_step``: a profile there is that step's
    state, the same bits as when the step lands on it."""
    common = ["engine.cells=30", "protocol.strain=1", "protocol.record_profiles_at=[1e-6, 1]"]
    dense, _ = run([*common, "engine.dense_output=true"])
    landed, _ = run([*common, "engine.dense_output=false"])
    a = next(p for p in dense.profiles if p.strain == 1e-6)
    b = next(p for p in landed.profiles if p.strain == 1e-6)
    assert np.array_equal(a.phi, b.phi) and np.array_equal(a.Pp_over_Pext, b.Pp_over_Pext)


@pytest.mark.parametrize("closure", ["darcy-reynolds", "steady-state"])
def test_interpolated_records_conserve_the_particles(closure):
    """At every record, interpolated or not, ``H = sum v dz`` equals the integrated top-wall
    position (the particle content of the layer is ``Z``) to round-off."""
    hook, _ = run([f"closure.law={closure}", "engine.cells=40", SCHEDULE, "protocol.strain=6"])
    s = hook.series
    np.testing.assert_allclose(s["H_over_a"], s["H_wall_over_a"], rtol=1e-12)
    Z = s["phi_mean"][0] * s["H_over_a"][0]
    np.testing.assert_allclose(np.asarray(s["phi_mean"]) * s["H_over_a"], Z, rtol=1e-13)


def test_the_steps_land_on_every_jump_kink_and_the_final_strain():
    hook, _ = run(["engine.cells=30", SCHEDULE, "protocol.strain=6"])
    s = hook.series
    strain = np.asarray(s["strain"])
    for edge in (1.0, 2.0, 3.0, 6.0):
        assert edge in strain.tolist()
    # J_ext after each jump is recorded at the jump
    J = dict(zip(strain.tolist(), np.asarray(s["J_ext"]).tolist(), strict=True))
    assert J[1.0] == pytest.approx(0.01) and J[3.0] == pytest.approx(2e-3)
    assert np.all(np.diff(strain) > 0)


@pytest.mark.parametrize("dense", ["true", "false"])
def test_a_run_resumed_after_every_budget_gives_the_same_records(dense):
    """A call of the step loop that spends its budget returns the whole state, dense-output
    records included; the resumed run gives the same records bit for bit."""
    common = ["engine.cells=30", "protocol.strain=6", SCHEDULE, f"engine.dense_output={dense}"]
    ref, eng_ref = run(common)
    for budget in (1, 3, 50):
        hook, engine = run(common, budget=budget)
        assert engine.steps == eng_ref.steps
        for name, values in ref.series.items():
            if name != "solver_seconds":
                assert np.array_equal(hook.series[name], values), (budget, name)
        for a, b in zip(hook.profiles, ref.profiles, strict=True):
            assert np.array_equal(a.phi, b.phi) and np.array_equal(a.Pp_over_Pext, b.Pp_over_Pext)


def test_dense_output_is_an_engine_option():
    scene = granflow.load_scene("dilation", ["engine.dense_output=false"])
    assert scene.engine.options.dense_output is False
    assert granflow.load_scene("dilation").engine.options.dense_output is False
    dense = granflow.load_scene("dilation", ["engine.dense_output=true"])
    assert dense.engine.options.dense_output is True
    with pytest.raises(granflow.SceneError, match="dense_output"):
        granflow.load_scene("dilation", ["engine.dense_output=1"])


@pytest.mark.parametrize("closure", ["darcy-reynolds", "steady-state"])
def test_the_pressure_at_an_interpolated_record_solves_the_constraint(closure):
    """At a profile inside a step the pressure satisfies the closure's constraint at the
    interpolated ``phi`` (to the Newton round-off), as at a step; the interpolated pressure
    alone satisfies it only to the interpolation error, and both agree to the tolerance."""
    scene = granflow.load_scene(
        "dilation",
        [f"closure.law={closure}", "engine.cells=40", "protocol.strain=2",
         "protocol.record_profiles_at=[0.0123, 0.5, 1.37]", "engine.dense_output=true"],
    )  # fmt: skip
    residuals = {}
    profiles = {}
    for solved in (True, False):
        engine = ContinuumEngine(scene)
        engine.record_constraint = solved
        hook = MemoryHook()
        engine.run(hook)
        worst = 0.0
        for prof in hook.profiles:
            if prof.strain in (0.0123, 0.5, 1.37):
                J = float(scene.protocol.schedule(prof.strain))
                v, q = 1.0 / prof.phi, np.log(prof.Pp_over_Pext / J)
                F = engine.closure_terms(v, q, engine._rate(v, q, 1.0 / J))[0]
                worst = max(worst, float(np.max(np.abs(F))))
                profiles.setdefault(prof.strain, []).append(prof.Pp_over_Pext)
        residuals[solved] = worst
    assert residuals[True] < 1e-9
    assert residuals[True] < 1e-2 * residuals[False]
    for a, b in profiles.values():
        np.testing.assert_allclose(a, b, rtol=10 * 1e-5)  # 10 rtol
