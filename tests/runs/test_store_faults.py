"""The run store under faults: two writers at once, kills at random moments (also in the
middle of a flush, and of a resume), a full disk, a store removed or its lock taken while it
is written, corrupt or edited stores, a plugin calling ``sys.exit``.

Table-driven: every case is a function of a scratch folder that returns when the outcome is
right and raises :class:`Outcome` (``traceback``, ``hang``, ``silent-wrong``,
``lost-records``) when it is not; a case that raises anything else counts as a traceback.
Each case is one test. Run as a script, the file measures the counts of every kind over the
whole table (the kill cases repeated ``--kills`` times), on whatever granflow is importable
(an older one through ``PYTHONPATH`` too)::

    python tests/runs/test_store_faults.py [--kills 8]

The writers that are killed, and the second writer of the two-writer cases, are forked
copies of this process (no interpreter start-up: a case takes about a second) running the
small fake solvers of ``fake_solvers.py``; the other cases run them in this process.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import shutil
import signal
import socket
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

import fake_solvers  # noqa: E402

from granflow.errors import GranflowError  # noqa: E402
from granflow.hooks import Hook  # noqa: E402

KINDS = ("traceback", "hang", "silent-wrong", "lost-records")
WAIT = 90.0  # the longest any process is waited for (a hang, not a wait)


class Outcome(Exception):
    """A case went wrong: ``kind`` (one of :data:`KINDS`) and what was seen."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


def bad(kind: str, detail: str):
    raise Outcome(kind, detail)


# ----------------------------------------------------------------------------- helpers


class _Child:
    """A forked copy of this process running ``fn(*args)`` (it starts in milliseconds: the
    imports are done), its stderr in a file; ``poll``, ``kill``, ``wait`` as a Popen's."""

    def __init__(self, tmp: Path, fn, *args):
        import multiprocessing as mp

        self.err_path = tmp / f"child-{time.monotonic_ns()}.err"
        self._proc = mp.get_context("fork").Process(
            target=_child_main, args=(str(self.err_path), fn, *args), daemon=True
        )
        self._proc.start()
        self.pid = self._proc.pid

    def poll(self):
        return self._proc.exitcode

    def kill(self):
        if self._proc.exitcode is None:
            os.kill(self.pid, signal.SIGKILL)

    def send_signal(self, sig):
        os.kill(self.pid, sig)

    def wait(self, what: str = "a process") -> int:
        self._proc.join(WAIT)
        if self._proc.exitcode is None:
            self.kill()
            self._proc.join()
            bad("hang", f"{what} did not end within {WAIT:.0f} s")
        return self._proc.exitcode

    def stderr(self) -> str:
        try:
            return self.err_path.read_text()
        except OSError:
            return ""


def _child_main(err_path: str, fn, *args) -> None:
    """(in the forked child) run ``fn``; its return value is the exit status."""
    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C as in a terminal
    code = 1
    with open(err_path, "w") as err, contextlib.redirect_stderr(err):
        try:
            code = int(fn(*args) or 0)
        except BaseException:
            import traceback

            traceback.print_exc(file=err)
        err.flush()
    os._exit(code)


def _main_at(at: float, argv) -> int:
    """``granflow.cli.main(argv)`` started at the wall time ``at``."""
    from granflow.cli import main

    time.sleep(max(0.0, at - time.time()))
    return main([str(a) for a in argv])


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _one_line(err: str, what: str) -> str:
    """The one-line error a failing command must print (else a traceback)."""
    lines = err.strip().splitlines()
    if "Traceback" in err or len(lines) != 1 or not lines[0].startswith("granflow: error: "):
        bad("traceback", f"{what} printed {err.strip()[-300:]!r}")
    return lines[0]


def _cli(argv) -> tuple[int, str, str]:
    """``granflow.cli.main(argv)`` in this process: (exit status, stdout, stderr); an
    exception escaping it is a traceback."""
    from granflow.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main([str(a) for a in argv])
    except SystemExit as exc:  # main returns its status: this is the process's own exit
        kind = "silent-wrong" if exc.code in (0, None) else "traceback"
        bad(kind, f"granflow {' '.join(map(str, argv[:2]))} ended by SystemExit({exc.code!r})")
    except BaseException as exc:
        bad("traceback", f"granflow {' '.join(map(str, argv[:2]))}: {type(exc).__name__}: {exc}")
    return rc, out.getvalue(), err.getvalue()


