"""One ensemble path: realisations of a run and parameter sweeps, on local processes or a
dask.distributed cluster, resumable, with nothing lost.

A *member* is one run of one scene: realisation ``k`` (seed ``particles.seed + k``) of point
``i`` of a sweep, or realisation ``k`` of a single run with ``particles.realizations > 1``.
Members are tasks; an *executor* runs them and reports each one's outcome as it ends:

- ``inline``: one after the other in this process (``workers=1``);
- ``threads``: threads of this process (a run's realisations with ``engine.workers``: the
  particle kernels run without the GIL);
- ``processes``: local worker processes started here (``workers=N``; the embedded default,
  no dependency beyond granflow's own); a worker process that dies (SIGKILL, out of memory)
  is replaced and its member run again, at most :data:`MAX_ATTEMPTS` times;
- ``dask``: an existing dask.distributed cluster (``client=``, ``granflow sweep
  --scheduler``; ``pip install granflow[dask]``); the scheduler reruns the task of a worker
  that died (up to its ``allowed-failures``).

The driver loop (:func:`drive`) is the same for all: outcomes as members end, a progress bar
over members with an ETA, Ctrl-C (or SIGTERM) asks every running member to stop at its next
step-loop return (a member then ends ``interrupted`` with everything it recorded and its last
checkpoint), members not started do not start, and what finished is kept.

Sweep store (schema ``granflow-sweep/1``, zarr v3; :func:`sweep` writes it, :func:`open_sweep`
reads it)::

    SWEEP.zarr/                 attrs: schema, granflow_version, scene (the base scene,
                                resolved), axes ({key: [values]} of a grid, else {}), points
                                ([{key: value}] per point), realizations, sweep_digest, status,
                                message, started, finished, manifest (below), counts
      points/<i>/               a granflow-run/1 store of point i (attrs: its resolved scene,
                                overrides, status): members/<k>/ one run store per member,
                                series/ + series_stderr/, profiles/ + profiles_stderr/ the
                                mean and standard error over its complete members
    SWEEP.zarr.lock             the driver's lock while a driver runs the sweep
    SWEEP.zarr.leases/          <i>.<k>.lease while member (i, k) is being written

The manifest is a list with one entry per member: ``point``, ``member``, ``overrides``,
``status`` (``pending``: not run yet, ``complete``, ``failed``, ``interrupted``: stopped
or its writer gone, to be continued),
``message`` (the error of a failed member), ``started``, ``finished``, ``seconds``,
``worker``, ``host``, ``pid``, ``attempts`` (starts of its task over all invocations),
``resumed`` (whether its last start continued from a checkpoint) and ``restarted_after``
(who ran it before and died). It is written by the driver alone, as members end (the root's
``zarr.json`` replaced atomically).

Who writes what: the driver holds the sweep's lock and writes everything outside the members'
groups; a member's group ``points/<i>/members/<k>/`` is written by one task at a time, the
holder of its lease (a file with its pid, host and a heartbeat every
:data:`LEASE_BEAT_SECONDS`, taken over when its holder is dead, on this host, or has not
beaten for :data:`LEASE_STALE_SECONDS`, on another), and its writer stops writing when the
sweep's lock or its lease is no longer its own. So a member is never written twice at once,
and a member whose writer died reads ``running`` until it is run again.

Transport (what a cluster needs):

- ``store`` (the default with a store, the common case on clusters): members write their
  own groups, so the store must be on a file system that the driver and every worker see at
  the same path (NFS, Lustre, GPFS, BeeGFS; checked on every worker before anything is
  submitted). Particle members checkpoint into their group (``engine.checkpoint_every``,
  ``engine.checkpoint_wall``) and a rerun continues from the last checkpoint bit-for-bit.
- ``client``: members run in memory and are sent back through dask to the driver, which
  writes them; no shared file system is needed, and a member rerun after its worker died
  starts from its beginning (no checkpoints leave the worker).

Resume: running the same sweep again (same scene, points and realisations, checked by
``sweep_digest``) runs only the members that are not ``complete`` (missing, failed,
interrupted, or left ``running`` by a dead writer; a particle member with a checkpoint
continues from it).

Statistics (:func:`mean_stderr`, :func:`align_series`, :func:`member_statistics`): the mean and
the standard error ``std(ddof=1)/sqrt(n)`` over the complete members of a point, series on
the strains of the shortest member, profiles at the profile strains every member has, each
interpolated onto the first member's ``y_over_a``.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import os
import secrets
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from granflow.errors import GranflowError
from granflow.executors import STOP_GRACE_SECONDS, InlineExecutor, Task, died, drive
from granflow.hooks import Hook, Hooks, MemoryHook
from granflow.runs import lock as _lock
from granflow.runs.store import (
    PROFILE_FIELDS,
    Run,
    StoreError,
    _create_series,
    _json,
    _member_keys,
    _now,
    _version,
    external_pressure,
    read_checkpoint,
    scene_digest,
)
from granflow.runs.writer import StoreWriter

SCHEMA = "granflow-sweep/1"
RUN_SCHEMA = "granflow-run/1"
#: starts of a member whose local worker process died before it is reported failed
MAX_ATTEMPTS = 3
#: a lease's heartbeat (seconds) and the age after which another host's lease is stale
LEASE_BEAT_SECONDS = 10.0
LEASE_STALE_SECONDS = 60.0
#: how long a member waits for a live lease holder to let go (seconds)
LEASE_WAIT_SECONDS = LEASE_STALE_SECONDS + 2 * LEASE_BEAT_SECONDS
MANIFEST_STATUSES = ("pending", "complete", "failed", "interrupted")


# ============================================================================ statistics


def mean_stderr(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error ``std(ddof=1)/sqrt(n)`` over axis 0, ignoring NaN (NaN where
    undefined: no finite value for the mean, fewer than two for the error)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    n = ok.sum(axis=0)
    filled = np.where(ok, x, 0.0)
    mean = np.full(x.shape[1:], np.nan)
    np.divide(filled.sum(axis=0), n, out=mean, where=n > 0)
    dev = np.where(ok, x - np.where(np.isfinite(mean), mean, 0.0), 0.0)
    var = np.full(x.shape[1:], np.nan)
    np.divide((dev**2).sum(axis=0), n - 1, out=var, where=n > 1)
    stderr = np.full(x.shape[1:], np.nan)
    np.divide(np.sqrt(np.where(n > 1, var, 0.0)), np.sqrt(n), out=stderr, where=n > 1)
    return mean, stderr


def align_series(
    members: Sequence[Mapping[str, np.ndarray]], names: Iterable[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """``(strain, {name: [member, record]})``: member series on the strains of the shortest
    member (members whose strains agree with it to 1e-9 are taken as they are, others are
    interpolated linearly in strain). None when a member has no record."""
    lengths = [len(m.get("strain", ())) for m in members]
    if not members or min(lengths) == 0:
        return None
    ref = np.asarray(members[int(np.argmin(lengths))]["strain"], dtype=float)
    n = ref.size
    stacked = {}
    for name in names:
        rows = []
        for m in members:
            values = m.get(name)
            if values is None:
                rows.append(np.full(n, np.nan))
                continue
            s = np.asarray(m["strain"], dtype=float)
            if np.allclose(s[:n], ref, rtol=1e-9, atol=1e-12):
                rows.append(np.asarray(values[:n], dtype=float))
            elif np.all(np.diff(s) >= 0):
                rows.append(np.interp(ref, s, values))
            else:
                rows.append(np.full(n, np.nan))
        stacked[name] = np.vstack(rows)
    return ref, stacked


def _profile_statistics(profs: Sequence[Mapping[str, np.ndarray]]):
    """``(strain, y_over_a, {field: mean}, {field: stderr})`` of member profiles at the
    profile strains every member has, or None."""
    if not profs or any(not p or p["strain"].size == 0 for p in profs):
        return None
    common = [
        s for s in profs[0]["strain"] if all(np.any(np.isclose(p["strain"], s)) for p in profs)
    ]
    if not common:
        return None
    y0 = profs[0]["y_over_a"]
    ys, means, errs = [], {f: [] for f in PROFILE_FIELDS[1:]}, {f: [] for f in PROFILE_FIELDS[1:]}
    for s in common:
        y = y0[int(np.argmin(np.abs(profs[0]["strain"] - s)))]
        stack: dict[str, list[np.ndarray]] = {f: [] for f in means}
        for p in profs:
            k = int(np.argmin(np.abs(p["strain"] - s)))
            yk = p["y_over_a"][k]
            ok = np.isfinite(yk)
            for f in stack:
                if ok.sum() < 2:
                    stack[f].append(np.full(y.shape, np.nan))
                    continue
                yy, vv = yk[ok], p[f][k][ok]
                order = np.argsort(yy)
                inside = np.interp(y, yy[order], vv[order], left=np.nan, right=np.nan)
                stack[f].append(np.where(np.isfinite(y), inside, np.nan))
        ys.append(y)
        for f in stack:
            m, e = mean_stderr(np.vstack(stack[f]))
            means[f].append(m)
            errs[f].append(e)
    return (
        np.asarray(common, dtype=float),
        np.vstack(ys),
        {f: np.vstack(v) for f, v in means.items()},
        {f: np.vstack(v) for f, v in errs.items()},
    )


@attrs.frozen
class MemberStatistics:
    """The mean and standard error over members: ``series`` / ``series_stderr`` on
    ``series["strain"]``; ``profiles`` (``strain``, ``y_over_a``, ``phi``, ``Pp_over_Pext``)
    and ``profiles_stderr``; ``n`` members."""

    n: int
    series: dict[str, np.ndarray]
    series_stderr: dict[str, np.ndarray]
    profiles: dict[str, np.ndarray]
    profiles_stderr: dict[str, np.ndarray]
    units: dict[str, str]


def member_statistics(runs: Sequence[Run]) -> MemberStatistics | None:
    """Realisation statistics of ``runs`` (members with records; None when there is none)."""
    runs = [r for r in runs if r.series and len(r.series.get("strain", ())) > 0]
    if not runs:
        return None
    names = [n for n in runs[0].series if n != "strain"]
    aligned = align_series([r.series for r in runs], names)
    if aligned is None:
        return None
    ref, stacked = aligned
    series, stderr = {"strain": ref}, {"strain": ref}
    for name in names:
        series[name], stderr[name] = mean_stderr(stacked[name])
    profiles: dict[str, np.ndarray] = {}
    profiles_stderr: dict[str, np.ndarray] = {}
    prof = _profile_statistics([r.profiles for r in runs])
    if prof is not None:
        strain, y, means, errs = prof
        profiles = {"strain": strain, "y_over_a": y, **means}
        profiles_stderr = {"strain": strain, **errs}
    return MemberStatistics(len(runs), series, stderr, profiles, profiles_stderr, runs[0].units)


def _write_statistics(g, stats: MemberStatistics) -> None:
    """Write ``series/``, ``series_stderr/``, ``profiles/``, ``profiles_stderr/`` of a point
    group (the layout of a realisations store, :func:`granflow.runs.writer.write_member_mean`)."""
    from granflow.runs.store import PROFILE_DIMS, array_attrs
    from granflow.runs.writer import _consolidate

    for name in ("series", "series_stderr", "profiles", "profiles_stderr"):
        if name in g:
            del g[name]
    for group_name, values in (("series", stats.series), ("series_stderr", stats.series_stderr)):
        sg = g.create_group(group_name)
        for name, v in values.items():
            if group_name == "series_stderr" and name == "strain":
                continue
            arr = _create_series(sg, name, stats.units.get(name, "dimensionless"))
            arr.resize(v.shape)
            arr[:] = v
        _consolidate(sg)
    for group_name, values in (
        ("profiles", stats.profiles),
        ("profiles_stderr", stats.profiles_stderr),
    ):
        if not values:
            continue
        pg = g.create_group(group_name)
        for name, v in values.items():
            arr = pg.create_array(
                name,
                shape=v.shape,
                dtype="f8",
                fill_value=np.nan,
                dimension_names=PROFILE_DIMS[: v.ndim],
                attributes=array_attrs(name, "dimensionless"),
            )
            arr[...] = v
        _consolidate(pg)


# ============================================================================ leases


def _lease_state(info: _lock.LockInfo) -> str:
    """``live``, ``dead`` or ``stale`` of a member's lease (a short heartbeat, unlike a run
    store's lock: a member rerun on another host waits at most about a minute)."""
    data = info.data
    pid = data.get("pid")
    if info.host == _lock.host_name() and isinstance(pid, int):
        boot = data.get("boot_id")
        if boot and _lock._boot_id() and boot != _lock._boot_id():
            return _lock.DEAD
        if pid == os.getpid():
            return _lock.LIVE if info.token in _HELD_LEASES else _lock.DEAD
        if not _lock.pid_alive(pid):
            return _lock.DEAD
        ticks = data.get("start_ticks")
        now = _lock._start_ticks(pid)
        if isinstance(ticks, int) and now is not None and now != ticks:
            return _lock.DEAD
        return _lock.LIVE
    return _lock.STALE if info.age() > LEASE_STALE_SECONDS else _lock.LIVE


