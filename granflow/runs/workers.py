"""Executors over worker processes: local ones started here, or a dask.distributed cluster's.

They follow the :class:`granflow.executors.Executor` protocol (:func:`granflow.executors.drive`
runs them), beside the in-process ones of :mod:`granflow.executors`:

- ``processes``: local worker processes started here (``workers=N``; the embedded default,
  no dependency beyond granflow's own); a worker process that dies (SIGKILL, out of memory)
  is replaced and its member run again, at most :data:`MAX_ATTEMPTS` times;
- ``dask``: an existing dask.distributed cluster (``client=``, ``granflow sweep
  --scheduler``; ``pip install granflow[dask]``); the scheduler reruns the task of a worker
  that died (up to its ``allowed-failures``).

:func:`make_executor` picks the executor of a sweep.
"""

from __future__ import annotations

import collections
import contextlib
import os
import secrets
import signal
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError
from granflow.executors import InlineExecutor, Task, died, failure

#: starts of a member whose local worker process died before it is reported failed
MAX_ATTEMPTS = 3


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
            out = {"status": "failed", "message": failure(exc)[0]}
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
        code = f"from granflow.runs.workers import worker_main; worker_main({theirs.fileno()})"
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


__all__ = [
    "MAX_ATTEMPTS",
    "DaskExecutor",
    "ProcessExecutor",
    "dask_client",
    "make_executor",
    "worker_main",
]
