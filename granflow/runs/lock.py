"""One live writer per run store: the lock file ``RUN.zarr.lock`` beside the store.

A writer (:class:`~granflow.runs.writer.StoreWriter` of a root store: a new run, an
``--overwrite`` or a ``--resume``) takes the lock before it touches the store and keeps it
until the final status is written. The lock is a small JSON file (pid, host, boot id, the
process start time, a random token, when it was taken) that appears atomically with its
whole content: it is written to a private temporary file and hard-linked to its name (the
link fails when the name exists, as ``O_CREAT | O_EXCL`` would, also over NFS). Its
modification time is the *heartbeat*: the owner touches it at its flushes and every
:data:`HEARTBEAT_SECONDS` from a daemon thread.

Whether the owner still lives:

- on the same host, from the pid (and, on Linux, the boot id and the process start time, so
  a pid reused after the writer died is not taken for it); inside the owning process, from
  whether one of its writers still holds the token;
- on another host, from the heartbeat: older than :data:`STALE_SECONDS` is stale.

A writer that finds a live owner is refused with one line naming its pid and host; a dead or
stale owner's lock is taken over (under a short ``.takeover`` directory, so two writers cannot
both take over the same dead lock). The owner checks at every flush that the lock is still its
own (the same file) and raises :class:`~granflow.runs.store.StoreError` when it is not, so a
writer that lost its store fails instead of writing on. Realisations (``members/<k>/``,
written by threads of the owning process or by other processes) are covered by the root's
lock: their writers carry its token and check it.

Why beside the store and not inside: zarr warns about any file in a group that is not a
zarr node, and an ``--overwrite`` clears the store's directory; a lock beside it survives
both and is left behind by a killed writer for every reader to judge.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import os
import secrets
import socket
import threading
import time
import weakref
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError

#: a writer on another host whose heartbeat is older than this is presumed dead (seconds)
STALE_SECONDS = 3600.0
#: how often the owner's daemon thread touches the lock (seconds)
HEARTBEAT_SECONDS = 30.0
#: shortest interval between two heartbeats from flushes (seconds)
BEAT_AT_FLUSH_SECONDS = 2.0
#: a lock file that names no owner is taken over once it is this old (seconds)
UNKNOWN_OWNER_SECONDS = 60.0
#: a ``.takeover`` directory older than this was left by a killed writer (seconds)
TAKEOVER_SECONDS = 10.0
#: the longest a writer waits for another one taking over a dead lock (seconds)
ACQUIRE_SECONDS = 5.0

LIVE, DEAD, STALE = "live", "dead", "stale"

# the tokens of the locks this process holds (a lock of this pid with another token was left
# by a writer of this process that is gone)
_HELD: set[str] = set()


def _store_error(message: str) -> GranflowError:
    """A :class:`granflow.runs.store.StoreError` (imported late: the store imports this)."""
    from granflow.runs.store import StoreError

    return StoreError(message)


def lock_path(store) -> Path:
    """The lock file of ``store``: ``<store>.lock`` beside it (symbolic links resolved, so
    two names of one store share one lock)."""
    p = Path(os.path.realpath(os.fspath(store)))
    return p.with_name(p.name + ".lock")


@functools.lru_cache(maxsize=1)
def _boot_id() -> str:
    try:
        with open("/proc/sys/kernel/random/boot_id") as f:
            return f.read().strip()
    except OSError:
        return ""


def _start_ticks(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot, Linux), or None."""
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as f:
            data = f.read()
        return int(data.rsplit(b")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def host_name() -> str:
    return socket.gethostname()


def pid_alive(pid: Any) -> bool:
    """Whether a process ``pid`` exists on this host (another user's counts)."""
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


class LockInfo:
    """What a lock file says: its owner and heartbeat (the file's modification time)."""

    def __init__(self, path: Path, data: dict[str, Any], mtime: float, ident: tuple[int, int]):
        self.path = path
        self.data = data
        self.heartbeat = mtime
        self.ident = ident

    @property
    def pid(self):
        return self.data.get("pid")

    @property
    def host(self) -> str:
        return str(self.data.get("host", ""))

    @property
    def token(self) -> str:
        return str(self.data.get("token", ""))

    def age(self) -> float:
        """Seconds since the last heartbeat."""
        return max(0.0, time.time() - self.heartbeat)

    def state(self) -> str:
        """``"live"``, ``"dead"`` (the owner is known to be gone) or ``"stale"`` (another
        host's owner, or an unreadable lock, without a heartbeat for :data:`STALE_SECONDS`)."""
        pid = self.pid
        if self.host == host_name() and isinstance(pid, int):
            boot = self.data.get("boot_id")
            if boot and _boot_id() and boot != _boot_id():
                return DEAD  # the host was rebooted since
            if pid == os.getpid():
                return LIVE if self.token in _HELD else DEAD
            if not pid_alive(pid):
                return DEAD
            ticks = self.data.get("start_ticks")
            if isinstance(ticks, int):
                now = _start_ticks(pid)
                if now is not None and now != ticks:
                    return DEAD  # the pid was reused by another process
            return LIVE
        if not self.host or not isinstance(pid, int):
            # no owner in it (not a granflow lock, or one caught being written without hard
            # links): live only while it is new
            return STALE if self.age() > UNKNOWN_OWNER_SECONDS else LIVE
        return STALE if self.age() > STALE_SECONDS else LIVE

    def owner(self) -> str:
        """``"process 123 on host"`` (and the heartbeat's age)."""
        if not self.host or not isinstance(self.pid, int):
            age = self.age()
            return f"an unknown writer (its lock file names no process; written {age:.0f} s ago)"
        return f"process {self.pid} on {self.host} (heartbeat {self.age():.0f} s ago)"


def read_lock(store) -> LockInfo | None:
    """The lock of ``store``, or None when it has none."""
    return _read(lock_path(store))


def _read(path: Path) -> LockInfo | None:
    """The lock file at ``path`` (None when there is none; :class:`~granflow.runs.store.StoreError`
    when the name is taken by something that is not a readable file)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(65536)
            st = os.fstat(f.fileno())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise _store_error(
            f"the lock {str(path)!r} of a run store cannot be read ({exc}); expected a lock "
            "file: remove it if no run writes the store"
        ) from None
    try:
        data = json.loads(raw)
        if not isinstance(data, dict):
            data = {}
    except ValueError:
        data = {}  # not a granflow lock: judged by its age alone
    return LockInfo(path, data, st.st_mtime, (st.st_ino, st.st_dev))


def writer_state(store) -> tuple[str, LockInfo | None]:
    """``(state, lock)`` of the writer of ``store``: ``"none"`` when it has no lock file,
    else :meth:`LockInfo.state`."""
    try:
        info = read_lock(store)
    except GranflowError:  # (its name taken by something else: no writer can vouch for it)
        return STALE, None
    if info is None:
        return "none", None
    return info.state(), info


def _beat(path: str, ident: tuple[int, int], stop: threading.Event, period: float) -> None:
    while not stop.wait(period):
        try:
            st = os.stat(path)
            if (st.st_ino, st.st_dev) != ident:
                return  # no longer ours
            os.utime(path)
        except OSError:
            return


class StoreLock:
    """A root store's lock held by this process (:meth:`acquire`), or a member writer's view
    of its root's lock (:meth:`member`): ``check`` raises when it is no longer held."""

    def __init__(self, store, token: str, *, owner: bool, ident=None, content: bytes = b""):
        self.store = Path(store)
        self.path = lock_path(store)
        self.token = token
        self.owner = owner
        self._ident = ident
        self._content = content
        self._last_beat = time.monotonic()
        self._stop = threading.Event()
        self._released = False
        if owner:
            _HELD.add(token)
            # a lock object dropped without release: its writer is gone (the file stays, and
            # readers in this process then see a dead writer)
            self._finalizer = weakref.finalize(self, _forget, token, self._stop)
            t = threading.Thread(
                target=_beat,
                args=(str(self.path), ident, self._stop, HEARTBEAT_SECONDS),
                name="granflow-store-heartbeat",
                daemon=True,
            )
            t.start()

    # -- taking it
    @classmethod
    def acquire(cls, store, *, busy: str = "") -> StoreLock:
        """Take the lock of ``store`` (a live owner: :class:`~granflow.runs.store.StoreError` naming
        it; a dead or stale one: taken over)."""
        path = lock_path(store)
        token = secrets.token_hex(16)
        data = {
            "pid": os.getpid(),
            "host": host_name(),
            "boot_id": _boot_id(),
            "start_ticks": _start_ticks(os.getpid()),
            "token": token,
            "taken": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "store": str(Path(os.path.realpath(os.fspath(store)))),
        }
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{token}.tmp")
            content = json.dumps(data).encode()
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            with os.fdopen(fd, "wb") as f:
                f.write(content)
        except OSError as exc:
            raise _store_error(f"cannot write run store {str(store)!r}: {exc}") from None
        # held before it is taken: another thread of this process that reads the new lock
        # before this one has returned must find it held, not left by a gone writer
        _HELD.add(token)
        taken = False
        try:
            deadline = time.monotonic() + ACQUIRE_SECONDS
            while True:
                if time.monotonic() > deadline:
                    raise _store_error(
                        f"cannot take the lock {str(path)!r} of run store {str(store)!r}: "
                        f"other writers kept taking it for {ACQUIRE_SECONDS:.0f} s"
                    )
                try:
                    ident = _create(tmp, path)
                    taken = True
                    return cls(store, token, owner=True, ident=ident, content=content)
                except FileExistsError:
                    pass
                except OSError as exc:
                    raise _store_error(
                        f"cannot take the lock {str(path)!r} of run store {str(store)!r}: {exc}"
                    ) from None
                holder = _read(path)
                if holder is None:
                    continue  # released in between
                if holder.state() == LIVE:
                    what = busy or "cannot be written"
                    raise _store_error(
                        f"run store {str(store)!r} is still being written by {holder.owner()}: "
                        f"it {what} until that run ends (stop it first, or choose another "
                        f"output); its lock is {str(path)!r}"
                    )
                if not _remove_dead(path, holder):
                    time.sleep(0.02)  # another writer is taking it over
        finally:
            if not taken:
                _HELD.discard(token)
            try:
                os.unlink(tmp)
            except OSError:
                pass

    @classmethod
    def member(cls, store, token: str) -> StoreLock:
        """The view of the root's lock a realisation's writer checks (owns nothing)."""
        return cls(store, token, owner=False)

    # -- holding it
    def holder(self) -> LockInfo | None:
        return read_lock(self.store)

    def lost(self) -> str:
        """Why this lock is no longer held ("" while it is)."""
        if self._released and self.owner:
            return "its lock was released"
        if self.owner:
            # the same file with the same content (a file put in its place may have the same
            # inode number: the content says whose it is)
            try:
                with open(self.path, "rb") as f:
                    same = os.fstat(f.fileno()).st_ino == self._ident[0]
                    if same and f.read(len(self._content) + 1) == self._content:
                        return ""
            except FileNotFoundError:
                return f"its lock {str(self.path)!r} was removed"
            except OSError as exc:
                return f"its lock {str(self.path)!r} cannot be read: {exc}"
        info = self.holder()
        if info is None:
            return f"its lock {str(self.path)!r} was removed"
        if info.token == self.token:
            return ""
        return f"the store is now locked by {info.owner()}"

    def check(self) -> None:
        """Raise :class:`~granflow.runs.store.StoreError` when this lock is no longer held; else
        beat."""
        why = self.lost()
        if why:
            raise _store_error(
                f"run store {str(self.store)!r} was taken from this writer (pid {os.getpid()}): "
                f"{why}; stopping without writing to it"
            )
        self.beat()

    def beat(self) -> None:
        """Refresh the heartbeat (at most every :data:`BEAT_AT_FLUSH_SECONDS`)."""
        if not self.owner:
            return
        now = time.monotonic()
        if now - self._last_beat >= BEAT_AT_FLUSH_SECONDS:
            self._last_beat = now
            try:
                os.utime(self.path)
            except OSError:
                pass

    def release(self) -> None:
        """Remove the lock if it is still this one's."""
        if not self.owner or self._released:
            return
        mine = self.lost() == ""
        self._released = True
        self._stop.set()
        _HELD.discard(self.token)
        if mine:
            with contextlib.suppress(OSError):
                os.unlink(self.path)

    def forget(self) -> None:
        """Stop holding the lock without removing it (the writer could not write its final
        status: readers then see a dead writer, as after a kill)."""
        if not self.owner or self._released:
            return
        self._released = True
        self._stop.set()
        _HELD.discard(self.token)


def _create(tmp: Path, path: Path) -> tuple[int, int]:
    """Give the complete lock file ``tmp`` the name ``path`` atomically (FileExistsError when
    the name exists): a hard link, or, on a file system without them, ``O_EXCL`` and a
    copy of the content (an instant where the lock is empty: readers judge it by its age)."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
            raise
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(tmp.read_bytes())
    st = os.stat(path)
    return (st.st_ino, st.st_dev)


def _forget(token: str, stop: threading.Event) -> None:
    stop.set()
    _HELD.discard(token)


def _remove_dead(path: Path, holder: LockInfo) -> bool:
    """Remove the dead or stale lock ``holder`` (if it is still the one there) under the
    ``.takeover`` directory; False when another writer is taking it over."""
    mutex = path.with_name(path.name + ".takeover")
    try:
        os.mkdir(mutex)
    except FileExistsError:
        try:
            if time.time() - os.stat(mutex).st_mtime > TAKEOVER_SECONDS:
                os.rmdir(mutex)  # left by a writer killed while taking over
        except OSError:
            pass
        return False
    except OSError:
        return False
    try:
        now = _read(path)
        if now is not None and now.ident == holder.ident and now.token == holder.token:
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass
        return True
    finally:
        try:
            os.rmdir(mutex)
        except OSError:
            pass


def is_held_here(token: str) -> bool:
    """Whether a writer of this process holds the lock with ``token``."""
    return token in _HELD