_HELD_LEASES: set[str] = set()


class MemberBusy(StoreError):
    """A member's lease is held by a live writer elsewhere."""


class _Lease:
    """The lease of one member of a sweep: ``SWEEP.zarr.leases/<i>.<k>.lease``."""

    def __init__(self, path: Path, token: str, ident, content: bytes):
        self.path, self.token, self._ident, self._content = path, token, ident, content
        self._stop = threading.Event()
        _HELD_LEASES.add(token)
        threading.Thread(target=self._beat, name="granflow-lease", daemon=True).start()

    def _beat(self) -> None:
        while not self._stop.wait(LEASE_BEAT_SECONDS):
            if self.lost():
                return
            with contextlib.suppress(OSError):
                os.utime(self.path)

    @classmethod
    def acquire(cls, path: Path, who: Mapping[str, Any], wait: float = LEASE_WAIT_SECONDS):
        """``(lease, previous)``: the lease, and what the dead or stale holder it took over
        was (None when there was none). Raises :class:`MemberBusy` after ``wait`` seconds of
        a live holder."""
        token = secrets.token_hex(12)
        pid = os.getpid()
        data = {
            "pid": pid,
            "host": _lock.host_name(),
            "boot_id": _lock._boot_id(),
            "start_ticks": _lock._start_ticks(pid),
            "token": token,
            "taken": _now(),
            **{k: v for k, v in who.items() if isinstance(v, (str, int, float))},
        }
        content = json.dumps(data).encode()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{token}.tmp")
        tmp.write_bytes(content)
        previous = None
        deadline = time.monotonic() + wait
        try:
            while True:
                try:
                    ident = _lock._create(tmp, path)
                    return cls(path, token, ident, content), previous
                except FileExistsError:
                    pass
                holder = _lock._read(path)
                if holder is None:
                    continue
                state = _lease_state(holder)
                if state != _lock.LIVE:
                    worker = holder.data.get("worker") or "a worker"
                    previous = (
                        f"{worker} (pid {holder.pid} on {holder.host}) that ran it before "
                        f"is {'gone' if state == _lock.DEAD else 'silent'}"
                    )
                    _lock._remove_dead(path, holder)
                    continue
                if time.monotonic() > deadline:
                    raise MemberBusy(
                        f"member lease {str(path)!r} is held by {holder.owner()}, still "
                        f"writing that member after {wait:.0f} s: not writing it twice"
                    )
                time.sleep(0.2)
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink()

    def lost(self) -> str:
        try:
            with open(self.path, "rb") as f:
                if f.read(len(self._content) + 1) == self._content:
                    return ""
        except FileNotFoundError:
            return f"its lease {str(self.path)!r} was removed"
        except OSError as exc:
            return f"its lease {str(self.path)!r} cannot be read: {exc}"
        return f"its lease {str(self.path)!r} was taken over by another writer"

    def release(self) -> None:
        self._stop.set()
        _HELD_LEASES.discard(self.token)
        if not self.lost():
            with contextlib.suppress(OSError):
                os.unlink(self.path)


def leases_dir(path) -> Path:
    p = Path(os.path.realpath(os.fspath(path)))
    return p.with_name(p.name + ".leases")


# ============================================================================ members


class _Stopped(KeyboardInterrupt):
    """Raised inside a member by :class:`StopHook` when the ensemble asks it to stop."""


