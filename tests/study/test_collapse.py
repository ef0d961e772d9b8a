"""The paper's Figs. 5 and 7 with particle points (``granflow.study.collapse``), quick form:
a 40-disk layer, one source at J_i = 1e-2, a dilation and a compaction, 2 realisations."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import granflow
from granflow.continuum import analytic
from granflow.errors import GranflowError
from granflow.runs.store import open_run
from granflow.study import collapse as C
from granflow.study.twin import continuum_scene, twin_inputs

SIZES = {15.0: (40, 10.0)}
SETTINGS = C.Settings(realizations=2, spacing=0.1, settle=0.2, reeq=0.05, strain=0.01)
STEPS = C.grid([1e-2], [0.1, 10.0], [15.0])


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("collapse")
    result = C.run_collapse(out, STEPS, settings=SETTINGS, sizes=SIZES, curves=4)
    return result, out


def test_one_row_per_step_from_one_source_with_independent_realisations(made):
    result, out = made
    assert [(r["J_i"], r["J_f"]) for r in result["rows"]] == [(1e-2, 1e-3), (1e-2, 0.1)]
    assert sorted(p.name for p in out.glob("source-*.zarr")) == ["source-J0.01-H15.zarr"]
    for r in result["rows"]:
        run = open_run(out / r["store"])
        assert r["members"] == 2 and all(s == "complete" for s in r["statuses"])
        starts = run.scene["particles"]["start_from"]
        # each realisation from its own kept state of the one source, spacing apart
        assert len(set(starts)) == 2
        assert sorted(float(s.rpartition(":")[2]) for s in starts) == [-0.1, 0.0]
        assert all("source-J0.01-H15.zarr" in s for s in starts)


def test_rows_are_the_members_statistics_and_the_paper_rescalings(made):
    result, out = made
    for r in result["rows"]:
        run = open_run(out / r["store"])
        v = np.array([m.at_strain("Pp_bottom_over_Pext", 0.01) for m in run.members])
        p, e = r["@0.01"]["particles"]
        assert p == pytest.approx(v.mean(), rel=1e-12)
        assert e == pytest.approx(v.std(ddof=1) / math.sqrt(2), rel=1e-12)
        q = r["J_f"] / r["J_i"]
        assert r["@0.01"]["fig5_particles"][0] == pytest.approx(p / q)
        assert r["@0.01"]["DeltaP_particles"][0] == pytest.approx((p - 1) / (q - 1))
        # ell from the rheology's phi_SS'(J_i) equals the power law's closed form
        scene = granflow.load_scene("particles-dilation")
        rh, R = scene.rheology, float(scene.drag.resistance(0.7))
        ell = analytic.nonlocal_length(r["J_i"], r["gamma0"], rh.K, rh.beta, R)
        assert r["ell"] == pytest.approx(ell, rel=1e-12)
        assert r["gamma0"] == (0.48 if q > 1 else 0.28)


def test_the_continuum_values_start_from_each_branch_own_state(made):
    result, out = made
    for r in result["rows"]:
        run = open_run(out / r["store"])
        inputs = twin_inputs(run)
        assert r["H_i"] == inputs.H_i and r["kappa"] == inputs.kappa
        table = {"law": "darcy-reynolds", "gamma0": r["gamma0"]}
        twin = continuum_scene(run, closure=table, overrides=["protocol.strain=0.01"])
        assert twin.layer.height_over_a == pytest.approx(inputs.H_i)
        P = granflow.run(twin, progress=False).at_strain("Pp_bottom_over_Pext", 0.01)
        assert r["@0.01"]["darcy-reynolds"] == pytest.approx(P, rel=1e-6)
        # the Darcy-Reynolds model lies between the steady state at 0+ and the relaxed layer
        q = r["J_f"] / r["J_i"]
        assert 0.0 < r["@0.01"]["DeltaP_darcy-reynolds"] < 1.0
        assert r["@0.01"]["steady-state"] == pytest.approx(q, rel=0.05)


def test_the_darcy_reynolds_curves_rise_with_the_layer_height(made):
    result, _ = made
    fig7 = [c for c in result["curves"] if c["figure"] == 7]
    assert len(fig7) == 2
    for c in fig7:
        d = np.asarray(c["DeltaP"])
        assert np.all(np.isfinite(d)) and np.all((d > 0) & (d < 1))
        assert np.all(np.diff(d) > 0)
    fig5 = [c for c in result["curves"] if c["figure"] == 5]
    assert {c["law"] for c in fig5} == {"darcy-reynolds", "steady-state"}


def test_a_second_call_resumes_nothing_and_gives_the_same_rows(made, tmp_path):
    result, out = made
    started = {p.name: open_run(p).attrs["started"] for p in out.glob("*.zarr")}
    again = C.run_collapse(out, STEPS, settings=SETTINGS, sizes=SIZES, curves=0)
    assert {p.name: open_run(p).attrs["started"] for p in out.glob("*.zarr")} == started
    assert [r["@0.01"] for r in again["rows"]] == [r["@0.01"] for r in result["rows"]]
    assert json.loads((out / "collapse.json").read_text())["rows"] == json.loads(
        json.dumps(again["rows"], default=float)
    )
    path = C.figure(result, tmp_path / "fig.png")
    assert path.stat().st_size > 10_000
    assert "0.01 |        0.001" in C.format_table(result)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: C.grid([1e-2], [1.0], [33]), "r != 1, got J_i = 0.01, J_f = 0.01"),
        (lambda: C.grid([0.5], [10.0], [33]), r"J_f = r J_i in \(0, 1\)"),
        (lambda: C.Settings(realizations=0), "realizations must be an integer >= 1, got 0"),
        (lambda: C.Settings(strain=-1.0), "strain must be a positive number, got -1.0"),
        (lambda: C.run_collapse("/tmp/x-collapse-unused", []), "at least one step"),
    ],
)
def test_bad_input_is_refused_with_what_was_expected(call, match):
    with pytest.raises(GranflowError, match=match):
        call()


def test_an_unknown_size_is_refused_before_running(tmp_path):
    with pytest.raises(GranflowError, match="no particle size for H/a = 50; known: 33, 68, 140"):
        C.run_collapse(tmp_path, C.grid([1e-2], [10.0], [50.0]))
    assert not list(tmp_path.glob("*.zarr"))


def test_on_local_worker_processes_each_store_is_a_one_point_sweep(made, tmp_path):
    """The same grid through granflow.sweep's executor (2 local processes): the same rows."""
    result, _ = made
    st = C.Settings(realizations=2, spacing=0.1, settle=0.2, reeq=0.05, strain=0.01, workers=2)
    swept = C.run_collapse(tmp_path, STEPS, settings=st, sizes=SIZES, curves=0)
    assert granflow.open_sweep(tmp_path / swept["rows"][0]["store"]).counts()["complete"] == 2
    for a, b in zip(swept["rows"], result["rows"]):
        assert a["@0.01"]["particles"] == pytest.approx(b["@0.01"]["particles"], rel=1e-12)
        assert a["H_i"] == pytest.approx(b["H_i"], rel=1e-12)
