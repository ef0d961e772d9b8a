"""granflow calibrate steady: the power law recovered from points of a known law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from study_helpers import ar1, particle_scene_dict

import granflow
from granflow.laws.rheology import PowerLaw
from granflow.study.calibrate import (
    CalibrationError,
    Param,
    SteadyPoint,
    fit_steady,
    mu_of_J,
    phi_ss,
    read_csv,
    steady_point,
    weighted_fit,
)

TRUE = {"phi_c": 0.80, "K": 0.67, "beta": 0.44, "mu_c": 0.32, "mu_2": 0.7, "J_0": 0.005}
SIG_PHI, SIG_MU = 0.002, 0.01


def noisy_points(rng, law=TRUE, J=None, sig_phi=SIG_PHI, sig_mu=SIG_MU, with_errors=True):
    J = np.logspace(-4, -1, 14) if J is None else np.asarray(J, float)
    phi = phi_ss(law, J) + rng.normal(0, sig_phi, J.size)
    mu = mu_of_J(law, J) + rng.normal(0, sig_mu, J.size)
    e = (sig_phi, sig_mu) if with_errors else (math.nan, math.nan)
    return [SteadyPoint(j, p, m, phi_err=e[0], mu_err=e[1]) for j, p, m in zip(J, phi, mu)]


def test_the_law_module_and_the_fit_model_agree():
    # the fit's model is granflow's PowerLaw, the law the scenes use (oracle checked)
    law = PowerLaw(**TRUE)
    J = np.logspace(-5, 0, 9)
    assert np.allclose(phi_ss(TRUE, J), law.phi_ss(J), rtol=1e-15)
    assert np.allclose(mu_of_J(TRUE, J), law.mu(J), rtol=1e-15)


def test_noisy_points_of_a_known_law_give_it_back_within_the_reported_errors(rng):
    result = fit_steady(noisy_points(rng))
    for k, v in TRUE.items():
        assert abs(result.parameters[k] - v) < 3 * result.errors[k], k
    assert 0.4 < result.chi2_per_dof < 1.8
    assert result.n_points == 14 and result.dof == 28 - 6
    assert result.error_scale == pytest.approx(max(1.0, result.chi2_per_dof) ** 0.5)
    c = result.correlation
    assert np.allclose(c, c.T) and np.allclose(np.diag(c), 1.0)
    assert c[0, 2] < -0.5  # phi_c and beta anticorrelated over this J range


def test_the_errors_are_the_scatter_of_the_fits_over_noise_realisations():
    # pulls (fit - true) / error over 30 seeds: mean ~ 0, spread ~ 1 for each parameter
    pulls, chi2 = [], []
    for seed in range(30):
        r = fit_steady(noisy_points(np.random.default_rng(seed)))
        pulls.append([(r.parameters[k] - v) / r.errors[k] for k, v in TRUE.items()])
        chi2.append(r.chi2_per_dof)
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.6)
    assert np.all((pulls.std(axis=0) > 0.6) & (pulls.std(axis=0) < 1.5))
    assert 0.75 < np.mean(chi2) < 1.25


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    phi_c=st.floats(0.6, 0.85),
    K=st.floats(0.3, 1.2),
    beta=st.floats(0.3, 0.9),
    mu_c=st.floats(0.1, 0.5),
    dmu=st.floats(0.2, 0.8),
    logJ0=st.floats(-3.0, -1.5),
    seed=st.integers(0, 2**16),
)
def test_laws_across_the_parameter_ranges_are_recovered(phi_c, K, beta, mu_c, dmu, logJ0, seed):
    law = {"phi_c": phi_c, "K": K, "beta": beta, "mu_c": mu_c, "mu_2": mu_c + dmu,
           "J_0": 10**logJ0}  # fmt: skip
    J = np.logspace(-4, -0.5, 16)
    rng = np.random.default_rng(seed)
    result = fit_steady(noisy_points(rng, law, J, 5e-4, 3e-3))
    for k, v in law.items():
        assert abs(result.parameters[k] - v) < 4.5 * result.errors[k], k


def test_a_fixed_parameter_keeps_its_value_and_the_others_are_fitted(rng):
    pts = noisy_points(rng)
    free = fit_steady(pts)
    fixed = fit_steady(pts, {"beta": 0.44, "J_0": 0.005})
    assert fixed.parameters["beta"] == 0.44 and fixed.errors["beta"] == 0.0
    assert fixed.fixed == ("beta", "J_0")
    assert fixed.free == ("phi_c", "K", "mu_c", "mu_2")
    assert fixed.dof == 28 - 4
    # fixing the true beta constrains phi_c better than fitting it
    assert fixed.errors["phi_c"] < free.errors["phi_c"]
    assert abs(fixed.parameters["phi_c"] - 0.8) < 3 * fixed.errors["phi_c"]


def test_three_points_for_three_free_parameters_are_refused(rng):
    pts = noisy_points(rng, J=[1e-3, 1e-2, 1e-1])
    with pytest.raises(CalibrationError, match="expected more phi points than the free") as e:
        fit_steady(pts, {"mu_c": 0.32, "mu_2": 0.7, "J_0": 0.005})
    assert "\n" not in str(e.value)
    with pytest.raises(CalibrationError, match="got 3"):
        fit_steady(pts)
    # one parameter fixed: 3 points constrain phi_c and K with one degree of freedom
    r = fit_steady(pts, {"beta": 0.44, "mu_c": 0.32, "mu_2": 0.7, "J_0": 0.005})
    assert r.dof == 6 - 2


def test_points_at_one_J_are_refused(rng):
    pts = noisy_points(rng, J=np.full(10, 0.01))
    with pytest.raises(CalibrationError, match="1 distinct J; expected at least 3"):
        fit_steady(pts)


def test_a_rank_deficient_jacobian_is_refused_naming_the_parameters():
    x = np.linspace(0, 1, 10)
    y = 2 * x + 1

    def depends_on_sum(v):  # only a + b matters
        return (v["a"] + v["b"]) * x + v["c"] - y

    params = [Param("a"), Param("b"), Param("c")]
    with pytest.raises(CalibrationError, match="cannot constrain a|cannot constrain b"):
        weighted_fit(depends_on_sum, params, {"a": 1, "b": 0.5, "c": 0}, {}, n_points=10,
                     what="t")  # fmt: skip
    with pytest.raises(CalibrationError, match="do not depend on b"):
        weighted_fit(lambda v: v["a"] * x + v["c"] - y, params, {"a": 1, "b": 0.5, "c": 0}, {},
                     n_points=10, what="t")  # fmt: skip
    ok = weighted_fit(depends_on_sum, params, {"a": 1, "c": 0}, {"b": 0.5}, n_points=10,
                      what="t")  # fmt: skip
    assert ok.parameters["a"] == pytest.approx(1.5) and ok.parameters["c"] == pytest.approx(1)


def test_unknown_fixed_names_are_refused_with_a_suggestion(rng):
    with pytest.raises(CalibrationError, match="did you mean 'beta'"):
        fit_steady(noisy_points(rng), {"betta": 0.4})


def _write_csv(path, pts, errors=True):
    with open(path, "w") as f:
        f.write("# made from a known law\n")
        f.write("J,phi,mu" + (",phi_err,mu_err" if errors else "") + ",comment\n")
        for p in pts:
            cells = [p.J, p.phi, p.mu] + ([p.phi_err, p.mu_err] if errors else [])
            f.write(",".join(repr(float(c)) for c in cells) + ",x\n")


def test_a_csv_with_error_columns_gives_the_same_fit_as_the_points(tmp_path, rng):
    pts = noisy_points(rng)
    _write_csv(tmp_path / "t.csv", pts)
    back = read_csv(tmp_path / "t.csv")
    assert [p.J for p in back] == [p.J for p in pts]
    assert back[0].phi_err == SIG_PHI and back[0].source == "t.csv:3"
    a, b = fit_steady(pts), fit_steady(back)
    assert all(a.parameters[k] == pytest.approx(b.parameters[k], rel=1e-9) for k in TRUE)


def test_a_csv_without_errors_takes_them_from_the_scatter(tmp_path, rng):
    pts = noisy_points(rng)
    _write_csv(tmp_path / "t.csv", pts, errors=False)
    r = fit_steady(read_csv(tmp_path / "t.csv"))
    known = fit_steady(pts)
    assert r.chi2_per_dof == pytest.approx(1.0, rel=0.05)
    assert any("scatter" in n for n in r.notes)
    for k, v in TRUE.items():
        assert abs(r.parameters[k] - v) < 3.5 * r.errors[k], k
        # the scatter's estimate of sigma is near the true one: errors within a factor 2
        assert 0.5 < r.errors[k] / known.errors[k] < 2.0, k


def test_errors_in_J_enlarge_the_parameter_errors(rng):
    pts = noisy_points(rng)
    with_J = [SteadyPoint(p.J, p.phi, p.mu, 0.05 * p.J, p.phi_err, p.mu_err) for p in pts]
    a, b = fit_steady(pts), fit_steady(with_J)
    assert b.errors["J_0"] > a.errors["J_0"]
    assert b.chi2 < a.chi2


def test_bad_csv_tables_are_refused_naming_what_is_wrong(tmp_path):
    (tmp_path / "a.csv").write_text("J,phi\n0.1,0.5\n")
    with pytest.raises(CalibrationError, match="expected the columns J, phi, mu"):
        read_csv(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("J,phi,mu\n0.1,0.5,0.4\n0.2,abc,0.5\n")
    with pytest.raises(CalibrationError, match="line 3, column phi: expected a number"):
        read_csv(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("J,phi,mu\n0.1,0.5,0.4\n-1,0.5,0.5\n")
    with pytest.raises(CalibrationError, match="expected J > 0"):
        fit_steady(read_csv(tmp_path / "c.csv"))


def test_steady_continuum_runs_of_a_known_law_give_it_back():
    # deterministic steady states (J_initial = J_final): phi_SS and mu exactly, no scatter
    law = {"phi_c": 0.78, "K": 0.6, "beta": 0.5, "mu_c": 0.3, "mu_2": 0.8, "J_0": 0.01}
    runs = []
    for J in np.logspace(-3.5, -1, 7):
        over = [f"rheology.{k}={v}" for k, v in law.items()]
        over += [f"protocol.J_initial={J}", f"protocol.J_final={J}", "protocol.strain=1",
                 "engine.cells=8", "protocol.records_per_decade=25"]  # fmt: skip
        runs.append(granflow.run(granflow.load_scene("dilation", over), progress=False))
    pts = [steady_point(r) for r in runs]
    assert pts[0].J == pytest.approx(10**-3.5, rel=1e-12)
    assert math.isnan(pts[0].phi_err)  # zero scatter: unknown
    r = fit_steady(pts)
    for k, v in law.items():
        assert r.parameters[k] == pytest.approx(v, rel=1e-6), k


def test_a_noisy_particle_like_store_gives_time_averages_with_sokal_errors(particle_store, rng):
    # a steady store: J_ext = 0.01, P_p/P_ext, tau/P_ext and phi(y) fluctuating (AR(1))
    n = 400
    strain = np.linspace(0.0, 40.0, n)
    Pp = 1.0 + ar1(rng, n, 0.05, 0.8)
    mu_true, J_ext = 0.55, 0.01
    tau = mu_true * Pp + ar1(rng, n, 0.02, 0.8)
    series = {
        "strain": strain,
        "J_ext": np.full(n, J_ext),
        "H_over_a": np.full(n, 30.0),
        "phi_mean": np.full(n, 0.70),
        "Pp_bottom_over_Pext": Pp,
        "Pp_mean_over_Pext": Pp,
        "tau_mean_over_Pext": tau,
    }
    y = (np.arange(10) + 0.5) * 3.0
    profiles = []
    for s in np.linspace(0, 40, 41):
        phi = np.full(10, 0.74) + ar1(rng, 10, 0.003, 0.0)
        phi[[0, -1]] = 0.6  # wall layers: out of the bulk
        profiles.append((s, y, phi, np.ones(10)))
    path = particle_store("s.zarr", series, profiles, particle_scene_dict())
    p = steady_point(path)
    keep = strain >= 20.0  # the second half of the stretch at constant J_ext
    J_k = J_ext / Pp[keep]
    assert p.J == pytest.approx(J_k.mean(), rel=1e-12)
    assert p.mu == pytest.approx((tau[keep] / Pp[keep]).mean(), rel=1e-12)
    assert abs(p.mu - mu_true) < 4 * p.mu_err
    assert abs(p.phi - 0.74) < 4 * p.phi_err
    # correlated samples: the error exceeds the naive std/sqrt(n) by about sqrt(2 tau_int)
    naive = J_k.std(ddof=1) / math.sqrt(J_k.size)
    assert 1.5 * naive < p.J_err < 5 * naive