class StopHook(Hook):
    """Raises :class:`KeyboardInterrupt` (a subclass) at a record or a step-loop return once
    ``stop.is_set()`` (looked at no more than every ``every`` seconds): the member ends
    ``interrupted`` with what it wrote, its last checkpoint kept."""

    def __init__(self, stop, every: float = 0.5):
        self.stop = stop
        self.every = every
        self._next = 0.0

    def _look(self) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.every
        if self.stop is not None and self.stop.is_set():
            raise _Stopped("stopped by the ensemble (Ctrl-C)")

    def record(self, rec):
        self._look()

    def tick(self):
        self._look()


class _NeverStop:
    def is_set(self) -> bool:
        return False


class _MemberWriter(StoreWriter):
    """The writer of member ``k`` of a sweep point: covered by the sweep's lock (its driver's
    token) and by the member's lease; it stops writing when either is no longer its own."""

    def __init__(self, point, member, *, sweep, lock_token, lease=None, resume=False):
        super().__init__(point, member=member, resume=resume, lock_token=lock_token)
        self._sweep = Path(sweep)
        self._lease = lease

    def _member_lock(self) -> _lock.StoreLock:
        lk = _lock.StoreLock.member(self._sweep, self._lock_token)
        why = lk.lost()
        if why:
            raise StoreError(
                f"sweep store {str(self._sweep)!r}: member {self.member} of point "
                f"{self.path.name} cannot be written: {why} (its driver is gone)"
            )
        return lk

    def _check(self) -> None:
        super()._check()
        why = self._lease.lost() if self._lease is not None else ""
        if why:
            self.error = StoreError(
                f"sweep store {str(self._sweep)!r}: member {self.member} of point "
                f"{self.path.name} was taken from this writer (pid {os.getpid()}): {why}"
            )
            raise self.error


def _failure(exc: BaseException) -> tuple[str, str]:
    """``(message, traceback)`` of an exception that is not a granflow error."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}{where}", "".join(traceback.format_exception(exc))[-4000:]


def _payload(memory: MemoryHook) -> dict[str, Any]:
    return {"info": memory.info, "rows": list(memory._rows), "profiles": list(memory.profiles)}


def run_sweep_member(spec: Mapping[str, Any], stop=None) -> dict[str, Any]:
    """Run member ``spec["member"]`` of point ``spec["point"]``: the task of a sweep.

    ``spec`` holds plain values (the point's resolved ``scene``, ``members``, ``transport``,
    the ``sweep`` store and the driver's lock ``token``; optionally a ``solver`` instance).
    Never raises for the member's own failure: returns the outcome (``status``, ``message``,
    ``seconds``, ``host``, ``pid``, ``resumed``, ``restarted_after``; with the ``client``
    transport the records as ``payload``). ``stop.is_set()`` asks the member to stop."""
    from granflow import registry
    from granflow.scene import load_scene

    stop = stop if stop is not None else _NeverStop()
    t0 = time.perf_counter()
    i, k = int(spec["point"]), int(spec["member"])
    out: dict[str, Any] = {
        "status": "failed",
        "message": "",
        "started": _now(),
        "host": _lock.host_name(),
        "pid": os.getpid(),
        "resumed": False,
    }
    if stop.is_set():
        out.update(status="interrupted", message="stopped before it started", started="")
        return out
    lease = writer = None
    try:
        scene = load_scene(spec["scene"], source_name=f"point {i}")
        solver = spec.get("solver") or registry.get("solver", scene.engine.solver)()
        kwargs: dict[str, Any] = {"member": k} if int(spec["members"]) > 1 else {}
        hooks: list[Hook] = []
        memory = None
        if spec["transport"] == "store":
            sweep = Path(spec["sweep"])
            point = sweep / "points" / str(i)
            if not (point / "zarr.json").exists():
                raise StoreError(
                    f"sweep store {str(sweep)!r} is not visible on host {out['host']} (point "
                    f"{i} missing): the store must be on a file system shared by the driver "
                    "and every worker, at the same path (or use the 'client' transport)"
                )
            who = {"worker": str(spec.get("worker", "")), "point": i, "member": k}
            lease, out["restarted_after"] = _Lease.acquire(
                leases_dir(sweep) / f"{i}.{k}.lease", who, float(spec.get("lease_wait", 80.0))
            )
            import zarr

            members = zarr.open_group(str(point), mode="r")["members"]
            ck = None
            if str(k) in members:
                g = members[str(k)]
                if g.attrs.get("status") == "complete":
                    out.update(status="complete", message="already complete", skipped=True)
                    return out
                if solver.accepts("resume"):
                    try:
                        ck = read_checkpoint(g)
                    except StoreError:
                        ck = None  # (an unreadable checkpoint: from the start)
            writer = _MemberWriter(
                point, k, sweep=sweep, lock_token=spec["token"], lease=lease, resume=ck is not None
            )
            if ck is not None:
                kwargs["resume"] = ck
                out["resumed"] = True
            hooks.append(writer)
        else:
            memory = MemoryHook()
            hooks.append(memory)
        hooks.append(StopHook(stop))
        hk = Hooks(hooks)
        status, message = "complete", ""
        try:
            solver.run(scene, hk, **kwargs)
        except _Stopped:
            status, message = "interrupted", "stopped by the ensemble (Ctrl-C)"
        except KeyboardInterrupt:
            hk.finish("interrupted", "interrupted by the user (Ctrl-C)")
            raise
        except GranflowError as exc:
            status, message = "failed", " ".join(str(exc).split())
        except SystemExit as exc:
            status = "failed"
            message = f"the solver raised SystemExit({exc.code!r}): the member did not finish"
        except Exception as exc:
            status, (message, out["traceback"]) = "failed", _failure(exc)
        hk.finish(status, message)
        if writer is not None and writer.error is not None:
            status, message = "failed", str(writer.error)
        out.update(status=status, message=message)
        if memory is not None:
            out["payload"] = _payload(memory)
    except GranflowError as exc:
        out.update(status="failed", message=" ".join(str(exc).split()))
    except Exception as exc:
        out["message"], out["traceback"] = _failure(exc)
    finally:
        if lease is not None:
            lease.release()
        out["finished"] = _now()
        out["seconds"] = time.perf_counter() - t0
    return out


# ============================================================================ executors


class _ProcessStop:
    """A local worker's stop flag: set by the driver's ``stop`` message, or when the driver
    is gone (its end of the connection closed)."""

    def __init__(self):
        self.event = threading.Event()

    def is_set(self) -> bool:
        return self.event.is_set()


def worker_main(fd: int) -> None:
    """A local worker process (``python -c ...``, started by :class:`ProcessExecutor`): run
    the tasks the driver sends over the connection ``fd`` until it sends None or goes away.

    A reader thread takes the driver's messages (a task, ``"stop"``, None), so a running
    member hears ``stop`` at its next step-loop return. Ctrl-C is ignored: it is the
    driver's, which then stops the members."""
    import queue
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import granflow.units  # noqa: F401  (the pint application registry)

    conn = Connection(fd)
    stop = _ProcessStop()
    tasks: queue.Queue = queue.Queue()

    def read():
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                msg = None
            if msg == "stop":
                stop.event.set()
                continue
            if msg is None:
                stop.event.set()  # the driver is gone or done: stop the running member
                tasks.put(None)
                return
            tasks.put(msg)

    threading.Thread(target=read, name="granflow-worker-reader", daemon=True).start()
    while True:
        msg = tasks.get()
        if msg is None:
            return
        fn, arg = msg
        try:
            out = fn(arg, stop)
        except BaseException as exc:
            out = {"status": "failed", "message": _failure(exc)[0]}
        try:
            conn.send(out)
        except (OSError, ValueError):
            return


class _Worker:
    def __init__(self, process, conn, name: str):
        self.process, self.conn, self.name = process, conn, name
        self.task: Task | None = None


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


