"""The runner: outcome statuses, records kept on interrupt/failure/kill, resume, options."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granflow.errors import GranflowError, SolverError
from granflow.runs.run import run
from granflow.runs.store import open_run


def _expected(fakes, scene, n):
    solver = fakes.FakeSolver()
    strains = fakes.record_strains(scene)[:n]
    return {
        name: np.array([solver.state(scene, s)[name] for s in strains])
        for name in ("strain", "H_over_a", "Pp_mean_over_Pext")
    }


def test_ctrl_c_leaves_an_interrupted_store_with_every_record_before_it(
    fake_scene, fakes, tmp_path
):
    scene = fake_scene("fake-interrupted")
    with pytest.raises(KeyboardInterrupt):
        run(scene, tmp_path / "r.zarr", progress=False)
    r = open_run(tmp_path / "r.zarr")
    assert r.status == "interrupted" and "interrupt" in r.message.lower()
    n = fakes.InterruptedSolver.stop_after
    for name, values in _expected(fakes, scene, n).items():
        np.testing.assert_array_equal(r.series[name], values)
    assert r.attrs["finished"]


def test_a_solver_failure_leaves_a_failed_store_with_its_message(fake_scene, fakes, tmp_path):
    with pytest.raises(SolverError, match="Newton"):
        run(fake_scene("fake-failing"), tmp_path / "r.zarr", progress=False)
    r = open_run(tmp_path / "r.zarr")
    assert r.status == "failed" and "Newton did not converge" in r.message
    assert r.series["strain"].size == fakes.FailingSolver.stop_after


def test_an_unexpected_exception_is_recorded_as_failed_and_re_raised(fake_scene, tmp_path):
    with pytest.raises(ZeroDivisionError):
        run(fake_scene("fake-crashing"), tmp_path / "r.zarr", progress=False)
    r = open_run(tmp_path / "r.zarr")
    assert r.status == "failed" and r.message.startswith("ZeroDivisionError")


def test_a_run_without_output_is_kept_in_memory_with_P_ext(fake_scene):
    r = run(fake_scene(), progress=False)
    assert r.path is None and r.status == "complete"
    np.testing.assert_allclose(r.series["P_ext"], 5e-7 / r.series["J_ext"], rtol=1e-12)
    assert r.profiles["phi"].shape[0] == len(r.scene["protocol"]["record_profiles_at"])


def test_the_runner_builds_the_solver_the_scene_names(fake_scene, tmp_path):
    r = run(fake_scene("fake-noresume"), tmp_path / "r.zarr", progress=False)
    assert r.solver == "fake-noresume"


def test_resume_is_refused_by_a_solver_that_cannot_resume(fake_scene, fakes, tmp_path):
    out = tmp_path / "r.zarr"

    class Checkpointing(fakes.FakeSolver):
        checkpoint_every = 10

    with pytest.raises(KeyboardInterrupt):
        run(
            fake_scene(),
            out,
            progress=False,
            solver=type("Cut", (Checkpointing,), {"stop_after": 25})(),
        )
    with pytest.raises(GranflowError, match="does not support resume"):
        run(None, out, resume=True, solver=fakes.NoResumeSolver(), progress=False)


def test_resume_of_a_store_without_checkpoint_is_a_clear_error(fake_scene, tmp_path):
    out = tmp_path / "r.zarr"
    with pytest.raises(KeyboardInterrupt):
        run(fake_scene("fake-interrupted"), out, progress=False)
    with pytest.raises(GranflowError, match="no checkpoint"):
        run(None, out, resume=True, progress=False)


def test_a_complete_run_is_not_resumed(fake_scene, fakes, tmp_path):
    class Checkpointing(fakes.FakeSolver):
        checkpoint_every = 10

    out = tmp_path / "r.zarr"
    run(fake_scene(), out, progress=False, solver=Checkpointing())
    with pytest.raises(GranflowError, match="nothing to resume"):
        run(None, out, resume=True, progress=False, solver=Checkpointing())


def test_resume_after_an_interrupt_gives_the_uninterrupted_records_exactly(
    fake_scene, fakes, tmp_path
):
    class Checkpointing(fakes.FakeSolver):
        checkpoint_every = 10

    class Interrupted(Checkpointing):
        stop_after = 25

    scene = fake_scene()
    whole = run(scene, tmp_path / "whole.zarr", progress=False, solver=Checkpointing())
    with pytest.raises(KeyboardInterrupt):
        run(scene, tmp_path / "cut.zarr", progress=False, solver=Interrupted())
    cut = open_run(tmp_path / "cut.zarr")
    assert cut.series["strain"].size == 25 and cut.checkpoint()["next_record"] == 20
    resumed = run(None, tmp_path / "cut.zarr", resume=True, progress=False, solver=Checkpointing())
    assert resumed.status == "complete" and resumed.attrs["resumed"] == 1
    for name, values in whole.series.items():
        np.testing.assert_array_equal(resumed.series[name], values)
    for name, values in whole.profiles.items():
        np.testing.assert_array_equal(resumed.profiles[name], values)


def test_solver_seconds_exclude_the_time_spent_in_hooks(fake_scene, fakes, tmp_path):
    from granflow.hooks import Hook

    class SlowHook(Hook):
        def record(self, rec):
            time.sleep(0.002)

    class Working(fakes.FakeSolver):
        sleep = 0.001  # the solver's own time per record

    r = run(fake_scene(), tmp_path / "r.zarr", progress=False, hooks=[SlowHook()], solver=Working())
    n, a = r.series["strain"].size, r.attrs
    # lower bounds only: a loaded machine makes every interval longer, never shorter
    assert a["hook_seconds"] >= 0.002 * n and a["solver_seconds"] >= 0.001 * n
    assert a["solver_seconds"] + a["hook_seconds"] == pytest.approx(a["run_seconds"], rel=1e-9)


HERE = Path(__file__).parent


def _wait_for_records(path: Path, n: int, proc, timeout: float = 120) -> int:
    """The number of records on disk once there are at least ``n`` (-1 if the process
    ended first, or after ``timeout`` seconds: a bound for a broken run, not a wait)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            got = open_run(path).series.get("strain", np.array([])).size
            if got >= n:
                return got
        except Exception:  # the store is being created
            pass
        time.sleep(0.05)
    return -1


