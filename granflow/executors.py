"""Executors: run tasks and report each one's outcome as it ends, with one way to stop.

A :class:`Task` is ``fn(arg, stop) -> outcome dict`` (``status``, ``message``, ...) named by
its ``key``; ``stop.is_set()`` tells a running task to end early. An executor (the
:class:`Executor` protocol) takes tasks with ``start``, yields ``(key, outcome)`` from
``outcomes`` as they end, and on ``stop`` drops the tasks not started and asks the running
ones to stop. :func:`drive` is the loop over an executor (Ctrl-C included) that every caller
uses. The executors here run in this process (:class:`InlineExecutor`,
:class:`ThreadExecutor`); :func:`run_members_threads` is how an engine runs the realisations
of one run in threads. The executors over local worker processes and dask.distributed are
the runs layer's (:mod:`granflow.runs.workers`).
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import attrs

#: after Ctrl-C, how long the driver waits for running members to stop (seconds)
STOP_GRACE_SECONDS = 30.0


@attrs.frozen
class Task:
    """A member to run: ``fn(arg, stop) -> outcome dict``, named by ``key``."""

    key: tuple
    fn: Callable[..., dict[str, Any]]
    arg: Any


def died(why: str, status: str = "failed") -> dict[str, Any]:
    """The outcome of a task that did not run to its end (it never started, or what ran it
    is gone): ``status`` with ``why`` as its message, finished now (UTC, ISO 8601)."""
    finished = datetime.now(UTC).isoformat(timespec="seconds")
    return {"status": status, "message": why, "finished": finished, "seconds": 0.0}


class Executor(Protocol):
    """What :func:`drive` needs of an executor."""

    name: str

    def start(self, tasks: Sequence[Task]) -> None:
        """Queue ``tasks`` to run."""

    def outcomes(self, deadline: float | None = None) -> Iterator[tuple[tuple, dict]]:
        """``(key, outcome)`` of each task as it ends (until ``deadline``, a
        ``time.monotonic()`` value, when given)."""

    def stop(self) -> None:
        """Drop the tasks not started; ask the running ones to stop."""

    def cancel(self) -> None:
        """Drop the tasks not started."""

    def close(self) -> None:
        """Release what the executor holds (threads, processes, a client)."""


def failure(exc: BaseException) -> tuple[str, str]:
    """``(message, traceback)`` of an exception a task raised that is not a granflow error: its
    type, its text on one line and where it was raised; the traceback's last 4000 characters."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}{where}", "".join(traceback.format_exception(exc))[-4000:]


class InlineExecutor:
    """Members one after the other in this process (Ctrl-C reaches the member itself)."""

    name = "inline"

    def __init__(self):
        self.stop_flag = threading.Event()
        self.queue: collections.deque[Task] = collections.deque()

    def start(self, tasks: Sequence[Task]) -> None:
        self.queue.extend(tasks)

    def outcomes(self, deadline: float | None = None) -> Iterator[tuple[tuple, dict]]:
        while self.queue and not self.stop_flag.is_set():
            task = self.queue.popleft()
            out = task.fn(task.arg, self.stop_flag)
            out.setdefault("worker", "inline")
            yield task.key, out

    def stop(self) -> None:
        self.stop_flag.set()
        self.queue.clear()

    def cancel(self) -> None:
        self.queue.clear()

    def close(self) -> None:
        pass


class ThreadExecutor:
    """Members in ``workers`` threads of this process (they share nothing; the particle
    kernels release the GIL)."""

    name = "threads"

    def __init__(self, workers: int):
        from concurrent.futures import ThreadPoolExecutor

        self.stop_flag = threading.Event()
        self.pool = ThreadPoolExecutor(max_workers=max(1, int(workers)))
        self.futures: dict = {}

    def _call(self, task: Task):
        if self.stop_flag.is_set():
            return died("stopped before it started", "interrupted")
        try:
            out = task.fn(task.arg, self.stop_flag)
        except BaseException as exc:  # (a member of a run raises its own error)
            out = {"status": "failed", "message": str(exc), "error": exc}
        out.setdefault("worker", threading.current_thread().name)
        return out

    def start(self, tasks: Sequence[Task]) -> None:
        for t in tasks:
            self.futures[self.pool.submit(self._call, t)] = t.key

    def outcomes(self, deadline: float | None = None) -> Iterator[tuple[tuple, dict]]:
        from concurrent.futures import FIRST_COMPLETED, wait

        while self.futures:
            timeout = 0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic()))
            done, _ = wait(list(self.futures), timeout=timeout, return_when=FIRST_COMPLETED)
            for f in done:
                key = self.futures.pop(f)
                if f.cancelled():
                    continue
                yield key, f.result()
            if deadline is not None and time.monotonic() >= deadline:
                return

    def stop(self) -> None:
        self.stop_flag.set()
        self.cancel()

    def cancel(self) -> None:
        for f in list(self.futures):
            if f.cancel():
                self.futures.pop(f)

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


def drive(
    executor,
    tasks: Sequence[Task],
    on_outcome: Callable[[tuple, dict], None],
    *,
    progress=None,
    grace: float = STOP_GRACE_SECONDS,
) -> None:
    """Run ``tasks`` on ``executor``, calling ``on_outcome(key, outcome)`` as each ends.

    On Ctrl-C (KeyboardInterrupt, SIGTERM turned into it): members not started are dropped,
    running ones are asked to stop and their outcomes (``interrupted``, with what they
    wrote) are taken for up to ``grace`` seconds (a second Ctrl-C stops waiting); then the
    KeyboardInterrupt goes on."""
    try:
        executor.start(tasks)
        for key, out in executor.outcomes():
            on_outcome(key, out)
            if progress is not None:
                progress(out)
    except KeyboardInterrupt:
        executor.stop()
        with contextlib.suppress(KeyboardInterrupt):
            for key, out in executor.outcomes(deadline=time.monotonic() + grace):
                on_outcome(key, out)
                if progress is not None:
                    progress(out)
        raise
    finally:
        executor.cancel()
        executor.close()


def run_members_threads(run_one: Callable[[int, Any], Any], members: Sequence[int], workers: int):
    """The realisations of one run (``particles.realizations``) through the ensemble path:
    ``run_one(k, stop)`` for every member, inline (``workers == 1``) or in threads. A failed
    member does not stop the others; the first failure is raised once all have ended (the
    run is then ``failed``), Ctrl-C stops them all (``interrupted``)."""

    def job(k, stop):
        try:
            run_one(k, stop)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:
            return {"status": "failed", "message": str(exc), "error": exc}
        return {"status": "complete"}

    tasks = [Task((k,), job, k) for k in members]
    workers = min(int(workers), max(1, len(tasks)))
    errors: list[BaseException] = []

    def note(key, out):
        if out.get("error") is not None:
            errors.append(out["error"])

    if workers <= 1:
        # in this process: Ctrl-C reaches the member itself (it ends interrupted and raises)
        for t in tasks:
            note(t.key, t.fn(t.arg, None))
    else:
        drive(ThreadExecutor(workers), tasks, note)
    if errors:
        raise errors[0]
