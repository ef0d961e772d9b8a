"""granflow calibrate through its own argparse parser (granflow/cli.py wires it later)."""

from __future__ import annotations

import argparse
import json
import tomllib

import numpy as np
import pytest
from study_helpers import SMALL

import granflow
from granflow.errors import GranflowError
from granflow.study.calibrate import mu_of_J, phi_ss
from granflow.study.cli import add_parser, cmd_calibrate

TRUE = {"phi_c": 0.80, "K": 0.67, "beta": 0.44, "mu_c": 0.32, "mu_2": 0.7, "J_0": 0.005}


def calibrate(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="granflow")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["calibrate", *argv])
    assert args.command == "calibrate"
    return cmd_calibrate(args)


@pytest.fixture
def table(tmp_path):
    rng = np.random.default_rng(5)
    path = tmp_path / "points.csv"
    lines = ["J,phi,mu,phi_err,mu_err"]
    for J in np.logspace(-4, -1, 12).tolist():
        phi = float(phi_ss(TRUE, J) + rng.normal(0, 0.002))
        mu = float(mu_of_J(TRUE, J) + rng.normal(0, 0.01))
        lines.append(f"{J!r},{phi!r},{mu!r},0.002,0.01")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_steady_json_has_the_parameters_errors_chi2_and_points(table, capsys):
    assert calibrate("steady", str(table), "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"parameters", "errors", "chi2_per_dof", "n_points"}
    assert out["n_points"] == 12
    assert set(out["parameters"]) == set(TRUE)
    for k, v in TRUE.items():
        assert abs(out["parameters"][k] - v) < 3 * out["errors"][k], k
    assert out["rheology"]["law"] == "power-law"
    assert len(out["correlation"]["matrix"]) == 6


def test_steady_writes_a_rheology_table_that_a_scene_loads(table, tmp_path, capsys):
    out = tmp_path / "rheology.toml"
    assert calibrate("steady", str(table), "--fix", "beta=0.44", "-o", str(out)) == 0
    text = capsys.readouterr().out
    assert "phi_c" in text and "(fixed)" in text and "chi2/dof" in text
    with open(out, "rb") as f:
        over = tomllib.load(f)
    assert over["rheology"]["beta"] == 0.44
    scene = granflow.load_scene("dilation", over)
    assert scene.rheology.beta == 0.44
    assert scene.rheology.phi_c == over["rheology"]["phi_c"]
    assert "# granflow calibrate steady" in out.read_text()


def test_steady_refuses_what_it_cannot_fit_in_one_line(tmp_path):
    path = tmp_path / "few.csv"
    path.write_text("J,phi,mu\n1e-3,0.76,0.4\n1e-2,0.71,0.8\n1e-1,0.56,1.4\n")
    with pytest.raises(GranflowError) as e:
        calibrate("steady", str(path))
    assert "expected more phi points" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(GranflowError, match="--fix beta: expected NAME=VALUE|expected NAME"):
        calibrate("steady", str(path), "--fix", "beta")


def test_gamma0_from_stores_writes_a_closure_table(tmp_path, capsys):
    paths = []
    for name, g, extra in (("dilation", 0.3, ()), ("compaction", 0.6,
                           ("protocol.J_initial=1e-2", "protocol.J_final=1e-3"))):  # fmt: skip
        scene = granflow.load_scene(name, [*SMALL, *extra, f"closure.gamma0={g}"])
        paths.append(str(tmp_path / f"{name}.zarr"))
        granflow.run(scene, paths[-1], progress=False)
    out = tmp_path / "closure.toml"
    args = ("gamma0", *paths, "--start", "gamma0=0.45", "--group", "compaction")
    assert calibrate(*args, "-o", str(out)) == 0
    text = capsys.readouterr().out
    assert "dilation" in text and "compaction" in text and "joint: all 2" in text
    with open(out, "rb") as f:
        over = tomllib.load(f)
    assert over["closure"]["gamma0"] == pytest.approx(0.6, rel=1e-3)
    assert granflow.load_scene("compaction", over).closure.gamma0 == over["closure"]["gamma0"]
    assert calibrate(*args, "--json") == 0
    res = json.loads(capsys.readouterr().out)
    assert res["group"] == "compaction"
    assert res["parameters"]["gamma0"] == pytest.approx(0.6, rel=1e-3)
    assert res["groups"]["dilation"]["parameters"]["gamma0"] == pytest.approx(0.3, rel=1e-3)
    assert [r["kind"] for r in res["runs"]] == ["dilation", "compaction"]
    assert set(res) >= {"parameters", "errors", "chi2_per_dof", "n_points"}


def test_gamma0_uses_a_calibrated_rheology_and_fits_a_plugin_closures_parameter(tmp_path, capsys):
    pytest.importorskip("granflow_gamma0_phi")
    rheo = {"phi_c": 0.78, "K": 0.6, "beta": 0.5}
    over = [f"rheology.{k}={v}" for k, v in rheo.items()]
    closure = ["closure.law=darcy-reynolds-phi", "closure.gamma0_c=0.25", "closure.alpha=1.0"]
    scene = granflow.load_scene("dilation", [*SMALL, *over, *closure])
    path = str(tmp_path / "phi.zarr")
    granflow.run(scene, path, progress=False)
    rfile = tmp_path / "rheology.toml"
    rfile.write_text('[rheology]\nlaw = "power-law"\nphi_c = 0.78\nK = 0.6\nbeta = 0.5\n')
    argv = ("gamma0", path, "--closure", "darcy-reynolds-phi", "--fit", "gamma0_c",
            "--fix", "alpha=1.0", "--start", "gamma0_c=0.5", "--rheology", str(rfile),
            "--json")  # fmt: skip
    assert calibrate(*argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["parameters"]["gamma0_c"] == pytest.approx(0.25, rel=1e-3)
    assert res["parameters"]["alpha"] == 1.0 and res["errors"]["alpha"] == 0.0
    assert res["closure"] == {"law": "darcy-reynolds-phi", "alpha": 1.0,
                              "gamma0_c": res["parameters"]["gamma0_c"]}  # fmt: skip