class ProcessExecutor:
    """Members in up to ``workers`` local worker processes (fresh interpreters started with
    ``python -c``, as on a cluster: nothing of the caller's ``__main__`` is imported, and no
    ``if __name__ == "__main__"`` guard is needed). A process that dies while it runs a
    member is replaced and the member started again (from its checkpoint, for particle
    members), at most :data:`MAX_ATTEMPTS` times."""

    name = "processes"

    def __init__(self, workers: int, max_attempts: int = MAX_ATTEMPTS):
        self.n = max(1, int(workers))
        self.max_attempts = int(max_attempts)
        self.stopping = False
        self.queue: collections.deque[Task] = collections.deque()
        self.workers: list[_Worker] = []
        self.attempts: collections.Counter = collections.Counter()
        self.deaths: dict[tuple, list[str]] = {}
        self._count = 0

    def _spawn(self) -> _Worker:
        import socket
        import subprocess
        import sys
        from multiprocessing.connection import Connection

        mine, theirs = socket.socketpair()
        name = f"local-{self._count}"
        self._count += 1
        code = f"from granflow.runs.ensemble import worker_main; worker_main({theirs.fileno()})"
        proc = subprocess.Popen(
            [sys.executable, "-c", code],
            pass_fds=[theirs.fileno()],
            stdin=subprocess.DEVNULL,
            start_new_session=True,  # (Ctrl-C in a terminal is the driver's alone)
        )
        theirs.close()
        w = _Worker(proc, Connection(mine.detach()), name)
        self.workers.append(w)
        return w

    def start(self, tasks: Sequence[Task]) -> None:
        self.queue.extend(tasks)

    def _dispatch(self) -> None:
        while self.queue and not self.stopping:
            idle = [w for w in self.workers if w.task is None]
            if idle:
                w = idle[0]
            elif len(self.workers) < self.n:
                w = self._spawn()
            else:
                return
            task = self.queue.popleft()
            self.attempts[task.key] += 1
            arg = dict(task.arg, worker=w.name) if isinstance(task.arg, Mapping) else task.arg
            try:
                w.conn.send((task.fn, arg))
            except (OSError, ValueError):
                self.queue.appendleft(task)
                self.attempts[task.key] -= 1
                self._bury(w)
                continue
            w.task = task

    def _bury(self, w: _Worker) -> None:
        with contextlib.suppress(ValueError):
            self.workers.remove(w)
        with contextlib.suppress(OSError):
            w.conn.close()
        if w.process.poll() is None:
            with contextlib.suppress(Exception):
                w.process.wait(2.0)
        if w.process.poll() is None:
            w.process.kill()
            with contextlib.suppress(Exception):
                w.process.wait(2.0)

    def outcomes(self, deadline: float | None = None) -> Iterator[tuple[tuple, dict]]:
        from multiprocessing.connection import wait

        while True:
            self._dispatch()
            busy = [w for w in self.workers if w.task is not None]
            if not busy:
                return
            timeout = 0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic()))
            ready = set(wait([w.conn for w in busy], timeout))
            for w in busy:
                if w.conn not in ready:
                    continue
                task, w.task = w.task, None
                try:
                    out = w.conn.recv()
                except (EOFError, OSError):
                    out = None
                if out is not None:
                    out.setdefault("worker", w.name)
                    if task.key in self.deaths:
                        out["restarted_after"] = "; ".join(self.deaths[task.key])
                        out["deaths"] = len(self.deaths[task.key])
                    yield task.key, out
                    continue
                # the process died while it ran the task (its end of the connection closed)
                with contextlib.suppress(Exception):
                    w.process.wait(2.0)
                why = f"worker process {w.name} (pid {w.process.pid}) " + _exit_reason(
                    w.process.poll()
                )
                self._bury(w)
                self.deaths.setdefault(task.key, []).append(why)
                if self.stopping:
                    yield task.key, died(f"{why} while stopping", "interrupted")
                elif self.attempts[task.key] < self.max_attempts:
                    self.queue.appendleft(task)  # run again (from its checkpoint)
                else:
                    yield (
                        task.key,
                        died(f"{why}: the worker running it died {self.max_attempts} times"),
                    )
            if deadline is not None and time.monotonic() >= deadline:
                return

    def stop(self) -> None:
        self.stopping = True
        self.queue.clear()
        for w in self.workers:
            with contextlib.suppress(OSError, ValueError):
                w.conn.send("stop")

    def cancel(self) -> None:
        self.queue.clear()

    def close(self) -> None:
        for w in self.workers:
            with contextlib.suppress(OSError, ValueError):
                w.conn.send(None)
        for w in list(self.workers):
            try:
                w.process.wait(10.0)
            except Exception:
                w.process.kill()
            self._bury(w)
        self.workers = []


class _DaskStop:
    """A member's view of the sweep's stop event on the dask scheduler."""

    def __init__(self, name: str):
        self.name = name
        self._event = None

    def is_set(self) -> bool:
        try:
            if self._event is None:
                from distributed import Event

                self._event = Event(self.name)
            return bool(self._event.is_set())
        except Exception:  # (the scheduler out of reach: go on)
            return False


def _dask_call(fn, arg, stop_name: str) -> dict[str, Any]:
    """The dask task of a member: the worker's address into its arg and outcome."""
    worker = ""
    try:
        from distributed import get_worker

        worker = str(get_worker().address)
    except Exception:
        pass
    if isinstance(arg, Mapping):
        arg = dict(arg, worker=worker)
    out = fn(arg, _DaskStop(stop_name))
    out["worker"] = worker
    return out


def dask_client(scheduler):
    """A dask.distributed ``Client`` for ``scheduler`` (a ``Client``, a scheduler address
    such as ``tcp://host:8786``, or a scheduler file written by ``dask scheduler
    --scheduler-file``)."""
    try:
        import distributed
    except ImportError:
        raise GranflowError(
            "--scheduler needs dask.distributed, which is not installed: pip install "
            "'granflow[dask]' (or run without --scheduler, in local processes)"
        ) from None
    if isinstance(scheduler, distributed.Client):
        return scheduler
    if not isinstance(scheduler, (str, os.PathLike)) or not str(scheduler).strip():
        raise GranflowError(
            f"--scheduler: expected a scheduler address (tcp://host:port) or a scheduler "
            f"file, got {scheduler!r}"
        )
    text = str(scheduler).strip()
    try:
        if Path(text).is_file():
            return distributed.Client(scheduler_file=text, timeout="20s")
        if "://" not in text and ":" not in text:
            raise GranflowError(
                f"--scheduler: expected a scheduler address (tcp://host:port) or an existing "
                f"scheduler file, got {text!r} (no such file)"
            )
        return distributed.Client(text, timeout="20s")
    except GranflowError:
        raise
    except Exception as exc:
        raise GranflowError(
            f"--scheduler {text!r}: cannot connect to the dask scheduler: "
            f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        ) from None


class DaskExecutor:
    """Members as tasks of a dask.distributed cluster. The scheduler reruns the task of a
    worker that died (up to ``distributed.scheduler.allowed-failures``); Ctrl-C sets a
    ``distributed.Event`` every member looks at."""

    name = "dask"

    def __init__(self, client):
        from distributed import Event

        self.client = client
        self.tag = secrets.token_hex(6)
        self.stop_name = f"granflow-stop-{self.tag}"
        self.event = Event(self.stop_name, client=client)
        self.futures: dict = {}

    def start(self, tasks: Sequence[Task]) -> None:
        for t in tasks:
            key = "granflow-member-" + self.tag + "-" + "-".join(str(x) for x in t.key)
            f = self.client.submit(
                _dask_call, t.fn, t.arg, self.stop_name, key=key, pure=False, retries=0
            )
            self.futures[f] = t.key

    def outcomes(self, deadline: float | None = None) -> Iterator[tuple[tuple, dict]]:
        from distributed import wait

        while self.futures:
            timeout = 0.5 if deadline is None else max(0.05, min(0.5, deadline - time.monotonic()))
            with contextlib.suppress(TimeoutError):
                wait(list(self.futures), timeout=timeout, return_when="FIRST_COMPLETED")
            for f in [f for f in self.futures if f.done()]:
                key = self.futures.pop(f)
                if f.status == "cancelled":
                    yield key, died("cancelled before it ran", "interrupted")
                    continue
                try:
                    out = f.result()
                except Exception as exc:
                    name = type(exc).__name__
                    text = " ".join(str(exc).split())
                    if name == "KilledWorker":
                        text = (
                            "the workers running it died too often (dask's allowed-failures; "
                            f"out of memory?): {text}"
                        )
                    out = died(f"{name}: {text}")
                yield key, out
            if deadline is not None and time.monotonic() >= deadline:
                return

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.event.set()

    def cancel(self) -> None:
        with contextlib.suppress(Exception):
            self.client.cancel(list(self.futures))
        self.futures = {}

    def close(self) -> None:
        self.cancel()
        with contextlib.suppress(Exception):
            self.event.clear()