def _refused(argv, code: int, what: str) -> str:
    rc, _, err = _cli(argv)
    if rc == 0:
        bad("silent-wrong", f"{what} exited 0")
    line = _one_line(err, what)
    if rc != code:
        bad("silent-wrong", f"{what} exited {rc}, not {code}: {line}")
    return line


def _open(path):
    from granflow.runs.store import open_run

    return open_run(path)


def _stored_status(run) -> str:
    return str(run.attrs.get("status", ""))


def _n_records(path) -> int:
    try:
        return _open(path).series.get("strain", np.array([])).size
    except Exception:  # being created
        return 0


def _wait_records(path, n: int, proc, what: str) -> int:
    t_end = time.monotonic() + WAIT
    while time.monotonic() < t_end:
        got = _n_records(path)
        if got >= n:
            return got
        if proc.poll() is not None:
            bad("traceback", f"{what} ended ({proc.poll()}): {proc.stderr()[-300:]}")
        time.sleep(0.02)
    bad("hang", f"{what} wrote no {n} records within {WAIT:.0f} s")


def _run_endless(out) -> int:
    from granflow.runs.run import run

    try:
        run(_scene("fake-endless"), out, progress=False)
    except KeyboardInterrupt:
        return 130
    return 0


def _scene(solver="fake", *overrides):
    from granflow import load_scene

    return load_scene("dilation", [f"engine.solver={solver}", *overrides])


def _expected(scene, strains, names=("strain", "H_over_a", "phi_mean", "dt")):
    solver = fake_solvers.FakeSolver()
    return {n: np.array([solver.state(scene, s)[n] for s in strains]) for n in names}


def _same(got: dict, want: dict, n: int, what: str) -> None:
    """The first ``n`` rows of every series in ``got`` are those of ``want`` exactly."""
    for name, values in want.items():
        v = np.asarray(got[name])[:n]
        if v.size < n or np.isnan(v).any() or not np.array_equal(v, values[:n]):
            bad("silent-wrong", f"{what}: series {name} is not the run's own records")


def _interrupted_store(path, stop_after: int, solver_name="fake-slow"):
    """A store stopped by Ctrl-C after ``stop_after`` records, checkpoint every 10."""
    from granflow.runs.run import run

    class Cut(fake_solvers.SlowSolver):
        sleep = 0.0

    Cut.stop_after = stop_after
    with contextlib.suppress(KeyboardInterrupt):
        run(_scene(solver_name), path, progress=False, solver=Cut())
    return _open(path)


def _complete_store(path):
    from granflow.runs.run import run

    return run(_scene("fake"), path, progress=False)


def _set_attr(path, key, value) -> None:
    import zarr

    zarr.open_group(str(path), mode="r+").attrs[key] = value