def test_a_killed_run_leaves_a_readable_store_with_the_records_flushed_so_far(
    fake_scene, fakes, tmp_path
):
    out = tmp_path / "killed.zarr"
    script = [sys.executable, str(HERE / "fake_solvers.py")]
    proc = subprocess.Popen(
        [*script, "run", "engine.solver=fake-endless", str(out)],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        got = _wait_for_records(out, 15, proc)
        assert got > 0, proc.stderr.read().decode() if proc.poll() is not None else "no records"
        os.kill(proc.pid, signal.SIGKILL)  # the solver runs until it is stopped
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    r = open_run(out)
    # nobody could write the final status, and readers see that its writer is gone
    assert r.stored_status == "running" and r.status == "killed"
    n = r.series["strain"].size
    assert n >= got
    scene = fake_scene("fake-endless")
    solver = fakes.EndlessSolver()
    for name in ("strain", "H_over_a", "Pp_mean_over_Pext"):
        values = [solver.state(scene, s)[name] for s in solver.strains(n)]
        np.testing.assert_array_equal(r.series[name], values)
    assert all(v.size == n for v in r.series.values())  # no half-written record


def test_a_run_with_realisations_stores_members_and_their_mean(fake_scene, fakes, tmp_path):
    r = run(fake_scene("fake-ensemble"), tmp_path / "ens.zarr", progress=False)
    assert r.status == "complete" and len(r.members) == 3
    H = np.vstack([m.series["H_over_a"] for m in r.members])
    np.testing.assert_allclose(r.series["H_over_a"], H.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(
        r.series_stderr["H_over_a"], H.std(axis=0, ddof=1) / np.sqrt(3), rtol=1e-10
    )
    assert all(m.status == "complete" and m.scene == r.scene for m in r.members)


def test_resume_of_interrupted_realisations_gives_the_uninterrupted_mean(
    fake_scene, fakes, tmp_path
):
    scene = fake_scene()
    whole = run(scene, tmp_path / "whole.zarr", progress=False, solver=fakes.ResumableEnsemble())
    cut_solver = fakes.ResumableEnsemble()
    cut_solver.stop_member = 1
    with pytest.raises(KeyboardInterrupt):
        run(scene, tmp_path / "cut.zarr", progress=False, solver=cut_solver)
    cut = open_run(tmp_path / "cut.zarr")
    assert cut.status == "interrupted"
    assert [m.status for m in cut.members] == ["complete", "interrupted"]
    resumed = run(
        None, tmp_path / "cut.zarr", resume=True, progress=False, solver=fakes.ResumableEnsemble()
    )
    assert resumed.status == "complete" and len(resumed.members) == 3
    for a, b in zip(resumed.members, whole.members):
        np.testing.assert_array_equal(a.series["H_over_a"], b.series["H_over_a"])
        np.testing.assert_array_equal(a.profiles["phi"], b.profiles["phi"])
    for name in ("H_over_a", "phi_mean"):
        np.testing.assert_array_equal(resumed.series[name], whole.series[name])
        np.testing.assert_array_equal(resumed.series_stderr[name], whole.series_stderr[name])