def make_executor(client=None, workers: int | None = None):
    """The executor of a sweep: ``client`` (a dask ``Client`` or scheduler address/file) ->
    dask; else ``workers`` local processes (None: one per CPU; 1: in this process)."""
    if client is not None:
        if workers is not None:
            raise GranflowError(
                f"--workers: the local processes of a sweep without --scheduler; a dask "
                f"cluster has its own workers (got --workers {workers} with --scheduler)"
            )
        return DaskExecutor(dask_client(client))
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise GranflowError(f"--workers: expected a number of processes >= 1, got {workers!r}")
    return InlineExecutor() if workers == 1 else ProcessExecutor(workers)


# ============================================================================ the driver


# ============================================================================ sweep store


def _atomic_attrs(directory: Path, updates: Mapping[str, Any]) -> None:
    """Update the attributes of the zarr group at ``directory`` by replacing its
    ``zarr.json`` in one rename (a kill leaves the old or the new file, never half)."""
    f = Path(directory) / "zarr.json"
    doc = json.loads(f.read_bytes())
    doc.setdefault("attributes", {}).update(_json(dict(updates)))
    tmp = f.with_name(f".granflow-{secrets.token_hex(6)}.partial")
    tmp.write_bytes(json.dumps(doc).encode())
    os.replace(tmp, f)


def _value_key(value: Any) -> str:
    return json.dumps(_json(value), sort_keys=True)


def grid_axes(points: Sequence[Mapping[str, Any]]) -> dict[str, list[Any]]:
    """``{key: [values]}`` when ``points`` are exactly the cartesian product of these values
    (each combination once, the same keys in every point); else ``{}``."""
    if not points:
        return {}
    keys = list(points[0])
    if not keys or any(list(p) != keys for p in points):
        return {}
    axes: dict[str, list[Any]] = {}
    for key in keys:
        seen: dict[str, Any] = {}
        for p in points:
            seen.setdefault(_value_key(p[key]), p[key])
        axes[key] = list(seen.values())
    combos = {tuple(_value_key(p[k]) for k in keys) for p in points}
    if len(combos) != len(points) or len(points) != math.prod(len(v) for v in axes.values()):
        return {}
    return axes


@attrs.frozen
class SweepPoint:
    """One point of a sweep: its overrides, its run (the mean over its complete members for
    a point with realisations; None if no member completed), the error of a failed point
    (or of its first failed member), and its status."""

    overrides: dict[str, Any]
    run: Any = None
    error: str = ""
    index: int = 0
    status: str = ""

    @property
    def ok(self) -> bool:
        return self.run is not None and not self.error


class Sweep(Sequence):
    """A sweep: a sequence of :class:`SweepPoint`, its ``manifest`` (one dict per member)
    and the combined result as one xarray Dataset (:meth:`to_dataset`).

    Read from a store with :func:`open_sweep` (or returned by :func:`sweep`), or kept in
    memory by a sweep without a store."""

    def __init__(self, attrs_: Mapping[str, Any], *, path=None, member_runs=None):
        self.path = Path(path) if path is not None else None
        self.attrs = dict(attrs_)
        self._member_runs = member_runs  # memory: {point: {member: Run}}
        self._points: list[SweepPoint] | None = None

    # -- metadata
    @property
    def manifest(self) -> list[dict[str, Any]]:
        return [dict(e) for e in self.attrs.get("manifest", [])]

    @property
    def overrides(self) -> list[dict[str, Any]]:
        return [dict(p) for p in self.attrs.get("points", [])]

    @property
    def axes(self) -> dict[str, list[Any]]:
        return {k: list(v) for k, v in (self.attrs.get("axes") or {}).items()}

    @property
    def stored_status(self) -> str:
        return str(self.attrs.get("status", ""))

    @property
    def status(self) -> str:
        """The stored status; a stored ``running`` whose driver is gone reads ``killed``
        (this host) or ``stale`` (another host's driver without a heartbeat for an hour)."""
        stored = self.stored_status
        if stored != "running" or self.path is None:
            return stored
        state, _ = _lock.writer_state(self.path)
        if state == _lock.LIVE:
            return "running"
        return "stale" if state == _lock.STALE else "killed"

    def counts(self) -> dict[str, int]:
        c = collections.Counter(e.get("status", "") for e in self.attrs.get("manifest", []))
        return {s: c.get(s, 0) for s in MANIFEST_STATUSES}

    def failures(self) -> list[dict[str, Any]]:
        return [e for e in self.manifest if e.get("status") == "failed"]

    # -- points
    def member_runs(self, i: int, complete_only: bool = True) -> list[Run]:
        """The members of point ``i`` (complete ones only, by default), in member order."""
        if self._member_runs is not None:
            runs = [r for _, r in sorted(self._member_runs.get(i, {}).items())]
        else:
            runs = []
            point = self._point_run(i)
            if point is not None:
                runs = point.members
        if complete_only:
            runs = [r for r in runs if r.stored_status == "complete"]
        return runs

    def _point_run(self, i: int) -> Run | None:
        from granflow.runs.store import open_run

        if self.path is None:
            return None
        p = self.path / "points" / str(i)
        if not (p / "zarr.json").exists():
            return None
        return open_run(p)

    @property
    def points(self) -> list[SweepPoint]:
        if self._points is None:
            entries = collections.defaultdict(list)
            for e in self.attrs.get("manifest", []):
                entries[int(e["point"])].append(e)
            pts = []
            for i, ov in enumerate(self.overrides):
                es = entries.get(i, [])
                statuses = [e.get("status", "") for e in es]
                if statuses and all(s == "complete" for s in statuses):
                    status = "complete"
                elif "failed" in statuses:
                    status = "failed"
                elif "interrupted" in statuses or "running" in statuses:
                    status = "interrupted"
                else:
                    status = "pending"
                error = next((e.get("message", "") for e in es if e.get("status") == "failed"), "")
                run = None
                if any(s == "complete" for s in statuses):
                    run = self._memory_point(i) if self.path is None else self._point_run(i)
                pts.append(SweepPoint(ov, run, error, i, status))
            self._points = pts
        return self._points

    def _memory_point(self, i: int) -> Run | None:
        runs = self.member_runs(i)
        if len(runs) == 1 and self.attrs.get("realizations", 1) == 1:
            return runs[0]
        stats = member_statistics(runs)
        if stats is None:
            return None
        run = Run(
            {**runs[0].attrs, "members": stats.n},
            stats.series,
            stats.profiles,
            units=stats.units,
            series_stderr=stats.series_stderr,
        )
        run._members = list(runs)
        return run

    def __len__(self) -> int:
        return len(self.attrs.get("points", []))

    def __getitem__(self, item):
        return self.points[item]

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "<memory>"
        c = self.counts()
        done = ", ".join(f"{n} {s}" for s, n in c.items() if n)
        return f"<granflow Sweep {where}: {len(self)} points, {done or 'no member'}, {self.status}>"

    # -- the combined result
    def to_dataset(self):
        """The sweep as one ``xarray.Dataset``: the swept keys as dimensions (a grid; else a
        ``point`` dimension with the keys as its coordinates), ``strain``: every series as
        its mean over a point's complete members (``<name>``) and its standard error
        (``<name>_stderr``, NaN with one member), ``n_members`` (complete members per point),
        ``status``; the profiles as ``<field>_profile`` on ``profile_strain`` and ``cell``.
        Points whose strains differ are interpolated onto the union of the strains (NaN
        outside a point's range)."""
        import xarray as xr

        n = len(self)
        stats = [member_statistics(self.member_runs(i)) for i in range(n)]
        have = [s for s in stats if s is not None]
        strains = np.unique(np.concatenate([s.series["strain"] for s in have])) if have else []
        strains = np.asarray(strains, dtype=float)
        names = sorted({k for s in have for k in s.series if k != "strain"})
        units = {k: v for s in have for k, v in s.units.items()}

        def on_strains(s: MemberStatistics | None, values_of) -> np.ndarray:
            out = np.full(strains.size, np.nan)
            if s is None:
                return out
            st = s.series["strain"]
            v = values_of(s)
            if v is None:
                return out
            if st.size == strains.size and np.array_equal(st, strains):
                return np.asarray(v, dtype=float)
            idx = np.searchsorted(strains, st)
            out[idx] = v
            inside = (strains >= st.min()) & (strains <= st.max()) & ~np.isin(strains, st)
            if st.size > 1:
                out[inside] = np.interp(strains[inside], st, v)
            return out

        data: dict[str, np.ndarray] = {}
        for name in names:
            data[name] = np.vstack(
                [on_strains(s, lambda s, nm=name: s.series.get(nm)) for s in stats]
            ) if n else np.empty((0, strains.size))  # fmt: skip
            data[name + "_stderr"] = np.vstack(
                [on_strains(s, lambda s, nm=name: s.series_stderr.get(nm)) for s in stats]
            ) if n else np.empty((0, strains.size))  # fmt: skip
        # profiles: NaN-padded on the union of the profile strains
        pstrains = sorted({float(x) for s in have for x in s.profiles.get("strain", [])})
        ncell = max((s.profiles["y_over_a"].shape[1] for s in have if s.profiles), default=0)
        prof: dict[str, np.ndarray] = {}
        for field in PROFILE_FIELDS:
            for suffix, src in (("", "profiles"), ("_stderr", "profiles_stderr")):
                if field == "y_over_a" and suffix:
                    continue
                a = np.full((n, len(pstrains), ncell), np.nan)
                for i, s in enumerate(stats):
                    table = getattr(s, src) if s is not None else {}
                    if not table or field not in table:
                        continue
                    for j, ps in enumerate(table["strain"]):
                        row = table[field][j]
                        a[i, pstrains.index(float(ps)), : row.size] = row
                prof[f"{field}_profile{suffix}"] = a
        statuses = np.array([p.status for p in self.points], dtype=object)
        counts = np.array([s.n if s is not None else 0 for s in stats])

        axes = self.axes
        if axes:
            keys = list(axes)
            shape = tuple(len(axes[k]) for k in keys)
            index = {k: {_value_key(v): j for j, v in enumerate(axes[k])} for k in keys}
            order = [
                tuple(index[k][_value_key(ov[k])] for k in keys) for ov in self.overrides
            ]  # fmt: skip

            def grid(values: np.ndarray) -> np.ndarray:
                out = np.empty(shape + values.shape[1:], dtype=values.dtype)
                if values.dtype == object:
                    out[...] = ""
                else:
                    out[...] = np.nan if values.dtype.kind == "f" else 0
                for i, pos in enumerate(order):
                    out[pos] = values[i]
                return out

            dims = tuple(keys)
            coords: dict[str, Any] = {k: _coord(axes[k]) for k in keys}
        else:

            def grid(values: np.ndarray) -> np.ndarray:
                return values

            dims = ("point",)
            coords = {"point": np.arange(n)}
            for k in sorted({k for ov in self.overrides for k in ov}):
                coords[k] = ("point", _coord([ov.get(k, "") for ov in self.overrides]))
        coords["strain"] = strains
        coords["profile_strain"] = np.asarray(pstrains, dtype=float)
        variables = {}
        for name, v in data.items():
            base = name.removesuffix("_stderr")
            variables[name] = xr.Variable(
                (*dims, "strain"), grid(v), {"units": units.get(base, "dimensionless")}
            )
        for name, v in prof.items():
            variables[name] = xr.Variable(
                (*dims, "profile_strain", "cell"), grid(v), {"units": "dimensionless"}
            )
        variables["n_members"] = xr.Variable(dims, grid(counts))
        variables["status"] = xr.Variable(dims, grid(statuses).astype(str))
        title = (self.attrs.get("scene") or {}).get("title", "")
        return xr.Dataset(
            variables,
            coords=coords,
            attrs={
                "schema": SCHEMA,
                "title": str(title),
                "realizations": int(self.attrs.get("realizations", 1)),
                "source": str(self.path) if self.path is not None else "<memory>",
                "description": "means over each point's complete members (<name>) and their "
                "standard errors std(ddof=1)/sqrt(n) (<name>_stderr)",
            },
        )