def _damage(path: Path) -> None:
    """Cut a chunk file to half its size and put garbage in its first bytes."""
    data = path.read_bytes()
    path.write_bytes(b"\x28\xb5\x2f\xfd garbage" + data[: len(data) // 2])


def _chunk(store: Path, array: str) -> Path:
    files = [
        p for p in (store / array / "c").rglob("*") if p.is_file() and ".partial" not in p.name
    ]
    assert files, f"no chunk in {store / array}"
    return sorted(files)[0]


# ----------------------------------------------------------------------------- two writers


def case_overwrite_of_a_live_run_is_refused(tmp: Path) -> None:
    out = tmp / "X.zarr"
    a = _Child(tmp, _run_endless, out)
    try:
        seen = _wait_records(out, 5, a, "the first run")
        argv = ["run", "dilation", "--set", "engine.solver=fake", "--set",
                "protocol.J_final=0.05", "-o", out, "--overwrite", "--quiet"]  # fmt: skip
        line = _refused(argv, 2, "an --overwrite of a store another process writes")
        if str(a.pid) not in line or socket.gethostname() not in line:
            bad("silent-wrong", f"the refusal does not name the live writer: {line}")
        if a.poll() is not None:
            bad("silent-wrong", f"the first run ended ({a.poll()}) under the overwrite")
        a.send_signal(signal.SIGINT)
        rc = a.wait("the first run")
    finally:
        _stop(a)
    if rc != 130:
        bad("traceback", f"the first run exited {rc}: {a.stderr()[-300:]}")
    r = _open(out)
    if r.scene["protocol"]["J_final"] != 0.1 or _stored_status(r) != "interrupted":
        bad("silent-wrong", "the first run's store holds another scene or status")
    n = r.series["strain"].size
    if n < seen:
        bad("lost-records", f"{n} records after the first run, {seen} seen before")
    strains = fake_solvers.EndlessSolver.strains(n)
    _same(r.series, _expected(_scene("fake-endless"), strains), n, "the first run's store")


def _at_once(tmp: Path, argvs: list[list]) -> list[tuple[int, str]]:
    """Two ``granflow`` commands started at the same instant, one in a forked child and one
    here: their exit statuses and stderr."""
    at = time.time() + 0.3
    child = _Child(tmp, _main_at, at, argvs[0])
    try:
        time.sleep(max(0.0, at - time.time()))
        rc, _, err = _cli(argvs[1])
        return [(child.wait("a command started at the same instant"), child.stderr()), (rc, err)]
    finally:
        _stop(child)


SHORT = ["--set", "protocol.strain=2", "--set", "protocol.record_profiles_at=[0, 0.1, 2]"]


def case_two_runs_started_at_once_leave_one_run(tmp: Path) -> None:
    out = tmp / "X.zarr"
    base = ["run", "dilation", "--set", "engine.solver=fake-slow", *SHORT, "-o", out, "--quiet"]
    results = _at_once(tmp, [base, [*base, "--set", "protocol.J_final=0.05"]])
    codes = [rc for rc, _ in results]
    for rc, err in results:
        if rc != 0:
            _one_line(err, "the second run")
    if sorted(codes) != [0, 2]:
        bad("silent-wrong", f"two runs on one store exited {codes} (expected one 0 and one 2)")
    over = [o for o in SHORT if o != "--set"]
    winner = _scene("fake-slow", *over, *([] if codes[0] == 0 else ["protocol.J_final=0.05"]))
    r = _open(out)
    if _stored_status(r) != "complete" or r.scene["protocol"]["J_final"] != winner.protocol.J_final:
        bad("silent-wrong", "the store is not the run that exited 0")
    strains = fake_solvers.record_strains(winner)
    if r.series["strain"].size != len(strains):
        bad("silent-wrong", f"{r.series['strain'].size} records, the run made {len(strains)}")
    _same(r.series, _expected(winner, strains), len(strains), "the winner's store")


def case_two_resumes_at_once_leave_one_resumed_run(tmp: Path) -> None:
    out = tmp / "X.zarr"
    _interrupted_store(out, 25)
    argv = ["run", "--resume", out, "--quiet"]
    results = _at_once(tmp, [argv, argv])
    codes = [rc for rc, _ in results]
    for rc, err in results:
        if rc != 0:
            _one_line(err, "the second resume")
    if sorted(codes) != [0, 2]:
        bad("silent-wrong", f"two resumes of one store exited {codes} (expected one 0, one 2)")
    r = _open(out)
    scene = _scene("fake-slow")
    strains = fake_solvers.record_strains(scene)
    if _stored_status(r) != "complete" or r.attrs.get("resumed") != 1:
        bad("silent-wrong", f"resumed {r.attrs.get('resumed')} times, {_stored_status(r)}")
    if r.series["strain"].size != len(strains):
        bad("silent-wrong", f"{r.series['strain'].size} records, the run made {len(strains)}")
    _same(r.series, _expected(scene, strains), len(strains), "the resumed store")


# ----------------------------------------------------------------------------- kills


def case_a_sigkill_leaves_a_store_that_says_killed(tmp: Path) -> None:
    out = tmp / "X.zarr"
    proc = _Child(tmp, _run_endless, out)
    try:
        _wait_records(out, 5, proc, "the run")
        proc.kill()
        proc.wait("the killed run")
    finally:
        _stop(proc)
    r = _open(out)
    if _stored_status(r) != "running":
        bad("silent-wrong", f"a killed run stored {_stored_status(r)!r}")
    if r.status != "killed":
        bad("silent-wrong", f"a killed run reads {r.status!r}, not 'killed'")
    from granflow.cli import summary

    if "killed" not in summary([r]):
        bad("silent-wrong", "the summary table does not say the run was killed")


def case_kill_during_flushes_leaves_whole_rows_for_every_reader(tmp: Path, rng=None) -> None:
    """A writer that flushes at every record (a profile every 10), SIGKILLed at a random
    moment: every reader sees whole rows, the run's own values, nothing lost."""
    rng = rng or random.Random()
    out = tmp / "X.zarr"
    proc = _Child(tmp, fake_solvers.write_endless, out)
    try:
        seen = _wait_records(out, 12, proc, "the writer")
        time.sleep(rng.uniform(0.0, 0.2))
        proc.kill()
        proc.wait("the killed writer")
    finally:
        _stop(proc)
    scene = _scene("fake-endless")
    r = _open(out)
    n = r.series["strain"].size
    if n < seen:
        bad("lost-records", f"{n} records after the kill, {seen} seen before it")
    if len({v.size for v in r.series.values()}) != 1:
        bad("silent-wrong", "open_run: series of unequal lengths")
    want = _expected(scene, fake_solvers.EndlessSolver.strains(n + 1))
    _same(r.series, want, n, "open_run")
    k = r.profiles["strain"].size
    prof_strains = [(10 * j + 9) * 0.01 for j in range(k)]
    if not np.array_equal(r.profiles["strain"], prof_strains) or np.isnan(r.profiles["phi"]).any():
        bad("silent-wrong", "open_run: profiles are not the run's own")
    xr = pytest.importorskip("xarray")
    for group in ("series", "profiles"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = xr.open_zarr(out, group=group).load()
        except Exception as exc:
            bad("traceback", f"xarray.open_zarr(group={group!r}): {type(exc).__name__}: {exc}")
        if group == "series":
            m = ds.sizes["strain"]
            if m < n:
                bad("lost-records", f"xarray reads {m} records, open_run {n}")
            _same({name: ds[name].values for name in want}, want, m, "xarray.open_zarr")
        elif np.isnan(ds["phi"].values).any():
            bad("silent-wrong", "xarray.open_zarr: a NaN profile row")
    # a reader of every array's own metadata (no consolidated metadata): whole rows
    import zarr

    g = zarr.open_group(str(out), mode="r", use_consolidated=False)
    for name, values in want.items():
        v = g["series"][name][...]
        if v.size < n or np.isnan(v).any() or not np.array_equal(v, values[: v.size]):
            bad("silent-wrong", f"zarr (each array's metadata): series {name} has a torn row")


def _plain_reader_torn(out: Path) -> bool:
    """Whether ``xarray.open_zarr(consolidated=False)`` finds unequal series lengths."""
    import xarray as xr

    try:
        xr.open_zarr(out, group="series", consolidated=False)
    except ValueError as exc:
        return "conflicting sizes" in str(exc)
    return False


def case_a_killed_resume_keeps_every_committed_record(tmp: Path) -> None:
    out = tmp / "X.zarr"
    before = _interrupted_store(out, 38)  # 38 records committed, the checkpoint at 30
    committed = before.series["strain"].size
    proc = _Child(tmp, _main_at, 0.0, ["run", "--resume", out, "--quiet"])
    try:
        t_end = time.monotonic() + WAIT
        while _open(out).attrs.get("resumed") != 1:  # the resume has taken the store
            if proc.poll() is not None or time.monotonic() > t_end:
                bad("hang", f"the resume did not start: {proc.stderr()[-300:]}")
            time.sleep(0.005)
        proc.kill()
        proc.wait("the killed resume")
    finally:
        _stop(proc)
    r = _open(out)
    n = r.series["strain"].size
    if n < committed:
        bad("lost-records", f"a killed resume left {n} of the {committed} committed records")
    scene = _scene("fake-slow")
    _same(r.series, _expected(scene, fake_solvers.record_strains(scene)), n, "after the kill")


def case_an_interrupted_resume_keeps_every_committed_record(tmp: Path) -> None:
    from granflow.runs.run import run

    out = tmp / "X.zarr"
    before = _interrupted_store(out, 38)
    committed = before.series["strain"].size

    class StopsAtOnce(fake_solvers.SlowSolver):
        sleep = 0.0
        stop_after = 31  # the first record after the checkpoint at 30

    with contextlib.suppress(KeyboardInterrupt):
        run(None, out, resume=True, progress=False, solver=StopsAtOnce())
    r = _open(out)
    n = r.series["strain"].size
    if n < committed:
        bad("lost-records", f"an interrupted resume left {n} of the {committed} records")
    scene = _scene("fake-slow")
    _same(r.series, _expected(scene, fake_solvers.record_strains(scene)), n, "after the resume")


# ----------------------------------------------------------------------------- lost stores


class _AtRecord(Hook):
    """A hook that calls ``action`` at its ``n``-th record (after the store writer)."""

    def __init__(self, n, action):
        self.n, self.action, self.k = n, action, 0

    def record(self, rec):
        self.k += 1
        if self.k == self.n:
            self.action()


def _run_with(tmp: Path, action, n=10):
    from granflow.runs.run import run

    out = tmp / "X.zarr"
    try:
        run(_scene("fake"), out, progress=False, hooks=[_AtRecord(n, action)])
    except GranflowError as exc:
        return out, str(exc)
    except Exception as exc:
        bad("traceback", f"{type(exc).__name__}: {exc}")
    return out, None


def case_a_store_removed_while_written_fails_the_run(tmp: Path) -> None:
    _, err = _run_with(tmp, lambda: shutil.rmtree(tmp / "X.zarr"))
    if err is None:
        bad("silent-wrong", "the run ended as complete on a store removed under it")
    if "removed" not in err:
        bad("silent-wrong", f"the error does not say what happened: {err}")


def case_a_writer_whose_lock_was_taken_fails_and_writes_no_more(tmp: Path) -> None:
    lock = tmp / "X.zarr.lock"

    def take():  # another writer took the store over (as if this one had been judged dead)
        lock.unlink(missing_ok=True)
        lock.write_text(json.dumps({"pid": 1, "host": "elsewhere", "token": "other"}))

    out, err = _run_with(tmp, take)
    if err is None:
        bad("silent-wrong", "the run ended as complete after its store was taken over")
    r = _open(out)
    if _stored_status(r) != "running":
        bad("silent-wrong", f"the writer wrote its status {_stored_status(r)!r} after losing")
    if json.loads(lock.read_text())["token"] != "other":
        bad("silent-wrong", "the writer removed the new owner's lock")


def case_a_full_disk_fails_the_run_and_the_store_does_not_say_running(tmp: Path) -> None:
    """The disk fills up at the 10th record: every write from then on fails (ENOSPC)."""
    import errno

    from zarr.storage import _local

    full = []

    class FillsTheDisk(fake_solvers.FakeSolver):
        name = "fake-fills-the-disk"

        def state(self, scene, s):
            if s >= 0.01:
                full.append(True)
            return super().state(scene, s)

    def failing(fn):
        def wrapper(*args, **kwargs):
            if full:
                raise OSError(errno.ENOSPC, "No space left on device")
            return fn(*args, **kwargs)

        return wrapper

    patched = [(_local, "_put")]
    with contextlib.suppress(ImportError, AttributeError):
        from granflow.runs import writer

        patched.append((writer._Committer, "_tmp"))  # (the writer's own metadata files)
    saved = [(obj, name, getattr(obj, name)) for obj, name in patched]
    fake_solvers.FAKES[FillsTheDisk.name] = FillsTheDisk
    out = tmp / "X.zarr"
    try:
        for obj, name, fn in saved:
            setattr(obj, name, failing(fn))
        argv = ["run", "dilation", "--set", f"engine.solver={FillsTheDisk.name}", "-o", out]
        _refused([*argv, "--quiet"], 2, "a run on a full disk")
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)
        fake_solvers.FAKES.pop(FillsTheDisk.name)
    r = _open(out)
    if r.status == "running":
        bad("silent-wrong", "after a full disk the store reads 'running' with no writer left")


class _QuickCheckpoints(fake_solvers.SlowSolver):
    """52 records at once, a checkpoint (two arrays and a scalar) every 10."""

    sleep = 0.0


def _run_killed_while_a_checkpoint_slot_is_deleted(out) -> int:
    """(in a forked child) a run SIGKILLed in the middle of its first deletion of the old
    checkpoint slot (the third checkpoint), after the slot's ``zarr.json`` and one of its
    arrays are gone: what ``shutil.rmtree``, file by file, leaves of it at that moment."""
    from granflow.runs.run import run

    real = shutil.rmtree

    def cut(path, *args, **kwargs):
        p = Path(path)
        if p.parent.name == "checkpoint":
            (p / "zarr.json").unlink()
            real(p / "strain")
            os.kill(os.getpid(), signal.SIGKILL)
        return real(path, *args, **kwargs)

    shutil.rmtree = cut
    run(_scene("fake-slow"), out, progress=False, solver=_QuickCheckpoints())
    return 0


def case_kill_while_an_old_checkpoint_slot_is_deleted_resumes(tmp: Path) -> None:
    from granflow.runs.run import run
    from granflow.runs.store import read_checkpoint

    out = tmp / "X.zarr"
    child = _Child(tmp, _run_killed_while_a_checkpoint_slot_is_deleted, out)
    try:
        rc = child.wait("the run killed in a checkpoint")
    finally:
        _stop(child)
    if rc != -signal.SIGKILL:
        bad("silent-wrong", f"the run was not killed in its checkpoint ({rc}): {child.stderr()}")
    slot = out / "checkpoint" / "a"
    if (slot / "zarr.json").exists() or not (slot / "positions").exists():
        bad("silent-wrong", "the kill did not leave a half-deleted checkpoint slot")
    scene = _scene("fake-slow")
    try:
        r = run(scene, out, resume=True, progress=False, solver=_QuickCheckpoints())
    except Exception as exc:
        bad("traceback", f"the resume after the kill: {type(exc).__name__}: {exc}")
    if _stored_status(r) != "complete":
        bad("silent-wrong", f"the resumed run ended {_stored_status(r)!r}: {r.attrs['message']}")
    strains = fake_solvers.record_strains(scene)
    _same(_open(out).series, _expected(scene, strains), len(strains), "the resumed run")
    import zarr

    ck = read_checkpoint(zarr.open_group(str(out), mode="r"))
    if ck is None or ck["next_record"] != 50 or ck["positions"][-1] != strains[49]:
        bad("silent-wrong", f"the last checkpoint is not the one at record 50: {ck}")


# ----------------------------------------------------------------------------- corrupt stores


def case_a_truncated_series_chunk_is_one_line_on_open_and_plot(tmp: Path) -> None:
    out = tmp / "X.zarr"
    _complete_store(out)
    _damage(_chunk(out, "series/H_over_a"))
    try:
        _open(out).series  # noqa: B018
    except GranflowError as exc:
        if "\n" in str(exc):
            bad("traceback", f"a multi-line error: {exc}")
    except Exception as exc:
        bad("traceback", f"open_run(...).series: {type(exc).__name__}: {exc}")
    else:
        bad("silent-wrong", "a corrupt chunk was read without an error")
    line = _refused(["plot", out, "-o", tmp / "f.png"], 2, "granflow plot")
    if "series/H_over_a" not in line:
        bad("silent-wrong", f"the error does not name the array: {line}")


def case_a_truncated_metadata_file_is_one_line_on_plot(tmp: Path) -> None:
    out = tmp / "X.zarr"
    _complete_store(out)
    for meta in (out / "series" / "zarr.json", out / "series" / "strain" / "zarr.json"):
        meta.write_bytes(meta.read_bytes()[:40])
    _refused(["plot", out, "-o", tmp / "f.png"], 2, "granflow plot")


def case_a_scene_that_is_not_a_table_is_one_line(tmp: Path) -> None:
    out = tmp / "X.zarr"
    _interrupted_store(out, 25)
    for scene in ("dilation", [1, 2], 3):
        _set_attr(out, "scene", scene)
        _refused(["plot", out, "-o", tmp / "f.png"], 2, "granflow plot")
        _refused(["run", "--resume", out, "--quiet"], 2, "granflow run --resume")


def _resume_refused(tmp: Path, damage, what: str) -> None:
    out = tmp / "X.zarr"
    _interrupted_store(out, 25)
    damage(out)
    _refused(["run", "--resume", out, "--quiet"], 2, what)
    try:
        status = json.loads((out / "zarr.json").read_text())["attributes"]["status"]
    except (OSError, ValueError, KeyError):
        status = "?"
    if status == "complete":
        bad("silent-wrong", f"{what}: the refused store was marked complete")


def case_resume_of_a_store_with_a_truncated_series_chunk_is_refused(tmp: Path) -> None:
    _resume_refused(tmp, lambda out: _damage(_chunk(out, "series/phi_mean")), "resume")


def case_resume_of_a_store_with_a_corrupt_profile_chunk_is_refused(tmp: Path) -> None:
    _resume_refused(tmp, lambda out: _damage(_chunk(out, "profiles/phi")), "resume")


def case_resume_of_an_edited_scene_is_refused(tmp: Path) -> None:
    for key, value in (("J_final", 0.05), ("strain", 5.0)):
        (tmp / key).mkdir()

        def edit(out, key=key, value=value):
            scene = _open(out).scene
            scene["protocol"] = {**scene["protocol"], key: value}
            _set_attr(out, "scene", scene)

        _resume_refused(tmp / key, edit, f"resume of a store with protocol.{key} edited")


def case_resume_of_a_store_without_series_is_refused(tmp: Path) -> None:
    _resume_refused(tmp, lambda out: shutil.rmtree(out / "series"), "resume without series/")


def case_a_plugin_calling_sys_exit_fails_the_run(tmp: Path) -> None:
    out = tmp / "X.zarr"
    argv = ["run", "dilation", "--set", "engine.solver=fake-exiting", "-o", out, "--quiet"]
    line = _refused(argv, 3, "a run whose plugin called sys.exit(0)")
    if "SystemExit" not in line:
        bad("silent-wrong", f"the error does not say what the plugin did: {line}")
    if _stored_status(_open(out)) != "failed":
        bad("silent-wrong", "the store of a run stopped by sys.exit is not failed")


CASES = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}
KILL_CASES = ("kill_during_flushes_leaves_whole_rows_for_every_reader",)


# ----------------------------------------------------------------------------- the tests


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    fake_solvers.register(monkeypatch)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _check(name, tmp, **kwargs) -> None:
    try:
        CASES[name](tmp, **kwargs)
    except Outcome as exc:
        pytest.fail(f"{name}: {exc}")


@pytest.mark.parametrize("name", [n for n in CASES if n not in KILL_CASES])
def test_fault(name, scratch):
    _check(name, scratch)


@pytest.mark.parametrize("seed", range(3))
def test_kill_during_flushes(seed, scratch):
    _check(KILL_CASES[0], scratch, rng=random.Random(seed))


@pytest.mark.slow
def test_kills_at_random_moments_during_flushes(scratch, full_checks):
    """More kills at random moments of a writer that flushes without pause (40 with
    GRANFLOW_FULL=1, else 4)."""
    n = 40 if full_checks else 4
    rng = random.Random(20261217)
    for k in range(n):
        tmp = scratch / f"kill-{k}"
        tmp.mkdir()
        _check(KILL_CASES[0], tmp, rng=rng)


# ----------------------------------------------------------------------------- measuring


def measure(kills: int = 8) -> dict[str, dict[str, int]]:
    """Run every case (the kill cases ``kills`` times) and count the outcomes."""
    import tempfile

    fake_solvers.register()
    counts: dict[str, dict[str, int]] = {}
    torn = 0
    rng = random.Random(20261217)
    with tempfile.TemporaryDirectory() as d:
        for name, fn in CASES.items():
            runs = kills if name in KILL_CASES else 1
            c = counts.setdefault(name, {k: 0 for k in ("ok", *KINDS)})
            for k in range(runs):
                tmp = Path(d) / f"{name}-{k}"
                tmp.mkdir()
                t0 = time.monotonic()
                try:
                    kwargs = {"rng": rng} if name in KILL_CASES else {}
                    fn(tmp, **kwargs)
                    kind, detail = "ok", ""
                except Outcome as exc:
                    kind, detail = exc.kind, exc.detail
                except Exception as exc:
                    kind, detail = "traceback", f"{type(exc).__name__}: {exc}"
                if name in KILL_CASES and (tmp / "X.zarr").exists():
                    with contextlib.suppress(Exception):
                        torn += _plain_reader_torn(tmp / "X.zarr")
                c[kind] += 1
                dt = time.monotonic() - t0
                print(f"{kind:13s} {dt:5.1f} s  {name}  {detail[:150]}", flush=True)
    counts["(xarray consolidated=False torn shapes)"] = {"ok": kills - torn, "traceback": torn}
    return counts


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=8)
    args = ap.parse_args()
    counts = measure(args.kills)
    total = {k: sum(c[k] for n, c in counts.items() if not n.startswith("(")) for k in KINDS}
    print(f"\n{'case':64s}  ok  " + "  ".join(KINDS))
    for name, c in counts.items():
        cells = "  ".join(f"{c.get(k, 0):{len(k)}d}" for k in KINDS)
        print(f"{name:64s} {c.get('ok', 0):3d}  {cells}")
    print("total: " + ", ".join(f"{k} {v}" for k, v in total.items()))
