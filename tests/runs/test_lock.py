"""One live writer per run store: the lock beside it, taking over a dead writer's, and the
status readers derive from it (killed / stale)."""

from __future__ import annotations

import gc
import json
import os
import pickle
import socket
import subprocess
import sys
import threading
import time

import pytest

from granflow.errors import GranflowError, SolverError
from granflow.runs import lock
from granflow.runs.run import run
from granflow.runs.store import StoreWriter, open_run


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _write_lock(store, **data) -> None:
    path = lock.lock_path(store)
    data = {"host": socket.gethostname(), "token": "theirs", **data}
    path.write_text(json.dumps(data))


def _started(tmp_path, fakes, scene, name="r.zarr", **kwargs) -> StoreWriter:
    w = StoreWriter(tmp_path / name, **kwargs)
    w.start(fakes.FakeSolver().info(scene))
    return w


def test_a_second_writer_of_a_live_store_is_refused_naming_the_first(fake_scene, fakes, tmp_path):
    first = _started(tmp_path, fakes, fake_scene())
    for kwargs in ({}, {"overwrite": True}, {"resume": True}):
        with pytest.raises(GranflowError, match="still being written by process") as err:
            StoreWriter(tmp_path / "r.zarr", **kwargs)
        assert f"process {os.getpid()} on {socket.gethostname()}" in str(err.value)
        assert "\n" not in str(err.value)
    first.finish("complete")
    assert not lock.lock_path(tmp_path / "r.zarr").exists()
    assert open_run(tmp_path / "r.zarr").status == "complete"


def test_the_lock_of_a_dead_process_is_taken_over(fake_scene, fakes, tmp_path):
    out = tmp_path / "r.zarr"
    first = _started(tmp_path, fakes, fake_scene())
    first._lock.forget()  # its process "died": the lock file stays
    _write_lock(out, pid=_dead_pid())
    assert open_run(out).status == "killed"
    w = StoreWriter(out, overwrite=True)
    assert json.loads(lock.lock_path(out).read_text())["token"] == w.lock_token
    w.finish("complete")


def test_a_reused_pid_is_not_taken_for_the_writer(tmp_path):
    out = tmp_path / "r.zarr"
    # a live process (pytest's parent) with another start time: the writer died long ago
    _write_lock(out, pid=os.getppid(), start_ticks=1)
    if lock._start_ticks(os.getppid()) is None:
        pytest.skip("no /proc: process start times unknown")
    assert lock.read_lock(out).state() == lock.DEAD
    StoreWriter(out).close()


def test_another_hosts_writer_is_live_until_its_heartbeat_is_stale(fake_scene, fakes, tmp_path):
    out = tmp_path / "r.zarr"
    first = _started(tmp_path, fakes, fake_scene())
    first._lock.forget()
    _write_lock(out, pid=12345, host="elsewhere")
    assert open_run(out).status == "running"
    with pytest.raises(GranflowError, match="process 12345 on elsewhere"):
        StoreWriter(out, overwrite=True)
    old = time.time() - lock.STALE_SECONDS - 60
    os.utime(lock.lock_path(out), (old, old))
    assert open_run(out).status == "stale"
    StoreWriter(out, overwrite=True).close()


def test_flushes_refresh_the_heartbeat(fake_scene, fakes, tmp_path, monkeypatch):
    monkeypatch.setattr(lock, "BEAT_AT_FLUSH_SECONDS", 0.0)
    scene = fake_scene()
    w = _started(tmp_path, fakes, scene, flush_seconds=0.0)
    old = time.time() - 100
    os.utime(lock.lock_path(w.path), (old, old))
    w.record(fakes.FakeSolver().state(scene, 0.0))
    assert lock.read_lock(w.path).age() < 50
    w.finish("complete")


