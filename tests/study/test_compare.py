"""``granflow compare``: a particle run and both continuum twins started from its state."""

from __future__ import annotations

import json

import numpy as np
import pytest

import granflow
from granflow import states
from granflow.errors import GranflowError
from granflow.particles.measure import state_summary
from granflow.study.compare import compare, format_table

#: a small drag-only particle dilation (seconds)
TINY = [
    "particles.lubrication=false",
    "particles.count=80",
    "particles.width_over_a=14",
    "particles.preshear_strain=0.3",
    "protocol.J_initial=1e-2",
    "protocol.J_final=0.1",
    "protocol.strain=0.2",
    "protocol.record_profiles_at=[0, 0.01, 0.2]",
    "protocol.first_record=1e-3",
    "protocol.records_per_decade=5",
]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    scene = granflow.load_scene("particles-dilation", TINY)
    return compare(scene, out, progress=False), out


def test_every_engine_and_closure_gets_a_complete_store_a_figure_and_a_table(compared):
    result, out = compared
    assert set(result.stores) == {"particles", "continuum-darcy-reynolds",
                                  "continuum-steady-state"}  # fmt: skip
    for path in result.stores.values():
        assert granflow.open_run(path).status == "complete"
    assert result.figure.read_bytes()[:4] == b"\x89PNG"
    doc = json.loads((out / "compare.json").read_text())
    runs = {r["run"] for r in doc["table"]}
    assert runs == {"particles", "darcy-reynolds", "steady-state"}
    assert {r["strain"] for r in doc["table"]} == {0.0, 0.01, 0.1}  # the scene ends at 0.2
    text = format_table(result.table)
    assert "Pp_bottom_over_Pext at strain" in text and "0.01" in text


def test_the_continuum_runs_start_from_the_particle_run_s_own_state(compared):
    result, _ = compared
    part = result.stores["particles"]
    st, _ = states.read_state(f"{part}:0")
    summ = state_summary(st, granflow.load_scene("particles-dilation", TINY))
    for label in ("continuum-darcy-reynolds", "continuum-steady-state"):
        run = granflow.open_run(result.stores[label])
        assert run.scene["layer"]["height_over_a"] == pytest.approx(summ["H_over_a"], rel=1e-12)
        assert float(run.scene["walls"]["top"]["kappa"]) == pytest.approx(summ["kappa"], rel=1e-12)
        assert run.series["H_over_a"][0] == pytest.approx(summ["H_over_a"], rel=1e-9)
        assert run.scene["derived"]["J_final"] == 0.1


def test_the_steady_state_twin_jumps_to_J_f_over_J_i_and_darcy_reynolds_stays_below(compared):
    """At strain 0+ the steady-state model gives P_p/P_ext = J_f/J_i everywhere; the
    Darcy-Reynolds model is bounded by it (physics.md)."""
    result, _ = compared
    ss = granflow.open_run(result.stores["continuum-steady-state"])
    dr = granflow.open_run(result.stores["continuum-darcy-reynolds"])
    assert ss.series["Pp_bottom_over_Pext"][0] == pytest.approx(10.0, rel=1e-3)
    assert 1.0 < dr.series["Pp_bottom_over_Pext"][0] < 10.0


def test_running_again_reuses_the_particle_run_and_a_calibrated_closure_changes_only_dr(compared):
    result, out = compared
    started = granflow.open_run(result.stores["particles"]).attrs["started"]
    dr_before = granflow.open_run(result.stores["continuum-darcy-reynolds"]).series
    scene = granflow.load_scene("particles-dilation", TINY)
    again = compare(scene, out, closure={"law": "darcy-reynolds", "gamma0": 0.1}, progress=False)
    assert granflow.open_run(again.stores["particles"]).attrs["started"] == started
    dr = granflow.open_run(again.stores["continuum-darcy-reynolds"])
    assert dr.scene["closure"]["gamma0"] == 0.1
    assert not np.allclose(dr.series["Pp_bottom_over_Pext"], dr_before["Pp_bottom_over_Pext"])


def test_another_scene_in_the_same_folder_is_refused_and_a_continuum_scene_too(compared, tmp_path):
    _, out = compared
    other = granflow.load_scene("particles-dilation", [*TINY, "protocol.J_final=0.05"])
    with pytest.raises(GranflowError, match="another scene"):
        compare(other, out, progress=False)
    with pytest.raises(GranflowError, match="particle scene"):
        compare(granflow.load_scene("dilation"), tmp_path / "c", progress=False)


def test_the_cli_compares_and_prints_the_table(tmp_path, capsys):
    from granflow.cli import main

    args = ["compare", "particles-dilation", "-o", str(tmp_path / "c")]
    for o in TINY:
        args += ["--set", o]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "darcy-reynolds" in printed and "continuum twins from states/0" in printed


def test_a_store_of_an_older_granflow_is_the_same_scene_unless_a_stored_key_differs():
    """A key added to granflow later (absent from the stored scene) does not make a stored run
    another scene; a stored key with another value, or a key granflow no longer has, does."""
    from granflow.runs.store import _json
    from granflow.study.compare import _same_scene

    scene = granflow.load_scene("particles-dilation", TINY)
    stored = _json(scene.to_dict())
    assert _same_scene(stored, scene)
    older = json.loads(json.dumps(stored))
    del older["particles"]["lubrication_shift"]
    assert _same_scene(older, scene)
    other = json.loads(json.dumps(stored))
    other["particles"]["count"] = 81
    assert not _same_scene(other, scene)
    gone = json.loads(json.dumps(stored))
    gone["particles"]["no_such_key"] = 1
    assert not _same_scene(gone, scene)


def test_start_from_specs_compare_by_the_state_they_name(tmp_path, monkeypatch):
    from granflow.study.compare import _resolved_specs

    monkeypatch.chdir(tmp_path)
    rel = ["runs/src.zarr:-2", "runs/src.zarr:0"]
    absolute = [f"{tmp_path}/runs/src.zarr:-2", f"{tmp_path}/runs/./src.zarr:0"]
    assert _resolved_specs(rel) == _resolved_specs(absolute)
    assert _resolved_specs(rel) != _resolved_specs(["runs/src.zarr:-4", "runs/src.zarr:0"])