def _coord(values: Sequence[Any]) -> np.ndarray:
    """A coordinate array of swept values: numbers stay numbers, others become strings."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float)
    return np.asarray(
        [v if isinstance(v, str) else json.dumps(_json(v)) for v in values], dtype=str
    )


def open_sweep(path) -> Sweep:
    """Read a sweep store (:class:`Sweep`). Raises :class:`StoreError` when ``path`` is not
    one."""
    import zarr

    p = Path(path)
    if not (p / "zarr.json").exists():
        raise StoreError(f"sweep store {str(path)!r} does not exist (no zarr group there)")
    try:
        attrs_ = zarr.open_group(str(p), mode="r").attrs.asdict()
    except Exception as exc:
        raise StoreError(f"{str(path)!r} cannot be opened as a zarr group: {exc}") from None
    schema = attrs_.get("schema")
    if schema != SCHEMA:
        what = "a granflow run store, not a sweep" if schema == RUN_SCHEMA else f"schema {schema!r}"
        raise StoreError(f"{str(path)!r} is {what}; expected a {SCHEMA} store")
    return Sweep(attrs_, path=p)


# ============================================================================ sweep()


def _check_points(points) -> list[dict[str, Any]]:
    if isinstance(points, Mapping) or isinstance(points, str):
        raise GranflowError(
            f"sweep points: expected a list of {{'section.key': value}} mappings (see "
            f"granflow.runs.sweep.product), got {type(points).__name__}"
        )
    pts = []
    for n, p in enumerate(points):
        if not isinstance(p, Mapping) or not all(isinstance(k, str) for k in p):
            raise GranflowError(
                f"sweep point {n}: expected a mapping of 'section.key' to values, got {p!r}"
            )
        pts.append(dict(p))
    if not pts:
        raise GranflowError("sweep points: expected at least one point, got none")
    return pts


def _sweep_digest(scene_dict, points, realizations, transport) -> str:
    del transport  # (a sweep may be resumed with the other transport)
    return scene_digest({"scene": scene_dict, "points": points, "realizations": realizations})


def _replay(writer: StoreWriter, payload: Mapping[str, Any], status: str, message: str) -> None:
    """Write a member sent back through dask (the ``client`` transport) into its group."""
    writer.start(payload["info"])
    for rec in payload["rows"]:
        writer.record(rec)
    for prof in payload["profiles"]:
        writer.profile(prof)
    writer.finish(status, message)
    if writer.error is not None:
        raise writer.error


def _memory_run(payload: Mapping[str, Any], status: str, message: str) -> Run:
    """A member kept in memory (a sweep without a store), as :func:`granflow.run` keeps one."""
    info = payload["info"]
    rows = payload["rows"]
    series = {}
    if rows:
        keys = list(rows[0])
        series = {k: np.array([r.get(k, np.nan) for r in rows]) for k in keys}
    if "J_ext" in series and info is not None:
        series["P_ext"] = external_pressure(info.scene, series["J_ext"])
    profiles = {}
    profs = payload["profiles"]
    if profs:
        n = max(p.y_over_a.size for p in profs)

        def pad(a):
            row = np.full(n, np.nan)
            row[: np.size(a)] = np.ravel(a)
            return row

        profiles = {"strain": np.array([p.strain for p in profs])}
        for field in PROFILE_FIELDS:
            profiles[field] = np.vstack([pad(getattr(p, field)) for p in profs])
    attrs_ = {
        "schema": RUN_SCHEMA,
        "solver": info.solver if info is not None else "",
        "scene": info.scene if info is not None else {},
        "status": status,
        "message": message,
    }
    units = dict.fromkeys(series, "dimensionless")
    if info is not None:
        units.update(dict(info.extra_units))
    return Run(attrs_, series, profiles, units=units)


class _Progress:
    """A tqdm bar over members (rate and ETA), with the failures in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self.bar = None
        self.failed = 0
        if enabled and total:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=total, initial=initial, desc="sweep", unit="member", dynamic_ncols=True
            )

    def __call__(self, out: Mapping[str, Any]) -> None:
        if self.bar is None:
            return
        if out.get("status") == "failed":
            self.failed += 1
            self.bar.set_postfix(failed=self.failed, refresh=False)
        if out.get("status") in ("complete", "failed"):
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(
    base,
    points: Iterable[Mapping[str, Any]],
    out=None,
    *,
    client=None,
    workers: int | None = None,
    realizations: int | None = None,
    transport: str | None = None,
    progress: bool = True,
    derive: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
    overwrite: bool = False,
    solver=None,
    grace: float = STOP_GRACE_SECONDS,
) -> Sweep:
    """Run ``base`` once per point (and realisation) and return the :class:`Sweep`.

    Parameters
    ----------
    base : Scene, str or Path
        The scene every point starts from (a loaded scene, a TOML file or a built-in name).
    points : iterable of mappings
        ``{"section.key": value}`` per point (:func:`granflow.runs.sweep.product` makes a
        grid). A point whose overrides do not make a valid scene fails alone.
    out : path, optional
        The sweep store (``SWEEP.zarr``). An existing store of the same sweep is resumed:
        only members that are not complete run. Without it the sweep is kept in memory.
    client : dask.distributed.Client or str, optional
        Run on this dask cluster (a client, a scheduler address or a scheduler file).
    workers : int, optional
        Without ``client``: local worker processes (None: one per CPU; 1: in this process).
    realizations : int, optional
        Members per point (sets ``particles.realizations``; 1 for a continuum scene).
    transport : {"store", "client"}, optional
        ``store`` (default with ``out``): members write into the store themselves (a shared
        file system); ``client`` (default without ``out``): members come back through the
        executor and the driver writes them.
    derive : callable, optional
        ``derive(overrides) -> more overrides``, applied to each point before loading.
    overwrite : bool
        Replace an existing store (of this sweep or another) instead of resuming it.
    solver : Solver, optional
        A solver instance (picklable) to use instead of the one ``engine.solver`` names.
    grace : float
        After Ctrl-C, seconds to wait for the running members to stop.
    """
    from granflow.scene import Scene, load_scene

    scene = base if isinstance(base, Scene) else load_scene(base)
    if realizations is not None:
        if isinstance(realizations, bool) or not isinstance(realizations, int) or realizations < 1:
            raise GranflowError(
                f"--realizations: expected a number of realisations >= 1, got {realizations!r}"
            )
        if scene.particles is not None:
            scene = scene.with_overrides({"particles.realizations": realizations})
        elif realizations != 1:
            raise GranflowError(
                f"--realizations: expected 1 for a scene without [particles] (the "
                f"{scene.engine.solver!r} solver is deterministic), got {realizations}"
            )
    pts = _check_points(points)
    if derive is not None:
        pts = [dict(p, **dict(derive(p))) for p in pts]
    if transport is None:
        transport = "store" if out is not None else "client"
    if transport not in ("store", "client"):
        raise GranflowError(f"transport: expected 'store' or 'client', got {transport!r}")
    if transport == "store" and out is None:
        raise GranflowError("transport 'store': expected a sweep store (-o SWEEP.zarr), got none")
    base_dict = scene.to_dict()
    n_default = scene.particles.realizations if scene.particles is not None else 1

    # every point's scene, checked here (a bad point fails alone, with its error)
    scenes: list[dict[str, Any] | None] = []
    errors: list[str] = []
    sizes: list[int] = []
    for p in pts:
        try:
            sc = load_scene(base_dict, p, source_name=scene.source)
            scenes.append(sc.to_dict())
            errors.append("")
            sizes.append(sc.particles.realizations if sc.particles is not None else 1)
        except GranflowError as exc:
            scenes.append(None)
            errors.append(" ".join(str(exc).split()))
            sizes.append(n_default)
    if solver is not None or any(s > 1 for s in sizes):
        probe = solver
        if probe is None:
            from granflow import registry

            probe = registry.get("solver", scene.engine.solver)()
        if any(s > 1 for s in sizes) and not probe.accepts("member"):
            raise GranflowError(
                f"--realizations: the solver {scene.engine.solver!r} cannot run one "
                "realisation at a time (its run() takes no member=); expected 1 realisation"
            )

    axes = grid_axes(pts)
    digest = _sweep_digest(base_dict, _json(pts), n_default, transport)
    executor = make_executor(client, workers)
    owned = isinstance(executor, DaskExecutor) and executor.client is not client
    store = None
    try:
        if out is not None:
            store = _SweepStore(Path(out), overwrite=overwrite)
            store.open(base_dict, pts, axes, n_default, digest, scenes, sizes, errors)
            if isinstance(executor, DaskExecutor) and transport == "store":
                store.check_visible(executor.client)
        manifest = store.manifest if store is not None else _new_manifest(pts, sizes)
        member_runs: dict[int, dict[int, Run]] = collections.defaultdict(dict)
        tasks = []
        for i, (sc, err) in enumerate(zip(scenes, errors)):
            for k in range(sizes[i]):
                e = manifest[(i, k)]
                if e["status"] == "complete":
                    continue
                if sc is None:
                    e.update(status="failed", message=err, finished=_now())
                    continue
                spec = {
                    "point": i,
                    "member": k,
                    "members": sizes[i],
                    "scene": sc,
                    "transport": transport,
                    "sweep": str(store.path) if store is not None else "",
                    "token": store.token if store is not None else "",
                }
                if solver is not None:
                    spec["solver"] = solver
                e.update(status="pending", message="")
                tasks.append(Task((i, k), run_sweep_member, spec))
        if store is not None:
            store.write_manifest(force=True)
        bar = _Progress(len(manifest), len(manifest) - len(tasks), progress)

        def on_outcome(key, out_):
            i, k = key
            e = manifest[key]
            status = out_.get("status", "failed")
            message = str(out_.get("message", ""))
            payload = out_.pop("payload", None)
            if payload is not None and status in ("complete", "failed", "interrupted"):
                if store is not None:
                    try:
                        store.write_member(i, k, payload, status, message)
                    except GranflowError as exc:
                        status, message = "failed", f"{message}; not stored: {exc}".lstrip("; ")
                else:
                    member_runs[i][k] = _memory_run(payload, status, message)
            if out_.get("started"):  # (and the starts that died before it)
                deaths = int(out_.get("deaths", 1 if out_.get("restarted_after") else 0))
                e["attempts"] = int(e.get("attempts", 0)) + 1 + deaths
            for field in ("started", "finished", "seconds", "worker", "host", "pid"):
                if out_.get(field) not in (None, ""):
                    e[field] = out_[field]
            e.update(status=status, message=message, resumed=bool(out_.get("resumed")))
            if out_.get("restarted_after"):
                e["restarted_after"] = str(out_["restarted_after"])
            if out_.get("traceback"):
                e["traceback"] = str(out_["traceback"])
            if store is not None:
                store.write_manifest()
                if all(manifest[(i, m)]["status"] in ("complete", "failed", "interrupted")
                       for m in range(sizes[i])):  # fmt: skip
                    store.write_point(i, sizes[i])

        status, message = "complete", ""
        try:
            if store is not None:
                store.running()
            drive(executor, tasks, on_outcome, progress=bar, grace=grace)
        except KeyboardInterrupt:
            status, message = "interrupted", "interrupted by the user (Ctrl-C)"
            raise
        finally:
            bar.close()
            failed = [e for e in manifest.values() if e["status"] == "failed"]
            if status == "complete" and failed:
                status = "failed"
                message = f"{len(failed)} of {len(manifest)} members failed"
            if status == "complete" and any(e["status"] != "complete" for e in manifest.values()):
                status, message = "interrupted", "some members did not finish"
            if store is not None:
                store.finish(status, message, sizes)
        if store is not None:
            return open_sweep(store.path)
        return Sweep(
            {
                "schema": SCHEMA,
                "scene": base_dict,
                "axes": axes,
                "points": pts,
                "realizations": n_default,
                "status": status,
                "message": message,
                "manifest": [manifest[k] for k in sorted(manifest)],
            },
            member_runs=dict(member_runs),
        )
    finally:
        executor.close()  # (drive closed it already, unless the store could not be opened)
        if owned:
            with contextlib.suppress(Exception):
                executor.client.close()
        if store is not None:
            store.close()


