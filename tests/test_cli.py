"""The ``granflow`` command line: every input error is one line and exit 2, solver failures
exit 3, Ctrl-C exits 130 leaving an interrupted store; run, demo, plot, scenes, show, plugins."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from granflow import load_scene, registry
from granflow.cli import main
from granflow.runs.store import open_run

RUNS = Path(__file__).parent / "runs"
sys.path.insert(0, str(RUNS))
import fake_solvers  # noqa: E402


@pytest.fixture
def fakes(monkeypatch):
    fake_solvers.register(monkeypatch)
    return fake_solvers


def _error(capsys, argv, code=2):
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("granflow: error: ")
    return err[0]


# ----------------------------------------------------------------------------- input errors


def test_a_radius_in_seconds_is_a_dimension_error_naming_the_key(capsys, tmp_path):
    line = _error(capsys, ["run", "dilation", "--set", "suspension.mean_radius=3 s"])
    assert "suspension.mean_radius" in line and "[length]" in line


@pytest.mark.parametrize("value", ["0", "-0.1"])
def test_a_final_viscous_number_not_positive_is_refused(capsys, value):
    line = _error(capsys, ["run", "dilation", "--set", f"protocol.J_final={value}"])
    assert "protocol.J_final" in line and "> 0" in line


@pytest.mark.parametrize("value", ["1.2", "0", "-0.5"])
def test_a_jamming_fraction_outside_the_unit_interval_is_refused(capsys, value):
    line = _error(capsys, ["run", "dilation", "--set", f"rheology.phi_c={value}"])
    assert "rheology.phi_c" in line


def test_a_negative_dilatancy_strain_scale_is_refused(capsys):
    line = _error(capsys, ["run", "dilation", "--set", "closure.gamma0=-0.1"])
    assert "closure.gamma0" in line


def test_an_unknown_key_suggests_the_nearest_one(capsys):
    line = _error(capsys, ["run", "dilation", "--set", "closure.gama0=0.3"])
    assert "closure.gama0" in line and "did you mean 'gamma0'" in line


def test_the_steady_state_closure_cannot_start_from_a_jammed_layer(capsys):
    line = _error(capsys, ["run", "jammed", "--set", "closure.law=steady-state"])
    assert "steady" in line.lower() and "jam" in line.lower()


def test_a_missing_scene_file_is_a_clear_error(capsys, tmp_path):
    line = _error(capsys, ["run", str(tmp_path / "nothere.toml")])
    assert "nothere.toml" in line


def test_show_reports_input_errors_the_same_way(capsys):
    line = _error(capsys, ["show", "dilation", "--set", "protocol.J_fnal=0.1"])
    assert "did you mean 'J_final'" in line


BAD_RADIUS = ("run", "dilation", "--set", "suspension.mean_radius=3 s")


def test_input_errors_print_no_traceback_from_the_console_script():
    proc = subprocess.run(
        [sys.executable, "-m", "granflow.cli", *BAD_RADIUS],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("granflow: error: scene key 'suspension.mean_radius'")


# ----------------------------------------------------------------------------- running


def test_run_writes_one_store_named_after_the_scene(capsys, fakes, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "dilation", "--set", "engine.solver=fake"]) == 0
    out = capsys.readouterr().out
    r = open_run(tmp_path / "dilation.zarr")
    assert r.status == "complete" and r.closure == "darcy-reynolds"
    assert "fake, darcy-reynolds" in out and "H_f/a" in out


def test_run_refuses_an_existing_store_unless_overwrite(capsys, fakes, tmp_path):
    argv = ["run", "dilation", "--set", "engine.solver=fake", "-o", str(tmp_path / "r.zarr")]
    assert main([*argv, "--quiet"]) == 0
    line = _error(capsys, argv)
    assert "already exists" in line
    assert main([*argv, "--quiet", "--overwrite"]) == 0


def test_a_solver_failure_exits_3_and_leaves_a_failed_store(capsys, fakes, tmp_path):
    out = tmp_path / "r.zarr"
    argv = ["run", "dilation", "--set", "engine.solver=fake-failing", "-o", str(out)]
    line = _error(capsys, argv, code=3)
    assert "Newton did not converge" in line
    assert open_run(out).status == "failed"


def test_ctrl_c_exits_130_and_leaves_an_interrupted_store(capsys, fakes, tmp_path):
    out = tmp_path / "r.zarr"
    assert (
        main(["run", "dilation", "--set", "engine.solver=fake-interrupted", "-o", str(out)]) == 130
    )
    assert "interrupted" in capsys.readouterr().err
    r = open_run(out)
    assert r.status == "interrupted" and r.series["strain"].size == 12


def _records_on_disk(out, proc, n: int, timeout: float = 120) -> int:
    """Wait until the run writing ``out`` has flushed ``n`` records; their number then, or
    what there was when the process ended or ``timeout`` (a bound for a broken run) passed."""
    got, t_end = 0, time.monotonic() + timeout
    while got < n and proc.poll() is None and time.monotonic() < t_end:
        time.sleep(0.05)
        try:
            got = open_run(out).series["strain"].size
        except Exception:  # the store is being created
            got = 0
    return got


def test_sigint_to_a_running_cli_leaves_an_interrupted_store(tmp_path):
    out = tmp_path / "r.zarr"
    # fake-endless records until it is stopped; the script takes SIGINT as Ctrl-C even when
    # pytest itself was started with SIGINT ignored (in the background of a script)
    argv = ["run", "dilation", "--set", "engine.solver=fake-endless", "-o", str(out), "--quiet"]
    proc = subprocess.Popen(
        [sys.executable, str(RUNS / "fake_solvers.py"), "cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        n = _records_on_disk(out, proc, 10)
        assert proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    r = open_run(out)
    assert r.status == "interrupted" and r.series["strain"].size >= n >= 10


def test_resume_with_a_solver_that_cannot_resume_is_a_clear_error(
    capsys, fakes, tmp_path, monkeypatch
):
    out = tmp_path / "r.zarr"
    argv = ["run", "dilation", "--set", "engine.solver=fake-slow", "-o", str(out), "--quiet"]
    monkeypatch.setattr(fake_solvers.SlowSolver, "sleep", 0.0)
    monkeypatch.setattr(fake_solvers.SlowSolver, "stop_after", 25)
    assert main(argv) == 130
    capsys.readouterr()
    import zarr

    zarr.open_group(str(out), mode="r+").attrs["scene"] = {
        **open_run(out).scene,
        "engine": {**open_run(out).scene["engine"], "solver": "fake-noresume"},
    }
    line = _error(capsys, ["run", "--resume", str(out)])
    assert "does not support resume" in line


def test_resume_refuses_a_scene_argument(capsys, tmp_path):
    line = _error(capsys, ["run", "dilation", "--resume", str(tmp_path / "r.zarr")])
    assert "--resume takes the scene from the run store" in line


def test_demo_runs_both_closures_side_by_side_with_a_figure(capsys, fakes, tmp_path):
    folder = tmp_path / "demo"
    assert main(["run", "-o", str(folder), "--set", "engine.solver=fake"]) == 0
    out = capsys.readouterr().out
    stores = sorted(folder.glob("*.zarr"))
    assert [open_run(s).closure for s in stores] == ["darcy-reynolds", "steady-state"]
    assert (folder / "dilation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fake, darcy-reynolds" in out and "fake, steady-state" in out


def test_continuum_run_end_to_end_dilates_the_layer(capsys, tmp_path):
    out = tmp_path / "c.zarr"
    argv = ["run", "dilation", "-o", str(out), "--quiet"]
    for s in ("engine.cells=20", "protocol.strain=1", "protocol.record_profiles_at=[0, 0.1, 1]"):
        argv += ["--set", s]
    assert main(argv) == 0
    r = open_run(out)
    assert r.status == "complete" and r.solver == "continuum"
    H = r.series["H_over_a"]
    assert H[-1] > H[0] == pytest.approx(33.0)  # a step up in J dilates the layer
    np.testing.assert_allclose(r.series["P_ext"], 5e-7 / r.series["J_ext"], rtol=1e-12)
    assert r.profiles["strain"].tolist() == [0.0, 0.1, 1.0]
    assert r.attrs["solver_seconds"] > 0
    fig = tmp_path / "c.png"
    assert main(["plot", str(out), "-o", str(fig)]) == 0
    assert fig.stat().st_size > 10_000


# ----------------------------------------------------------------------------- other commands


def test_plot_of_a_missing_store_is_a_clear_error(capsys, tmp_path):
    line = _error(capsys, ["plot", str(tmp_path / "none.zarr")])
    assert "does not exist" in line


def test_scenes_lists_the_built_in_scenes_with_their_titles(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name in ("dilation", "compaction", "jammed"):
        assert name in out
    assert "Dilation after a step" in out


def test_show_prints_a_scene_that_loads_back_equal(capsys):
    overrides = ["protocol.J_final=0.05", "closure.gamma0=0.3", "engine.cells=64"]
    argv = ["show", "dilation"]
    for o in overrides:
        argv += ["--set", o]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert load_scene(tomllib.loads(text)) == load_scene("dilation", overrides)


def test_show_round_trips_a_schedule_and_a_jammed_start(capsys):
    sched = "protocol.schedule=[{strain = 0, J = 0.1}, {strain = 2, J = 0.01, kind = 'ramp'}]"
    assert main(["show", "jammed", "--set", sched]) == 0
    text = capsys.readouterr().out
    assert load_scene(tomllib.loads(text)) == load_scene("jammed", [sched])


def test_plugins_lists_every_registered_law_and_solver(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    for group, name in (
        ("granflow.closures", "darcy-reynolds"),
        ("granflow.closures", "steady-state"),
        ("granflow.rheologies", "power-law"),
        ("granflow.solvers", "continuum"),
    ):
        assert any(
            group in ln and f" {name} " in ln and "granflow" in ln for ln in out.splitlines()
        )


def test_a_broken_plugin_is_shown_as_broken_not_a_crash(capsys, monkeypatch):
    from importlib.metadata import EntryPoint

    original = registry.available
    ep = EntryPoint(name="broken-law", value="no_such_module_xyz:Law", group="granflow.closures")
    bad = registry.Entry("broken-law", "granflow.closures", ep.value, "granflow-broken", "0.1", ep)

    def available(kind):
        found = dict(original(kind))
        if registry._group(kind) == "granflow.closures":
            found["broken-law"] = bad
        return found

    monkeypatch.setattr(registry, "available", available)
    assert main(["plugins"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "broken-law" in ln)
    assert "granflow-broken" in line and "broken: ModuleNotFoundError" in line


def test_an_output_that_cannot_be_written_is_a_clear_error(capsys, fakes, tmp_path):
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "r.zarr"
    line = _error(capsys, ["run", "dilation", "--set", "engine.solver=fake", "-o", str(out)])
    assert "cannot write run store" in line


def test_the_demo_can_be_run_again_and_replaces_only_its_own_stores(capsys, fakes, tmp_path):
    folder = tmp_path / "demo"
    argv = ["run", "-o", str(folder), "--set", "engine.solver=fake", "--quiet"]
    assert main(argv) == 0
    assert main(argv) == 0  # the README's first command must be re-runnable
    (folder / "dilation-steady-state.zarr").rename(folder / "keep.zarr")
    (folder / "dilation-steady-state.zarr").mkdir()
    (folder / "dilation-steady-state.zarr" / "mine.txt").write_text("not a run store")
    assert main(argv) == 2
    assert "is not a run store" in capsys.readouterr().err
    assert (folder / "dilation-steady-state.zarr" / "mine.txt").exists()


def _start_long_run(out):
    """A continuum run in a subprocess that lasts minutes (tiny strain steps), and the number
    of records it had flushed when at least 20 were there (fewer: it ended or never got
    there; numba compiling its kernels from cold under load can take tens of seconds)."""
    cmd = [sys.executable, "-m", "granflow.cli", "run", "dilation", "-o", str(out), "--quiet",
           "--set", "engine.max_step=1e-4", "--set", "engine.cells=50"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, _records_on_disk(out, proc, 20, timeout=180)


def test_sigterm_finishes_the_store_as_interrupted_with_its_records(tmp_path):
    out = tmp_path / "long.zarr"
    proc, n = _start_long_run(out)
    try:
        assert n >= 20, "no records were flushed"
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err
    run = open_run(out)
    assert run.status == "interrupted" and "SIGTERM" in run.message
    assert run.series["strain"].size >= n


def test_a_run_still_being_written_cannot_be_resumed_under_it(tmp_path, capsys):
    out = tmp_path / "live.zarr"
    proc, n = _start_long_run(out)
    try:
        assert n >= 20, "no records were flushed"
        assert main(["run", "--resume", str(out), "--quiet"]) == 2
        assert "still being written by process" in capsys.readouterr().err
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "dilation", "-o", ""], "-o '': expected a path for the run store"),
        (["run", "dilation", "-o", "/dev/null"], "-o '/dev/null' is a character device"),
        (["run", "--resume", ""], "--resume '': expected a path"),
        (["plot", "r.zarr", "-o", ""], "-o '': expected a path for the figure"),
    ],
)
def test_an_empty_or_device_output_is_refused_not_taken_as_the_default(
    capsys, tmp_path, monkeypatch, argv, fragment
):
    monkeypatch.chdir(tmp_path)
    assert fragment in _error(capsys, argv)
    assert not list(tmp_path.iterdir())  # nothing written in the current folder


def test_warnings_are_one_line_each(capsys, monkeypatch):
    import warnings

    def noisy(args):
        warnings.warn("granflow: something odd\n  in two lines", RuntimeWarning, stacklevel=1)
        return 0

    monkeypatch.setitem(__import__("granflow.cli").cli.COMMANDS, "scenes", noisy)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["scenes"]) == 0
    assert capsys.readouterr().err.splitlines() == ["granflow: warning: something odd in two lines"]
