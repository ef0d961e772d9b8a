"""granflow calibrate gamma0: closure parameters recovered from step responses made by the
continuum engine at a known gamma0, without and with noise."""

from __future__ import annotations

import numpy as np
import pytest
from study_helpers import particle_scene_dict

import granflow
from granflow.hooks import SERIES
from granflow.runs.store import Run
from granflow.study.calibrate import (
    DEFAULT_HEIGHT,
    CalibrationError,
    calibrate_closure,
    default_p_error,
    step_data,
)
from granflow.study.twin import continuum_scene


def noisy(run, rng, scale=1.0):
    """A copy of ``run`` (in memory) with Gaussian noise of the default error sizes on
    P_p(0)/P_ext, H and the P_p(y) profiles."""
    s = {k: np.array(v, float) for k, v in run.series.items()}
    H_i = s["H_over_a"][0]
    pb = s["Pp_bottom_over_Pext"]
    s["Pp_bottom_over_Pext"] = pb + scale * default_p_error(pb) * rng.normal(size=pb.size)
    keep0 = s["strain"] > 0  # H_i itself (strain 0) stays: the twin's reference
    dH = scale * DEFAULT_HEIGHT * H_i * rng.normal(size=pb.size)
    s["H_over_a"] = s["H_over_a"] + np.where(keep0, dH, 0.0)
    p = {k: np.array(v, float) for k, v in run.profiles.items()}
    P = p["Pp_over_Pext"]
    p["Pp_over_Pext"] = P + scale * default_p_error(np.nan_to_num(P)) * rng.normal(size=P.shape)
    return Run(run.attrs, s, p)


@pytest.mark.parametrize(("kind", "gamma0"), [("dilation", 0.3), ("compaction", 0.6)])
def test_a_step_made_at_a_known_gamma0_gives_it_back_without_noise(step_run, kind, gamma0):
    run = step_run(kind, gamma0)
    cal = calibrate_closure([run], start={"gamma0": 0.45})
    fit = cal.runs[0]
    assert cal.data[0].kind == kind
    assert fit.parameters["gamma0"] == pytest.approx(gamma0, rel=1e-3)
    assert fit.chi2 < 1e-6
    assert fit.errors["gamma0"] > 0
    assert fit.evaluations < 30
    assert cal.closure_table() == {"law": "darcy-reynolds", "gamma0": fit.parameters["gamma0"]}


def test_noisy_steps_give_gamma0_within_the_reported_error(step_run):
    rng = np.random.default_rng(7)
    runs = [noisy(step_run("dilation", 0.3), rng), noisy(step_run("compaction", 0.6), rng)]
    cal = calibrate_closure(runs, start={"gamma0": 0.45})
    for fit, true in zip(cal.runs, (0.3, 0.6)):
        g, e = fit.parameters["gamma0"], fit.errors["gamma0"]
        assert abs(g - true) < 3 * e
        assert e < 0.25 * true  # the data do constrain it
        assert 0.7 < fit.chi2_per_dof < 1.4  # the noise is the errors' size
    assert set(cal.groups) == {"dilation", "compaction"}
    assert cal.groups["dilation"] is cal.runs[0]
    # the joint fit of a dilation at 0.3 and a compaction at 0.6 misfits one of them
    assert cal.joint.chi2 > cal.runs[0].chi2 + cal.runs[1].chi2


def test_two_dilations_are_fitted_jointly_and_separately(step_run):
    rng = np.random.default_rng(11)
    runs = [noisy(step_run("dilation", 0.4), rng), noisy(step_run("dilation", 0.4), rng)]
    cal = calibrate_closure(runs, start={"gamma0": 0.25}, quantities=("bottom", "height"))
    joint = cal.groups["dilation"]
    assert cal.joint is joint
    assert abs(joint.parameters["gamma0"] - 0.4) < 3 * joint.errors["gamma0"]
    # twice the points: the joint error is about 1/sqrt(2) of each run's
    ratio = joint.errors["gamma0"] / np.mean([r.errors["gamma0"] for r in cal.runs])
    assert 0.55 < ratio < 0.85
    assert joint.n_points == sum(r.n_points for r in cal.runs)
    assert cal.data[0].quantities == ("bottom", "height")