def _entry(i: int, k: int, overrides: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "point": i,
        "member": k,
        "overrides": _json(dict(overrides)),
        "status": "pending",
        "message": "",
        "started": "",
        "finished": "",
        "seconds": 0.0,
        "worker": "",
        "host": "",
        "pid": 0,
        "attempts": 0,
        "resumed": False,
    }


def _new_manifest(pts, sizes) -> dict[tuple[int, int], dict[str, Any]]:
    return {(i, k): _entry(i, k, p) for i, p in enumerate(pts) for k in range(sizes[i])}


class _SweepStore:
    """The driver's side of a sweep store: its lock, the points' groups, the manifest."""

    def __init__(self, path: Path, overwrite: bool = False):
        self.path = Path(path)
        self.overwrite = overwrite
        self.lock = _lock.StoreLock.acquire(
            self.path, busy="cannot be resumed" if not overwrite else "cannot be overwritten"
        )
        self.token = self.lock.token
        self.manifest: dict[tuple[int, int], dict[str, Any]] = {}
        self._last_write = 0.0

    def open(self, base_dict, pts, axes, n, digest, scenes, sizes, errors) -> None:
        import zarr

        p = self.path
        fresh = True
        if p.exists():
            if not (p / "zarr.json").exists():
                raise StoreError(f"{str(p)!r} exists and is not a zarr store; refusing to use it")
            old = zarr.open_group(str(p), mode="r").attrs.asdict()
            if old.get("schema") != SCHEMA:
                raise StoreError(
                    f"{str(p)!r} is not a sweep store (schema {old.get('schema')!r}); choose "
                    "another output"
                )
            if not self.overwrite:
                if old.get("sweep_digest") != digest:
                    raise StoreError(
                        f"sweep store {str(p)!r} holds another sweep (its scene, points or "
                        "realisations differ from these): choose another output, or replace "
                        "it with --overwrite"
                    )
                fresh = False
        if fresh:
            g = zarr.open_group(str(p), mode="w", zarr_format=3)
            g.update_attributes(
                _json(
                    {
                        "schema": SCHEMA,
                        "granflow_version": _version(),
                        "scene": base_dict,
                        "axes": axes,
                        "points": pts,
                        "realizations": n,
                        "sweep_digest": digest,
                        "status": "running",
                        "message": "",
                        "started": _now(),
                        "finished": "",
                        "manifest": [],
                    }
                )
            )
            g.create_group("points")
        g = zarr.open_group(str(p), mode="r")
        old_manifest = {
            (int(e["point"]), int(e["member"])): dict(e) for e in g.attrs.get("manifest", [])
        }
        points = zarr.open_group(str(p / "points"), mode="a")
        for i, ov in enumerate(pts):
            name = str(i)
            if scenes[i] is not None and name not in points:
                pg = points.create_group(name)
                pg.create_group("members")
                pg.update_attributes(
                    _json(
                        {
                            "schema": RUN_SCHEMA,
                            "granflow_version": _version(),
                            "solver": scenes[i]["engine"]["solver"],
                            "scene": scenes[i],
                            "scene_digest": scene_digest(_json(scenes[i])),
                            "status": "running",
                            "message": "",
                            "started": _now(),
                            "finished": "",
                            "point": i,
                            "overrides": ov,
                            "n_records": 0,
                            "n_profiles": 0,
                        }
                    )
                )
            members = {}
            if name in points and "members" in points[name]:
                mg = points[name]["members"]
                members = {
                    int(k): mg[k].attrs.get("status", "")
                    for k in _member_keys(points[name])
                    if k.isdigit()
                }
            for k in range(sizes[i]):
                e = old_manifest.get((i, k)) or _entry(i, k, ov)
                stored = members.get(k)
                # the members' own status is the truth (the manifest may be one write behind;
                # a member left "running" lost its writer)
                if stored == "complete":
                    e["status"] = "complete"
                elif stored is None:
                    e["status"] = "failed" if e.get("status") == "failed" else "pending"
                else:
                    e["status"] = "failed" if stored == "failed" else "interrupted"
                self.manifest[(i, k)] = e

    def check_visible(self, client) -> None:
        """Every dask worker must see the store (a shared file system)."""
        try:
            seen = client.run(os.path.isfile, str(self.path / "zarr.json"))
        except Exception as exc:
            raise GranflowError(f"cannot ask the dask workers for the sweep store: {exc}") from None
        blind = sorted(w for w, ok in seen.items() if not ok)
        if blind:
            raise StoreError(
                f"sweep store {str(self.path)!r} is not visible on dask worker(s) "
                f"{', '.join(blind)}: the 'store' transport needs a file system shared by the "
                "driver and every worker, at the same path; use a shared directory, or "
                "--transport client (members sent back through dask, no checkpoints)"
            )

    def running(self) -> None:
        """The sweep (and its unfinished points) ``running``, by this driver: readers tell a
        dead driver from a live one by its pid and host (a point reads ``killed`` once the
        driver that was writing it is gone)."""
        me = {"pid": os.getpid(), "host": _lock.host_name()}
        _atomic_attrs(self.path, {"status": "running", "message": "", "finished": "", **me})
        todo = {i for (i, _), e in self.manifest.items() if e["status"] != "complete"}
        for i in sorted(todo):
            d = self.path / "points" / str(i)
            if (d / "zarr.json").exists():
                _atomic_attrs(d, {"status": "running", "finished": "", **me})

    def write_manifest(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_write < 0.25:
            return
        self._last_write = now
        self.lock.check()
        entries = [self.manifest[k] for k in sorted(self.manifest)]
        counts = collections.Counter(e["status"] for e in entries)
        _atomic_attrs(self.path, {"manifest": entries, "counts": dict(counts)})

    def write_member(self, i: int, k: int, payload, status: str, message: str) -> None:
        w = _MemberWriter(self.path / "points" / str(i), k, sweep=self.path, lock_token=self.token)
        _replay(w, payload, status, message)

    def write_point(self, i: int, n: int) -> None:
        """The mean over point ``i``'s complete members, and its status."""
        import zarr

        d = self.path / "points" / str(i)
        if not (d / "zarr.json").exists():
            return
        g = zarr.open_group(str(d), mode="r+")
        runs = [
            Run.from_group(g["members"][key], d / "members" / key, root=d)
            for key in _member_keys(g)
            if key.isdigit()
        ]
        complete = [r for r in runs if r.stored_status == "complete"]
        stats = member_statistics(complete)
        if stats is not None:
            _write_statistics(g, stats)
        statuses = [self.manifest[(i, k)]["status"] for k in range(n)]
        status = (
            "complete" if all(s == "complete" for s in statuses)
            else "failed" if "failed" in statuses
            else "interrupted"
        )  # fmt: skip
        failed = [self.manifest[(i, k)] for k in range(n) if statuses[k] == "failed"]
        message = "; ".join(f"member {e['member']}: {e['message']}" for e in failed)[:2000]
        _atomic_attrs(
            d,
            {
                "status": status,
                "message": message,
                "finished": _now(),
                **({"members": len(runs)} if n > 1 else {}),  # (one member: a plain run)
                "member_statuses": [r.stored_status for r in runs],
                "mean_of": [int(r.path.name) for r in complete],
                "n_records": int(stats.series["strain"].size) if stats else 0,
                "n_profiles": int(stats.profiles["strain"].size) if stats and stats.profiles
                else 0,
            },
        )  # fmt: skip

    def finish(self, status: str, message: str, sizes) -> None:
        try:
            for i, n in enumerate(sizes):
                done = all(
                    self.manifest[(i, k)]["status"] in ("complete", "failed", "interrupted")
                    for k in range(n)
                )
                d = self.path / "points" / str(i)
                if done and (d / "zarr.json").exists():
                    attrs_ = json.loads((d / "zarr.json").read_bytes()).get("attributes", {})
                    want = [k for k in range(n) if self.manifest[(i, k)]["status"] == "complete"]
                    if attrs_.get("mean_of") != want or attrs_.get("status") == "running":
                        self.write_point(i, n)
            self.write_manifest(force=True)
            _atomic_attrs(self.path, {"status": status, "message": message, "finished": _now()})
        except Exception as exc:  # (never hide the sweep's own outcome)
            import warnings

            warnings.warn(f"granflow: the sweep store's final status: {exc}", stacklevel=2)

    def close(self) -> None:
        self.lock.release()
        with contextlib.suppress(OSError):
            leases_dir(self.path).rmdir()  # (only when empty)


__all__ = [
    "SCHEMA",
    "MemberStatistics",
    "StopHook",
    "Sweep",
    "SweepPoint",
    "align_series",
    "make_executor",
    "mean_stderr",
    "member_statistics",
    "open_sweep",
    "run_sweep_member",
    "sweep",
]
