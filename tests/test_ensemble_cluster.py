"""The ensemble path on a real dask.distributed cluster: a scheduler and two workers started
by the test as processes (``python -m distributed.cli.dask_scheduler`` / ``dask_worker``, a
worker being a nanny and its child), the sweep's driver in this process.

- a member that raises fails alone, with its error, on whichever worker ran it;
- a worker's child killed with SIGKILL in the middle of a particle member: the scheduler
  reruns the task elsewhere, the member continues from its last checkpoint to the very
  trajectory of an unbroken run, once (no duplicate, nothing half-written), and running the
  same sweep again runs nothing;
- the ``client`` transport: members come back through dask and the driver writes them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import granflow  # noqa: E402
from granflow.runs.ensemble import sweep  # noqa: E402
from granflow.runs.sweep import product  # noqa: E402

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from ensemble_fakes import TINY, FlakySolver, particle_scene  # noqa: E402
from test_ensemble import _attrs, _running_member_with_a_checkpoint, _wait_for  # noqa: E402


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``(scheduler_file, client)`` of a scheduler and two single-thread workers."""
    d = tmp_path_factory.mktemp("cluster")
    sched_file = d / "scheduler.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(HERE), env.get("PYTHONPATH", "")) if p)
    env["DASK_DISTRIBUTED__WORKER__DAEMON"] = "False"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--port",
                "0",
                "--scheduler-file",
                str(sched_file),
                "--no-dashboard",
            ],
            **quiet,
        )
    ]
    client = None
    try:
        _wait_for(sched_file.exists, 60, "the scheduler file")
        for n in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "distributed.cli.dask_worker",
                        "--scheduler-file",
                        str(sched_file),
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--name",
                        f"w{n}",
                    ],
                    **quiet,
                )
            )
        client = distributed.Client(scheduler_file=str(sched_file), timeout="30s")
        client.wait_for_workers(2, timeout=120)
        yield sched_file, client
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def test_on_a_cluster_a_member_that_raises_fails_alone_with_its_error(cluster, tmp_path):
    sched_file, _ = cluster
    tiny = granflow.load_scene("dilation", TINY)
    out = tmp_path / "flaky.zarr"
    pts = product({"layer.height_over_a": [5, 13, 10, 8]})
    res = sweep(tiny, pts, out, client=str(sched_file), progress=False, solver=FlakySolver())
    assert [p.status for p in res] == ["complete", "failed", "complete", "complete"]
    assert "ZeroDivisionError: a plugin divided by zero" in res[1].error
    assert all(e["worker"].startswith("tcp://") for e in res.manifest)
    ds = res.to_dataset()
    assert ds["n_members"].values.tolist() == [1, 0, 1, 1]
    alone = granflow.run(tiny.with_overrides(pts[2]), progress=False)
    assert np.array_equal(res[2].run.series["H_over_a"], alone.series["H_over_a"])


def test_a_worker_killed_mid_member_has_its_member_rerun_elsewhere_from_its_checkpoint(
    cluster, tmp_path
):
    from granflow.hooks import MemoryHook
    from granflow.particles.solver import ParticleSolver

    _, client = cluster
    scene = particle_scene()
    out = tmp_path / "kill.zarr"
    killed = {}

    def killer():
        try:
            i, k, pid = _wait_for(lambda: _running_member_with_a_checkpoint(out), 180, "a member")
        except AssertionError:
            return
        os.kill(pid, signal.SIGKILL)  # the worker's child: a crash the scheduler sees
        killed.update(point=i, member=k, pid=pid)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    pts = [{"protocol.J_final": 1e-2}, {"protocol.J_final": 2e-2}]
    res = sweep(scene, pts, out, client=client, realizations=2, progress=False)
    t.join(5)
    assert killed, "no member was found running with a checkpoint"
    assert res.stored_status == "complete" and res.counts()["complete"] == 4
    e = next(
        e for e in res.manifest if (e["point"], e["member"]) == (killed["point"], killed["member"])
    )
    assert e["resumed"] and e["attempts"] == 2
    assert f"pid {killed['pid']}" in e["restarted_after"]
    member = granflow.open_run(out / "points" / str(killed["point"])).members[killed["member"]]
    assert member.attrs["resumed"] == 1 and member.attrs["pid"] != killed["pid"]
    alone = MemoryHook()
    sc = scene.with_overrides({**pts[killed["point"]], "particles.realizations": 2})
    ParticleSolver().run(sc, [alone], member=killed["member"])
    for name in ("strain", "H_over_a", "Pp_bottom_over_Pext", "phi_mean"):
        assert np.array_equal(member.series[name], alone.series[name]), name
    assert np.array_equal(
        member.profiles["phi"][-1][: len(alone.profiles[-1].phi)], alone.profiles[-1].phi
    )
    # the nanny restarted the killed worker; the same sweep again runs nothing
    client.wait_for_workers(2, timeout=120)
    stamps = {(e["point"], e["member"]): e["finished"] for e in res.manifest}
    again = sweep(scene, pts, out, client=client, realizations=2, progress=False)
    assert again.stored_status == "complete"
    assert {(e["point"], e["member"]): e["finished"] for e in again.manifest} == stamps


def test_the_client_transport_sends_members_back_and_the_driver_writes_them(cluster, tmp_path):
    sched_file, _ = cluster
    tiny = granflow.load_scene("dilation", TINY)
    out = tmp_path / "client.zarr"
    res = sweep(
        tiny,
        product({"layer.height_over_a": [5, 10]}),
        out,
        client=str(sched_file),
        transport="client",
        progress=False,
    )
    assert res.stored_status == "complete"
    for i in (0, 1):
        member = out / "points" / str(i) / "members" / "0"
        assert _attrs(member)["pid"] == os.getpid()  # written here, not on the worker
        assert res.manifest[i]["worker"].startswith("tcp://")
    alone = granflow.run(tiny.with_overrides({"layer.height_over_a": 10}), progress=False)
    assert np.array_equal(res[1].run.series["H_over_a"], alone.series["H_over_a"])