def particle_twin_run(scene: dict, gamma0: float, H_i: float = 14.0):
    """The continuum twin of a particle run of ``scene`` whose layer stood at ``H_i`` at the
    step (no kept state: the particle kappa of the scene's box), run at ``gamma0``."""
    probe = Run({"schema": "granflow-run/1", "solver": "particles", "scene": scene},
                {"strain": np.array([0.0, 1.0]), "H_over_a": np.array([H_i, H_i])})  # fmt: skip
    twin = continuum_scene(probe, closure={"law": "darcy-reynolds", "gamma0": gamma0},
                           overrides=["engine.cells=24"])  # fmt: skip
    return granflow.run(twin, progress=False)


def test_a_particle_like_store_without_kept_states_is_fitted_from_H_at_strain_0(particle_store):
    # the twin of a particle scene (H_i from the record at strain 0, the particle kappa) run
    # at gamma0 = 0.35 is stored as a particle run: the fit gives 0.35 back
    scene = particle_scene_dict()
    made = particle_twin_run(scene, 0.35)
    series = {k: np.asarray(made.series[k]) for k in SERIES}
    profiles = [
        (s, y[np.isfinite(y)], phi[np.isfinite(y)], P[np.isfinite(y)])
        for s, y, phi, P in zip(made.profiles["strain"], made.profiles["y_over_a"],
                                made.profiles["phi"], made.profiles["Pp_over_Pext"])
    ]  # fmt: skip
    path = particle_store("p.zarr", series, profiles, scene)
    data = step_data(path, overrides=["engine.cells=24"])
    assert data.H_i == pytest.approx(14.0, rel=1e-12) and "no kept state" in data.source
    assert data.errors_from == "default"
    # the particle kappa (6 pi sum a_top / l_x of a 20 a box), not the continuum's 3 pi
    assert data.scene.walls.top.kappa < 3 * np.pi * 0.95
    cal = calibrate_closure([path], overrides=["engine.cells=24"], start={"gamma0": 0.6})
    assert cal.runs[0].parameters["gamma0"] == pytest.approx(0.35, rel=1e-3)


def test_a_realisations_store_weights_by_its_standard_errors(particle_store):
    rng = np.random.default_rng(3)
    scene = particle_scene_dict()
    made = particle_twin_run(scene, 0.3)
    members = []
    for _ in range(3):
        r = noisy(made, rng, scale=0.5)
        members.append(({k: np.asarray(r.series[k]) for k in SERIES}, [], None))
    path = particle_store("m.zarr", scene=scene, members=members)
    data = step_data(path, overrides=["engine.cells=24"], quantities=("bottom", "height"))
    assert data.errors_from == "run's standard errors: bottom, height"
    default = default_p_error(data.bottom)
    assert np.all(data.bottom_err >= 0.1 * default - 1e-15)
    # three members with noise 0.5 x default: their standard error ~ 0.29 x default
    assert 0.15 < np.median(data.bottom_err / default) < 0.45
    # the fit weighted by them gives 0.3 back within its error, with chi2/dof near 1
    cal = calibrate_closure([path], overrides=["engine.cells=24"], quantities=("bottom", "height"),
                            start={"gamma0": 0.5})  # fmt: skip
    fit = cal.runs[0]
    assert abs(fit.parameters["gamma0"] - 0.3) < 3 * fit.errors["gamma0"]
    assert 0.4 < fit.chi2_per_dof < 2.5


def test_a_run_without_a_step_is_refused(step_run):
    run = step_run("dilation", 0.3, "protocol.J_final=1.6e-3")
    with pytest.raises(CalibrationError, match="has no step"):
        calibrate_closure([run])


def test_fixing_every_parameter_or_fitting_an_unknown_one_is_refused(step_run):
    run = step_run("dilation", 0.3)
    with pytest.raises(CalibrationError, match="every parameter is fixed|no parameter to fit"):
        calibrate_closure([run], fix={"gamma0": 0.3})
    with pytest.raises(CalibrationError, match="--fit gama0: expected a numeric parameter"):
        calibrate_closure([run], fit=["gama0"])
    with pytest.raises(CalibrationError, match="has no parameter to fit"):
        calibrate_closure([run], law="steady-state")


def test_strains_beyond_max_strain_are_left_out_and_the_twin_shortened(step_run):
    run = step_run("dilation", 0.3)
    data = step_data(run, max_strain=0.5, min_strain=0.02)
    assert data.strains.min() >= 0.02 and data.strains.max() <= 0.5
    assert data.scene.protocol.strain == 0.5
    assert [p[0] for p in data.profiles] == [0.1, 0.5]
    cal = calibrate_closure([run], max_strain=0.5, start={"gamma0": 0.5})
    assert cal.runs[0].parameters["gamma0"] == pytest.approx(0.3, rel=1e-3)
