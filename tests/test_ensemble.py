"""The ensemble path (granflow.runs.ensemble) on this machine: in this process and in local
worker processes — statistics, failures kept apart, the sweep store and its dataset, resume,
a worker process killed mid-member, Ctrl-C, and a driver killed mid-sweep.

The same path on a real dask.distributed cluster: tests/test_ensemble_cluster.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

import granflow
from granflow.errors import GranflowError
from granflow.runs.ensemble import sweep
from granflow.runs.statistics import mean_stderr, member_statistics
from granflow.runs.sweep import parse_vary, product
from granflow.runs.sweep_store import grid_axes, open_sweep

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from ensemble_fakes import (  # noqa: E402
    TINY,
    FlakySolver,
    KilledInACheckpointSolver,
    particle_scene,
)


@pytest.fixture
def workers_import_fakes(monkeypatch):
    """Worker processes find tests/ensemble_fakes.py (a solver travels to them by pickle)."""
    path = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(HERE), path) if p))


@pytest.fixture(scope="module")
def tiny():
    return granflow.load_scene("dilation", TINY)


def _attrs(path: Path) -> dict:
    return json.loads((Path(path) / "zarr.json").read_bytes())["attributes"]


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# ----------------------------------------------------------------------------- statistics


def test_mean_and_standard_error_are_those_of_the_members_ignoring_missing_values(rng):
    x = rng.normal(size=(7, 5))
    mean, err = mean_stderr(x)
    assert np.allclose(mean, x.mean(axis=0))
    assert np.allclose(err, x.std(axis=0, ddof=1) / np.sqrt(7))
    x[0, 0] = np.nan  # a member without that record: the others' statistics
    mean, err = mean_stderr(x)
    assert mean[0] == pytest.approx(x[1:, 0].mean())
    assert err[0] == pytest.approx(x[1:, 0].std(ddof=1) / np.sqrt(6))
    one = mean_stderr(x[:1, 1:])[1]
    assert np.all(np.isnan(one))  # one member: no error estimate


def test_member_statistics_average_series_and_profiles_of_the_runs():
    from granflow.runs.store import Run

    s = np.array([0.0, 0.1, 0.2])
    y = np.array([[0.5, 1.5, np.nan]])
    runs = [
        Run(
            {"status": "complete"},
            {"strain": s, "H_over_a": h * np.ones(3)},
            {
                "strain": np.array([0.0]),
                "y_over_a": y,
                "phi": h * np.ones((1, 3)),
                "Pp_over_Pext": np.ones((1, 3)),
            },
        )
        for h in (10.0, 12.0)
    ]
    st = member_statistics(runs)
    assert st.n == 2
    assert np.allclose(st.series["H_over_a"], 11.0)
    assert np.allclose(st.series_stderr["H_over_a"], 1.0)  # std 1.414 / sqrt 2
    assert np.allclose(st.profiles["phi"][0, :2], 11.0) and np.isnan(st.profiles["phi"][0, 2])


# ----------------------------------------------------------------------------- points


def test_vary_values_are_read_as_set_reads_them_and_lists_stay_whole():
    axes = parse_vary(
        [
            "layer.height_over_a=10,33,140",
            'protocol.pressure_final=2e-3 N/m,"4e-3 N/m"',
            "protocol.record_profiles_at=[0, 0.5],[0, 1]",
        ]
    )
    assert axes["layer.height_over_a"] == [10, 33, 140]
    assert axes["protocol.pressure_final"] == ["2e-3 N/m", "4e-3 N/m"]
    assert axes["protocol.record_profiles_at"] == [[0, 0.5], [0, 1]]
    assert len(product(axes)) == 3 * 2 * 2
    assert grid_axes(product(axes)) == axes
    assert grid_axes([{"a.x": 1}, {"a.x": 2}, {"a.x": 1}]) == {}  # a repeated point: no grid


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("layer.height_over_a", "expected section.key=value1,value2"),
        ("height=1,2", "expected a scene key section.key"),
        ("layer.height_over_a=1,,2", "empty value"),
        ("layer.height_over_a=1,1", "given twice"),
    ],
)
def test_a_bad_vary_is_refused_naming_it(item, words):
    with pytest.raises(GranflowError, match=words):
        parse_vary([item])


def test_bad_sweep_arguments_are_refused_naming_what_was_expected(tiny, tmp_path):
    with pytest.raises(GranflowError, match="--realizations: expected 1 for a scene without"):
        sweep(tiny, [{"layer.height_over_a": 5}], realizations=3, progress=False)
    with pytest.raises(GranflowError, match="--workers: expected a number of processes >= 1"):
        sweep(tiny, [{"layer.height_over_a": 5}], workers=0, progress=False)
    with pytest.raises(GranflowError, match="expected at least one point"):
        sweep(tiny, [], progress=False)
    with pytest.raises(GranflowError, match="sweep point 0: expected a mapping"):
        sweep(tiny, ["layer.height_over_a=5"], progress=False)
    with pytest.raises(GranflowError, match="transport: expected 'store' or 'client'"):
        sweep(tiny, [{"layer.height_over_a": 5}], tmp_path / "s.zarr", transport="ftp")


# ----------------------------------------------------------------------------- failures


def test_a_member_that_raises_a_plain_python_error_fails_alone_with_its_error(tiny):
    pts = [{"layer.height_over_a": 5}, {"layer.height_over_a": 13}, {"layer.height_over_a": 10}]
    res = sweep(tiny, pts, workers=1, progress=False, solver=FlakySolver())
    assert [p.status for p in res] == ["complete", "failed", "complete"]
    assert "ZeroDivisionError: a plugin divided by zero" in res[1].error
    entry = res.manifest[1]
    assert entry["status"] == "failed" and "ensemble_fakes.py" in entry["traceback"]
    assert res.stored_status == "failed" and res.counts()["failed"] == 1
    # the thicker layer keeps more of the step's pressure at the bottom (larger H/ell)
    assert (
        1.0
        < res[0].run.at_strain("Pp_bottom_over_Pext", 0.0)
        < res[2].run.at_strain("Pp_bottom_over_Pext", 0.0)
    )


def test_a_sweep_store_holds_a_group_per_point_a_manifest_and_one_dataset(
    tiny, tmp_path, workers_import_fakes
):
    out = tmp_path / "sweep.zarr"
    pts = product({"layer.height_over_a": [5, 13, 10], "protocol.J_final": [0.05, 0.1]})
    res = sweep(tiny, pts, out, workers=2, progress=False, solver=FlakySolver())
    assert res.stored_status == "failed" and res.counts() == {
        "pending": 0,
        "complete": 4,
        "failed": 2,
        "interrupted": 0,
    }
    root = zarr.open_group(str(out), mode="r")
    assert root.attrs["schema"] == "granflow-sweep/1"
    assert sorted(root["points"].group_keys(), key=int) == [str(i) for i in range(6)]
    for e in res.manifest:  # every member: where, when and how long it ran
        assert e["worker"].startswith("local-") and e["host"] and e["seconds"] > 0
        assert e["overrides"] == pts[e["point"]]
    assert not (tmp_path / "sweep.zarr.lock").exists()
    assert not (tmp_path / "sweep.zarr.leases").exists()

    ds = res.to_dataset()
    assert ds["H_over_a"].dims == ("layer.height_over_a", "protocol.J_final", "strain")
    assert ds["n_members"].sel({"layer.height_over_a": 13.0}).values.tolist() == [0, 0]
    assert set(ds["status"].sel({"layer.height_over_a": 13.0}).values) == {"failed"}
    assert np.all(np.isnan(ds["H_over_a"].sel({"layer.height_over_a": 13.0})))
    # a point of the dataset is the run of its scene, whoever ran it
    alone = granflow.run(tiny.with_overrides(pts[5]), progress=False)
    got = ds["Pp_bottom_over_Pext"].sel({"layer.height_over_a": 10.0, "protocol.J_final": 0.1})
    assert np.array_equal(
        got.sel(strain=alone.series["strain"]), alone.series["Pp_bottom_over_Pext"]
    )
    # each point is a run store of its own (the members' mean), readable as before
    point = granflow.open_run(out / "points" / "5")
    assert point.status == "complete" and point.members[0].status == "complete"
    assert np.array_equal(point.series["H_over_a"], alone.series["H_over_a"])


def test_rerunning_a_sweep_runs_only_its_missing_and_failed_members(tiny, tmp_path):
    out = tmp_path / "sweep.zarr"
    pts = product({"layer.height_over_a": [5, 8, 10, 12]})
    first = sweep(tiny, pts, out, workers=1, progress=False)
    assert first.stored_status == "complete"
    # a member lost (its group gone) and one that failed
    del zarr.open_group(str(out / "points" / "1" / "members"), mode="a")["0"]
    member2 = out / "points" / "2" / "members" / "0"
    zarr.open_group(str(member2), mode="a").update_attributes({"status": "failed"})
    untouched = {
        i: (out / "points" / str(i) / "members" / "0" / "zarr.json").stat().st_mtime_ns
        for i in (0, 3)
    }
    again = sweep(tiny, pts, out, workers=1, progress=False)
    assert again.stored_status == "complete"
    before = {e["point"]: e["finished"] for e in first.manifest}
    ran = {e["point"] for e in again.manifest if e["attempts"] == 2}
    assert ran == {1, 2}
    assert all(again.manifest[i]["finished"] == before[i] for i in (0, 3))
    for i, t in untouched.items():
        assert (out / "points" / str(i) / "members" / "0" / "zarr.json").stat().st_mtime_ns == t
    assert np.array_equal(again[1].run.series["H_over_a"], first[1].run.series["H_over_a"])
    # another sweep into the same store is refused (not mixed in)
    with pytest.raises(GranflowError, match="holds another sweep"):
        sweep(tiny, product({"layer.height_over_a": [5, 9]}), out, workers=1, progress=False)


@pytest.mark.filterwarnings("ignore:Object at .* is not recognized")
def test_a_rerun_replaces_what_a_kill_in_the_middle_of_a_delete_left(tiny, tmp_path):
    """A member written again from its start deletes its old group first, and the driver
    deletes a point's mean before it writes it again; a kill in the middle of either deletion
    (file by file) leaves arrays under a group whose ``zarr.json`` is gone. The rerun
    replaces them (the member once failed, and the driver raised, on ``ContainsArrayError``
    or ``ContainsGroupError``)."""
    out = tmp_path / "sweep.zarr"
    pts = product({"layer.height_over_a": [5, 8]})
    first = sweep(tiny, pts, out, workers=1, progress=False)
    (out / "points" / "1" / "members" / "0" / "zarr.json").unlink()
    (out / "points" / "1" / "series" / "zarr.json").unlink()
    again = sweep(tiny, pts, out, workers=1, progress=False)
    assert again.stored_status == "complete", again.manifest[1]["message"]
    assert [e["attempts"] for e in again.manifest] == [1, 2]
    assert np.array_equal(again[1].run.series["H_over_a"], first[1].run.series["H_over_a"])


# ----------------------------------------------------------------------------- kills


def _running_member_with_a_checkpoint(out: Path):
    """(point, member, pid) of a member running past the step with a checkpoint, or None."""
    for m in out.glob("points/*/members/*"):
        try:
            a = _attrs(m)
            ck = _attrs(m / "checkpoint")
            slot = _attrs(m / "checkpoint" / ck["current"])
        except (OSError, KeyError, ValueError):
            continue
        if a.get("status") == "running" and slot.get("n_records", 0) > 2 and slot.get("complete"):
            return int(m.parent.parent.name), int(m.name), int(a["pid"])
    return None


def test_a_worker_process_killed_mid_member_is_replaced_and_the_member_continues(tmp_path):
    from granflow.hooks import MemoryHook
    from granflow.particles.solver import ParticleSolver

    scene = particle_scene()
    out = tmp_path / "kill.zarr"
    killed = {}

    def killer():
        try:
            i, k, pid = _wait_for(lambda: _running_member_with_a_checkpoint(out), 120, "a member")
        except AssertionError:
            return
        os.kill(pid, signal.SIGKILL)
        killed.update(point=i, member=k, pid=pid)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    res = sweep(scene, [{"protocol.J_final": 1e-2}], out, realizations=2, workers=2, progress=False)
    t.join(5)
    assert killed, "no member was found running with a checkpoint"
    assert res.stored_status == "complete" and res.counts()["complete"] == 2
    e = next(e for e in res.manifest if e["member"] == killed["member"])
    assert e["resumed"] and e["attempts"] == 2
    assert f"pid {killed['pid']}" in e["restarted_after"] and "SIGKILL" in e["restarted_after"]
    # the member continued from its checkpoint to the very trajectory of an unbroken run
    m = granflow.open_run(out / "points" / "0").members[killed["member"]]
    assert m.attrs["resumed"] == 1
    alone = MemoryHook()
    ParticleSolver().run(
        scene.with_overrides({"particles.realizations": 2}), [alone], member=killed["member"]
    )
    for name in ("strain", "H_over_a", "Pp_bottom_over_Pext"):
        assert np.array_equal(m.series[name], alone.series[name]), name


def test_a_worker_killed_while_it_deletes_an_old_checkpoint_slot_resumes_its_member(
    tmp_path, workers_import_fakes
):
    """The kill of the test above at its most dangerous moment, every time: in the middle of
    deleting the old checkpoint slot (file by file: its ``zarr.json`` gone, half its arrays
    left). The member continues from the checkpoint in use, and its next checkpoint goes
    into that slot whatever the kill left there (the resumed member once failed on it with
    ``ContainsArrayError``, and the sweep ended ``failed``)."""
    from granflow.hooks import MemoryHook
    from granflow.particles.solver import ParticleSolver

    scene = particle_scene()
    out = tmp_path / "cut.zarr"
    marker = tmp_path / "killed"
    solver = KilledInACheckpointSolver(marker)
    res = sweep(scene, [{"protocol.J_final": 1e-2}], out, workers=2, progress=False, solver=solver)
    assert marker.exists(), "the worker was not killed in a checkpoint"
    (e,) = res.manifest
    assert res.stored_status == "complete", e["message"]
    assert e["resumed"] and e["attempts"] == 2 and "SIGKILL" in e["restarted_after"]
    m = granflow.open_run(out / "points" / "0").members[0]
    assert m.attrs["resumed"] == 1
    alone = MemoryHook()
    ParticleSolver().run(scene, [alone])
    for name in ("strain", "H_over_a", "Pp_bottom_over_Pext"):
        assert np.array_equal(m.series[name], alone.series[name]), name


def _cli(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "granflow.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _manifest(out: Path) -> list[dict]:
    try:
        return _attrs(out).get("manifest", [])
    except (OSError, ValueError):
        return []


def test_ctrl_c_stops_a_sweep_keeping_what_finished_and_the_same_command_finishes_it(tmp_path):
    out = tmp_path / "cc.zarr"
    sets = {
        "particles.lubrication": "false",
        "particles.count": 80,
        "particles.width_over_a": 14.0,
        "particles.preshear_strain": 0.1,
        "protocol.J_initial": 1e-2,
        "protocol.strain": 0.4,
        "protocol.record_profiles_at": "[0, 0.4]",
        "engine.checkpoint_wall": "0.2 s",
    }
    args = [
        "sweep",
        "particles-dilation",
        *[f"--set={k}={v}" for k, v in sets.items()],
        "--vary=protocol.J_final=1e-2,2e-2",
        "--realizations=2",
        "--workers=2",
        "-o",
        str(out),
        "--quiet",
    ]
    p = _cli(*args)
    try:
        _wait_for(lambda: any(e["status"] == "complete" for e in _manifest(out)), 180, "a member")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    first = open_sweep(out)
    assert first.stored_status == "interrupted"
    done = {
        (e["point"], e["member"]): e["finished"]
        for e in first.manifest
        if e["status"] == "complete"
    }
    assert 1 <= len(done) < 4  # (two workers: at most two ended before the stop)
    assert not (tmp_path / "cc.zarr.lock").exists()
    p = _cli(*args)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    again = open_sweep(out)
    assert again.stored_status == "complete" and again.counts()["complete"] == 4
    for e in again.manifest:  # what finished before was kept, not run again
        if (e["point"], e["member"]) in done:
            assert e["finished"] == done[(e["point"], e["member"])]
    ds = again.to_dataset()
    assert ds["n_members"].values.tolist() == [2, 2]
    assert np.all(np.isfinite(ds["H_over_a_stderr"].isel(strain=-1)))


def test_a_sweep_whose_driver_was_killed_resumes_with_the_same_command(tmp_path):
    out = tmp_path / "dk.zarr"
    args = [
        "sweep",
        "dilation",
        *[f"--set={t}" for t in TINY],
        "--vary=layer.height_over_a=4,5,6,7,8,9",
        "--workers=2",
        "-o",
        str(out),
        "--quiet",
    ]
    p = _cli(*args)
    try:
        _wait_for(lambda: any(e["status"] == "complete" for e in _manifest(out)), 120, "a member")
        p.kill()  # SIGKILL: no final status, the lock left behind
        p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert open_sweep(out).status == "killed"
    before = {e["point"]: e["finished"] for e in _manifest(out) if e["status"] == "complete"}
    p = _cli(*args)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    again = open_sweep(out)
    assert again.status == "complete" and again.counts()["complete"] == 6
    assert all(again.manifest[i]["finished"] == t for i, t in before.items())