def test_two_writers_taking_over_one_dead_lock_give_one_owner(tmp_path):
    dead = _dead_pid()
    for k in range(30):
        out = tmp_path / f"r{k}.zarr"
        _write_lock(out, pid=dead)
        barrier = threading.Barrier(2)
        got, refused = [], []

        def take(out=out, barrier=barrier, got=got, refused=refused):
            barrier.wait()
            try:
                got.append(StoreWriter(out))
            except GranflowError as exc:
                refused.append(str(exc))

        threads = [threading.Thread(target=take) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len(got) == 1 and len(refused) == 1, refused
        assert "still being written" in refused[0]
        got[0].close()


def test_a_store_of_an_older_granflow_is_judged_by_its_pid(fake_scene, fakes, tmp_path):
    import zarr

    out = tmp_path / "r.zarr"
    w = _started(tmp_path, fakes, fake_scene())
    w._lock.release()  # an older granflow had no lock
    g = zarr.open_group(str(out), mode="r+")
    del g.attrs["writer_token"]
    g.attrs["pid"] = _dead_pid()
    assert open_run(out).status == "killed"
    g.attrs["pid"] = os.getppid()
    assert open_run(out).status == "running"


def test_a_running_store_without_its_lock_is_stale(fake_scene, fakes, tmp_path):
    w = _started(tmp_path, fakes, fake_scene())
    lock.lock_path(w.path).unlink()
    r = open_run(w.path)
    assert r.stored_status == "running" and r.status == "stale"


def test_a_writer_dropped_without_finishing_reads_killed_in_its_own_process(
    fake_scene, fakes, tmp_path
):
    w = _started(tmp_path, fakes, fake_scene())
    path = w.path
    assert open_run(path).status == "running"
    del w
    gc.collect()
    assert open_run(path).status == "killed"


def test_a_run_that_fails_before_its_start_leaves_no_lock_and_no_store(fakes, tmp_path):
    from granflow import load_scene

    class Broken(fakes.FakeSolver):
        def run(self, scene, hooks=(), resume=None):
            raise SolverError("broken before start")

    out = tmp_path / "r.zarr"
    with pytest.raises(SolverError):
        run(load_scene("dilation", ["engine.solver=fake"]), out, progress=False, solver=Broken())
    assert not out.exists() and not lock.lock_path(out).exists()


def test_a_refused_resume_leaves_no_lock(fake_scene, tmp_path):
    out = tmp_path / "r.zarr"
    run(fake_scene(), out, progress=False)
    with pytest.raises(GranflowError, match="nothing to resume"):
        run(None, out, resume=True, progress=False)
    assert not lock.lock_path(out).exists()
    with pytest.raises(GranflowError, match="does not exist"):
        run(None, tmp_path / "no" / "where.zarr", resume=True, progress=False)
    assert not (tmp_path / "no").exists()


def test_member_writers_are_picklable_and_carry_the_root_lock(fake_scene, fakes, tmp_path):
    root = _started(tmp_path, fakes, fake_scene())
    member = pickle.loads(pickle.dumps(root.for_member(0)))
    assert member.lock_token == root.lock_token
    member.start(fakes.FakeSolver().info(fake_scene()))
    member.finish("complete")
    root.finish("complete")
    assert open_run(root.path).members[0].status == "complete"


def test_a_member_writer_after_its_root_lost_the_lock_fails(fake_scene, fakes, tmp_path):
    root = _started(tmp_path, fakes, fake_scene())
    member = root.for_member(0)
    _write_lock(root.path, pid=1, host="elsewhere")  # taken over meanwhile
    with pytest.raises(GranflowError, match="cannot be written"):
        member.start(fakes.FakeSolver().info(fake_scene()))


def test_a_lock_name_taken_by_a_folder_is_one_line_not_a_hang(tmp_path):
    out = tmp_path / "r.zarr"
    lock.lock_path(out).mkdir()
    t0 = time.monotonic()
    with pytest.raises(GranflowError, match="cannot be read") as err:
        StoreWriter(out)
    assert time.monotonic() - t0 < 2 and "\n" not in str(err.value)


def test_a_lock_file_naming_no_owner_is_taken_over_once_it_is_old(tmp_path):
    out = tmp_path / "r.zarr"
    lock.lock_path(out).write_text("not json")
    with pytest.raises(GranflowError, match="unknown writer"):
        StoreWriter(out)
    old = time.time() - lock.UNKNOWN_OWNER_SECONDS - 10
    os.utime(lock.lock_path(out), (old, old))
    StoreWriter(out).close()
    assert not lock.lock_path(out).exists()
