"""Member leases: one writer at a time for each member's group of a sweep store.

A member's group ``points/<i>/members/<k>/`` is written by one task at a time, the holder of
its lease ``SWEEP.zarr.leases/<i>.<k>.lease`` (:func:`leases_dir`): a file with its pid,
host and a heartbeat every :data:`LEASE_BEAT_SECONDS`, taken over when its holder is dead,
on this host, or has not beaten for :data:`LEASE_STALE_SECONDS`, on another. A lease is
short-lived, unlike a run store's lock (:mod:`granflow.runs.lock`): a member rerun on another
host waits at most about a minute.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from granflow.runs import lock as _lock
from granflow.runs.store import StoreError, _now

#: a lease's heartbeat (seconds) and the age after which another host's lease is stale
LEASE_BEAT_SECONDS = 10.0
LEASE_STALE_SECONDS = 60.0
#: how long a member waits for a live lease holder to let go (seconds)
LEASE_WAIT_SECONDS = LEASE_STALE_SECONDS + 2 * LEASE_BEAT_SECONDS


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


class Lease:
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


__all__ = [
    "LEASE_BEAT_SECONDS",
    "LEASE_STALE_SECONDS",
    "LEASE_WAIT_SECONDS",
    "Lease",
    "MemberBusy",
    "leases_dir",
]
