"""Writing a ``granflow-run/1`` store: :class:`StoreWriter`, its commit protocol, and the
realisations' mean (:func:`write_member_mean`).

:class:`StoreWriter` is the hook that writes a store while a solver runs: records are buffered
and flushed at least every ``flush_seconds`` of wall time and at every profile (a kill loses
at most about a second of records); ``finish`` writes the final status. Ctrl-C or SIGTERM
during a write takes effect when the write is done (zarr writes in a background thread: an
abandoned write could otherwise land after the final status and undo it).

One live writer per store
    A root writer takes the store's lock (:mod:`granflow.runs.lock`) when it is made, before
    it looks at or touches the store, and keeps it until its final status is written; it
    checks at every flush, checkpoint and at ``finish`` that the lock is still its own and
    that the store's directory is still the one it created, and raises :class:`StoreError`
    (and writes nothing more) when not. Member writers (``members/<k>/``) carry the root's
    lock token and check it the same way.

Commit protocol (what a reader can see)
    A flush writes rows ``[n0, n1)`` of every series array (and, with a profile, one row of
    every profile array) so that no reader ever sees a torn row:

    1. the data: each array's new rows are written into its chunk files while its stored
       shape still says ``n0`` rows (rows beyond an array's shape are invisible to every
       reader). Series and profile chunks are stored raw (no compression), so the rows are
       written in place (``pwrite``; a new chunk file appears by a rename); the compressed
       arrays of a store written by an older granflow go through zarr (chunks replaced by
       renames);
    2. the shapes: every array's ``zarr.json`` is padded to a fixed size (1 KiB) and
       overwritten in place by one ``pwrite`` each, all files opened first so that the
       writes follow each other within microseconds (a single write of less than a page
       is never torn by a kill);
    3. each group's *consolidated metadata* (all its arrays' shapes in the group's one
       ``zarr.json``) is written to a temporary file and renamed into place, then the
       root's ``n_records`` / ``n_profiles`` likewise (the root last), its ``zarr.json``
       carrying the consolidated metadata of the whole hierarchy (the series and profile
       shapes of this commit, the other nodes as the writer last scanned them: at its start,
       after each checkpoint, snapshot and kept state, and at ``finish``).

    The pre-shear records (``preshear/``, :meth:`StoreWriter.preshear`) are committed the
    same way, with the count ``n_preshear``.

    What readers see:

    - :func:`~granflow.runs.store.open_run` reads ``min(shape, n_records)`` rows: the
      committed records, all arrays alike, at every instant;
    - a reader that uses the root's consolidated metadata (``xarray.open_zarr`` and plain
      ``zarr.open_group`` by default) reads every shape and ``n_records`` from one file, so
      all series arrays share one length, ``n_records``, at every instant; one that opens
      ``series/`` on its own reads the shapes from that group's file (after a kill between
      the group's rename and the root's: one flush more than ``n_records``, whole rows).
      While realisations are written (``members/<k>/``, by other writers) the root carries
      no consolidated metadata (it could not follow them): readers fall back to the nodes'
      own (xarray with a warning); ``finish`` writes it for the whole store;
    - what remains: a reader that opens each array's own ``zarr.json``
      (``consolidated=False``) can, for a kill landing within the microseconds of step 2,
      find arrays one flush apart in length (every row it sees is whole; ``--resume``
      makes the shapes equal again), and a *live* such reader could in principle read a
      ``zarr.json`` in the middle of its overwrite (an error; reading again works). A
      store that is not on a local file system is written with plain zarr calls, without
      these guarantees.
    - a flush costs one ``pwrite`` per array and two or three renames (the flush before
      this protocol: a rename per chunk and per ``zarr.json``).

Resume
    A resumed writer never discards a committed record: it rewrites the rows from the
    checkpoint's ``n_records`` on in place (a particle run resumes bit-for-bit, so with the
    same values), and the committed ``n_records``/``n_profiles`` only grow once the rewritten
    rows pass them. A resumed run that ends ``complete`` with fewer rows than were committed
    (a solver that does not resume bit-for-bit) is cut to its own rows.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import secrets
import signal
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granflow.hooks import SERIES, SERIES_UNITS, Hook, ProfileRecord, RunInfo
from granflow.runs import lock as _lock
from granflow.runs.statistics import align_series, mean_stderr, profile_statistics
from granflow.runs.store import (
    PROFILE_DIMS,
    PROFILE_FIELDS,
    SCHEMA,
    SERIES_DIMS,
    STATUSES,
    Run,
    StoreError,
    _count,
    _create_series,
    _current_slot,
    _json,
    _member_keys,
    _now,
    _open_root,
    _require_group,
    _version,
    array_attrs,
    is_store,
    scene_digest,
)
from granflow.states import remove_node

_DEFERRED = (signal.SIGINT, signal.SIGTERM)
#: longest wall time between two writes of the root's ``phase`` attribute (seconds)
PHASE_SECONDS = 10.0


@contextlib.contextmanager
def _signals_deferred():
    """Hold Ctrl-C and SIGTERM while the block runs, then act on the first one that came.

    Only Python-level handlers (``default_int_handler``, the CLI's SIGTERM handler) are
    deferred; an ignored or default (process-killing) disposition is left as it is. Outside
    the main thread there is nothing to do (signals interrupt the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list = []
    previous = {}
    for sig in _DEFERRED:
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = signal.signal(sig, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            signum, frame = caught[0]
            previous[signum](signum, frame)


def _uninterrupted(fn):
    """Run a writer method with :func:`_signals_deferred`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _signals_deferred():
            return fn(*args, **kwargs)

    return wrapper


def _timed(fn):
    """Add the wall time of a writer method to ``self.seconds``."""

    def wrapper(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(self, *args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


# ----------------------------------------------------------------------------- commits


def _local_dir(node) -> Path | None:
    """The directory of a zarr array or group in a local store (None for another store)."""
    try:
        from zarr.storage import LocalStore

        sp = node.store_path
        if isinstance(sp.store, LocalStore):
            return Path(sp.store.root) / sp.path if sp.path else Path(sp.store.root)
    except (ImportError, AttributeError):
        pass
    return None


def _meta_doc(arr) -> dict[str, Any]:
    """An array's ``zarr.json`` as a dict (read once; only ``shape`` changes later)."""
    from zarr.core.buffer import default_buffer_prototype

    buf = arr.metadata.to_buffer_dict(default_buffer_prototype())["zarr.json"]
    return json.loads(buf.to_bytes())


def _write_data(writes) -> None:
    """Write each ``(array, selection, values, shape)`` into the array's chunks as if the
    array had ``shape`` already, without changing its stored shape (rows beyond it stay
    invisible until :func:`_rename_all` commits the shape). All arrays at once, through
    zarr's asynchronous API."""
    try:
        import asyncio

        from zarr.core.array import _setitem
        from zarr.core.sync import sync

        jobs = []
        for arr, sel, values, shape in writes:
            a = arr._async_array
            meta = a.metadata
            if tuple(meta.shape) != tuple(shape):
                meta = meta.update_shape(tuple(shape))
            jobs.append((a, meta, sel, values))
    except (ImportError, AttributeError):  # pragma: no cover - another zarr 3 layout
        _write_all(writes)
        return

    async def every():
        await asyncio.gather(
            *(_setitem(a.store_path, m, a.codec_pipeline, a.config, s, v) for a, m, s, v in jobs)
        )

    sync(every())


def _write_all(writes) -> None:
    """The plain zarr way (resize, then write): every zarr store, without the guarantees of
    the commit protocol (readers may see an array grown and not yet written)."""
    for arr, sel, values, shape in writes:
        if tuple(arr.shape) != tuple(shape):
            arr.resize(shape)
        arr[sel] = values


def _rename_all(files: list[tuple[Path, Path]]) -> None:
    """Rename every prepared ``(temporary, final)`` file into place, in order."""
    for tmp, dst in files:
        os.replace(tmp, dst)


#: per-array ``zarr.json`` files are padded with spaces to a multiple of this size, so a
#: new shape is written over the old one in place with one ``pwrite`` (a page: a kill
#: cannot tear it) instead of a rename (which costs milliseconds on ext4 or NFS)
META_BLOCK = 1024


class _Node:
    """A zarr group the writer keeps committing (the root, ``series/``, ``profiles/``): its
    directory, its attributes and, for an arrays group, its arrays, their ``zarr.json`` and
    the padded size of those files (0 until the writer has written them)."""

    def __init__(self, group, arrays: dict[str, Any] | None = None):
        self.group = group
        self.dir = _local_dir(group)
        self.arrays: dict[str, Any] = dict(arrays or {})
        self.docs: dict[str, dict] = {}
        self.sizes: dict[str, int] = {}
        self.attrs = dict(group.attrs.asdict())
        if self.dir is not None:
            self.docs = {name: _meta_doc(a) for name, a in self.arrays.items()}


class _Committer:
    """One commit's metadata: array files written over in place, then files prepared in a
    scratch directory inside the store and renamed into place (the groups' consolidated
    metadata, the root's attributes, in that order); zarr's in-memory metadata kept in step.
    """

    def __init__(self, scratch: Path | None):
        self.scratch = scratch
        self.token = secrets.token_hex(6)
        self.count = 0
        self.inplace: list[tuple[Path, bytes]] = []
        self.files: list[tuple[Path, Path]] = []
        self.after: list = []

    def _tmp(self, data: bytes) -> Path:
        self.count += 1
        tmp = self.scratch / f".granflow-{self.token}-{self.count}.partial"
        with open(tmp, "wb") as f:
            f.write(data)
        return tmp

    def shapes(self, node: _Node, shapes: Mapping[str, tuple], consolidate: bool = True) -> None:
        """New shapes of arrays of ``node`` (and the group's consolidated metadata)."""
        for name, shape in shapes.items():
            arr = node.arrays[name]
            shape = tuple(int(n) for n in shape)
            size = node.sizes.get(name, 0)
            if tuple(arr.shape) == shape and size:
                continue
            doc = dict(node.docs[name])
            doc["shape"] = list(shape)
            node.docs[name] = doc
            data = json.dumps(doc).encode()
            dst = node.dir / name / "zarr.json"
            if not size:  # the first time: padded to cover the file zarr wrote
                try:
                    now = os.stat(dst).st_size
                except OSError:
                    now = 0
                size = -(-max(len(data) + 64, now) // META_BLOCK) * META_BLOCK
                node.sizes[name] = size
            if len(data) <= size <= 4096:
                self.inplace.append((dst, data.ljust(size)))
            else:  # (a file longer than a page: through a rename)
                size = -(-(len(data) + 64) // META_BLOCK) * META_BLOCK
                node.sizes[name] = size
                self.files.append((self._tmp(data.ljust(size)), dst))
            if tuple(arr.shape) != shape:
                self.after.append((arr, shape))
        if consolidate:
            self.consolidated(node)

    def consolidated(self, node: _Node) -> None:
        doc = {
            "attributes": node.attrs,
            "zarr_format": 3,
            "consolidated_metadata": {
                "kind": "inline",
                "must_understand": False,
                "metadata": node.docs,
            },
            "node_type": "group",
        }
        self.files.append((self._tmp(json.dumps(doc).encode()), node.dir / "zarr.json"))

    def root(
        self, node: _Node, updates: Mapping[str, Any], consolidated: dict | None = None
    ) -> None:
        """The root's attributes (with ``updates``) and, given, the hierarchy's consolidated
        metadata (``path -> zarr.json document``, as ``zarr.consolidate_metadata`` writes)."""
        node.attrs.update(updates)
        doc: dict[str, Any] = {"attributes": node.attrs, "zarr_format": 3}
        if consolidated is not None:
            doc["consolidated_metadata"] = {
                "kind": "inline",
                "must_understand": False,
                "metadata": consolidated,
            }
        doc["node_type"] = "group"
        self.files.append((self._tmp(json.dumps(doc).encode()), node.dir / "zarr.json"))
        self.after.append((node, None))

    def commit(self) -> None:
        try:
            _overwrite_all(self.inplace)
            _rename_all(self.files)
        finally:
            for tmp, _ in self.files:
                with contextlib.suppress(OSError):
                    tmp.unlink()  # (only those left by a failed rename)
        for obj, shape in self.after:
            if shape is not None:
                a = obj._async_array
                object.__setattr__(a, "metadata", a.metadata.update_shape(shape))
            else:
                g = obj.group._async_group
                attrs = dict(obj.attrs)
                object.__setattr__(g, "metadata", dataclasses.replace(g.metadata, attributes=attrs))


def _scan_nodes(root: Path, skip: tuple[str, ...] = ()) -> dict[str, dict]:
    """Every node's ``zarr.json`` below ``root`` (``"a/b" -> document``; groups without their
    own consolidated metadata, the subtrees of ``skip`` left out), for the root's
    consolidated metadata. A node whose file cannot be read is left out."""
    out: dict[str, dict] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        if rel == ".":
            dirnames[:] = sorted(d for d in dirnames if d not in skip)
            continue
        if "zarr.json" not in filenames:
            dirnames[:] = []
            continue
        try:
            with open(os.path.join(dirpath, "zarr.json"), "rb") as f:
                doc = json.load(f)
        except (OSError, ValueError):
            dirnames[:] = []
            continue
        if doc.get("node_type") == "array":
            dirnames[:] = []  # (its chunks)
        else:
            doc.pop("consolidated_metadata", None)
            dirnames.sort()
        out[rel.replace(os.sep, "/")] = doc
    return out


def _overwrite_all(items: list[tuple[Path, bytes]]) -> None:
    """Write each ``(path, data)`` over the start of its file, every file opened first so
    that the writes follow each other within microseconds."""
    fds = []
    try:
        for path, _ in items:
            fds.append(os.open(path, os.O_WRONLY))
        for fd, (_, data) in zip(fds, items):
            os.pwrite(fd, data, 0)
    finally:
        for fd in fds:
            os.close(fd)


def _inplace_rows(arr) -> int | None:
    """The rows per chunk of an array whose chunks hold whole rows of raw little-endian
    float64 values (no compression) in a local store: its new rows are written into the
    chunk files in place (rows beyond the array's shape are invisible), else None."""
    try:
        meta = arr.metadata
        chunks = tuple(int(c) for c in meta.chunk_grid.chunk_shape)
        if (
            arr.ndim not in (1, 2)
            or chunks[1:] != tuple(arr.shape[1:])
            or _local_dir(arr) is None
            or meta.data_type.to_native_dtype() != np.dtype("<f8")
            or [c.to_dict() for c in meta.codecs]
            != [{"name": "bytes", "configuration": {"endian": "little"}}]
        ):
            return None
        return chunks[0]
    except (AttributeError, TypeError, ValueError, IndexError):
        return None


def _write_rows(arr, chunk: int, n0: int, values: np.ndarray) -> None:
    """Rows ``[n0, n0 + len(values))`` of an :func:`_inplace_rows` array, written into its
    chunk files (a new chunk file, filled with the fill value, appears by a rename)."""
    d = _local_dir(arr)
    row_shape = tuple(arr.shape[1:])
    values = np.asarray(values, dtype="<f8").reshape((-1, *row_shape))
    row_bytes = 8 * int(np.prod(row_shape, dtype=int))
    n1 = n0 + values.shape[0]
    for ci in range(n0 // chunk, (n1 - 1) // chunk + 1):
        lo, hi = max(n0, ci * chunk), min(n1, (ci + 1) * chunk)
        path = d / arr.metadata.encode_chunk_key((ci,) + (0,) * len(row_shape))
        part = values[lo - n0 : hi - n0]
        try:
            fd = os.open(path, os.O_WRONLY)
        except FileNotFoundError:
            full = np.full((chunk, *row_shape), arr.fill_value, dtype="<f8")
            full[lo - ci * chunk : hi - ci * chunk] = part
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".granflow-{secrets.token_hex(6)}.partial")
            tmp.write_bytes(full.tobytes())
            os.replace(tmp, path)
            continue
        try:
            os.pwrite(fd, part.tobytes(), (lo - ci * chunk) * row_bytes)
        finally:
            os.close(fd)


def _sweep_partials(dirs) -> None:
    """Remove the temporary files a killed writer left (this writer's, and zarr's own
    ``zarr.<uuid>.partial``): a resumed writer owns the store."""
    for d in dirs:
        try:
            for p in Path(d).glob("*.partial"):
                with contextlib.suppress(OSError):
                    p.unlink()
        except OSError:
            pass


# ----------------------------------------------------------------------------- the writer


class StoreWriter(Hook):
    """The hook that writes a ``granflow-run/1`` store while a solver runs.

    Parameters
    ----------
    path : str or Path
        The store (a directory, conventionally ``*.zarr``).
    overwrite : bool
        Replace an existing store; otherwise an existing store is an error.
    member : int, optional
        Write realisation ``member`` as ``members/<member>/`` inside ``path`` (a complete run
        store of the same schema; the root is not touched).
    resume : bool
        Continue the store from its last checkpoint: the records and profiles from the
        checkpoint on are written again in place (nothing committed is dropped first), the
        status goes back to ``running``.
    flush_seconds : float
        Longest wall time between two writes of buffered records.
    lock_token : str, optional
        For a member writer: the token of the root writer's lock (:meth:`for_member` passes
        it); a member writer without one uses the lock a writer of this process holds, or
        takes the store's lock itself.

    A root writer takes the store's lock when it is made (:mod:`granflow.runs.lock`): a
    store another live process writes is refused with :class:`StoreError` naming it. After
    a writer lost its store (its lock taken or removed, the store deleted) it writes nothing
    more; the error is raised by the flush that found it and kept as :attr:`error`.
    """

    def __init__(
        self,
        path,
        *,
        overwrite: bool = False,
        member: int | None = None,
        resume: bool = False,
        flush_seconds: float = 1.0,
        lock_token: str | None = None,
    ):
        self.path = Path(path)
        self.overwrite = overwrite
        self.member = member
        self.resume = resume
        self.flush_seconds = float(flush_seconds)
        #: extra root attributes written at ``finish`` (the runner puts ``solver_seconds`` here)
        self.extra_attrs: dict[str, Any] = {}
        self.info: RunInfo | None = None
        self.seconds = 0.0  # wall time spent writing
        #: the StoreError this writer stopped on when it lost its store (None while it has it)
        self.error: StoreError | None = None
        self._group = None
        self._series: dict[str, Any] = {}
        self._profile_arrays: dict[str, Any] = {}
        self._buffer: list[dict[str, float]] = []
        self._n_written = 0  # the next record's row
        self._n_profiles = 0  # the next profile's row
        self._committed = 0  # n_records on disk (never lowered by a resume)
        self._committed_profiles = 0
        self._last_flush = 0.0
        self._warned: set[str] = set()
        self._finished = False
        self._lock_token = lock_token
        self._lock: _lock.StoreLock | None = None
        self._dir_id: tuple[int, int] | None = None
        self._nodes: dict[str, _Node] = {}
        self._scratch: Path | None = None
        self._inplace: dict[int, int] = {}  # id(series array): chunk length
        # the pre-shear records (preshear/): buffered, written and committed like the series
        self._pre: dict[str, Any] = {}
        self._pre_buffer: list[dict[str, float]] = []
        self._n_pre = 0
        self._committed_pre = 0
        # the root's consolidated metadata: the nodes outside series/, profiles/, preshear/
        # as last scanned (None: not scanned yet), and whether it is written at all (not
        # while realisations are written by other writers)
        self._others: dict[str, dict] | None = None
        self._consolidate_root = member is None
        self._phase: dict[str, Any] | None = None
        self._phase_written = 0.0
        if member is None:
            if resume and not self.path.exists():  # (before the lock: nothing to create)
                raise StoreError(
                    f"run store {str(self.path)!r} does not exist: there is nothing to resume"
                )
            busy = (
                "cannot be resumed"
                if resume
                else ("cannot be overwritten" if overwrite else "cannot be written")
            )
            self._lock = _lock.StoreLock.acquire(self.path, busy=busy)
            try:
                self._check_target()
            except BaseException:
                self._lock.release()
                raise

    def _check_target(self) -> None:
        p = self.path
        if self.resume:
            if not p.exists():
                raise StoreError(f"run store {str(p)!r} does not exist: there is nothing to resume")
            if not is_store(p):
                raise StoreError(f"{str(p)!r} is not a granflow run store (not a zarr group)")
        elif p.exists():
            if not self.overwrite:
                raise StoreError(
                    f"run store {str(p)!r} already exists (choose another output or overwrite it)"
                )
            if not is_store(p):
                raise StoreError(
                    f"{str(p)!r} exists and is not a zarr store; refusing to replace it"
                )

    # -- helpers
    def for_member(self, k: int) -> StoreWriter:
        """A writer for realisation ``k`` of this store (picklable: path, index and the
        lock's token).

        When this writer resumes, the member writer resumes that member from its own
        checkpoint (or from its start if it has none), rewriting its records in place."""
        token = self._lock.token if self._lock is not None else self._lock_token
        self._stop_consolidating()
        return StoreWriter(
            self.path,
            member=int(k),
            resume=self.resume,
            flush_seconds=self.flush_seconds,
            lock_token=token,
        )

    @property
    def group(self):
        return self._group

    def _stop_consolidating(self) -> None:
        """Realisations are about to be written by their own writers: the root's
        consolidated metadata could not follow them, so it goes (until ``finish``)."""
        if not self._consolidate_root:
            return
        self._consolidate_root = False
        if self._group is not None and self._scratch is not None and not self._finished:
            with _signals_deferred():
                self._check()
                self._commit_meta(root_updates={})

    def _consolidated(self, rescan: bool = False) -> dict[str, dict] | None:
        """The root's consolidated metadata for this commit (None when it has none): the
        series, profile and pre-shear nodes as this commit leaves them, the others as last
        scanned (``rescan``: now)."""
        if not self._consolidate_root or self.member is not None or self._scratch is None:
            return None
        nodes = {k: n for k, n in self._nodes.items() if k != "root"}
        if rescan or self._others is None:
            self._others = _scan_nodes(self._nodes["root"].dir, skip=tuple(nodes))
        out = dict(self._others)
        for key, node in nodes.items():
            out[key] = {"attributes": dict(node.attrs), "zarr_format": 3, "node_type": "group"}
            for name, doc in node.docs.items():
                out[f"{key}/{name}"] = doc
        return out

    @property
    def lock_token(self) -> str | None:
        """The token of the store lock this writer holds or works under."""
        return self._lock.token if self._lock is not None else self._lock_token

    def close(self) -> None:
        """Give the store up without writing anything (a run that never started): release
        its lock. A started writer is finished with :meth:`finish` instead."""
        if self._group is None and self._lock is not None and self._lock.owner:
            self._lock.release()
        self._finished = True

    def _check(self) -> None:
        """Raise (and keep) a StoreError when this writer no longer owns its store."""
        if self.error is not None:
            raise self.error
        try:
            if self._lock is not None:
                self._lock.check()
            if self._dir_id is not None:
                try:
                    st = os.stat(self.path)
                    same = (st.st_ino, st.st_dev) == self._dir_id
                except OSError:
                    same = False
                if not same:
                    raise StoreError(
                        f"run store {str(self.path)!r} was removed or replaced while this "
                        f"process (pid {os.getpid()}) wrote it; stopping without writing to it"
                    )
        except StoreError as exc:
            self.error = exc
            raise

    def _member_lock(self) -> _lock.StoreLock:
        token = self._lock_token
        if token is None:
            info = _lock.read_lock(self.path)
            if info is not None and _lock.is_held_here(info.token):
                token = info.token
        if token is not None:
            lk = _lock.StoreLock.member(self.path, token)
            why = lk.lost()
            if why:
                raise StoreError(
                    f"run store {str(self.path)!r}: realisation {self.member} cannot be "
                    f"written: {why}"
                )
            return lk
        # a realisation written on its own: it takes the store's lock itself
        return _lock.StoreLock.acquire(self.path, busy="cannot be written")

    # -- hook methods
    @_timed
    def start(self, info: RunInfo) -> None:
        try:
            self._start(info)
        except OSError as exc:
            raise StoreError(f"cannot write run store {str(self.path)!r}: {exc}") from exc

    @_uninterrupted
    def _start(self, info: RunInfo) -> None:
        import zarr

        self.info = info
        resume = self.resume
        if self.member is not None:
            if self._lock is None:
                self._lock = self._member_lock()
            root = zarr.open_group(str(self.path), mode="a", zarr_format=3, use_consolidated=False)
            self._dir_id = _dir_id(self.path)
            members = _require_group(root, "members")  # realisations start it at once
            name = str(self.member)
            if resume and name in members and _resumable_member(members[name]):
                g = members[name]
            else:
                resume = False
                remove_node(members, name)  # (or what a killed writer left of it)
                g = members.create_group(name)
        elif resume:
            self._lock.check()
            g = _open_root(self.path, "r+")
            self._dir_id = _dir_id(self.path)
        else:
            self._lock.check()
            # (an existing store was checked when the lock was taken: replace it)
            g = zarr.open_group(str(self.path), mode="w", zarr_format=3)
            self._dir_id = _dir_id(self.path)
        self._group = g
        if resume:
            self._start_resumed(g, info)
            return
        scene = _json(info.scene)
        attrs = {
            "schema": SCHEMA,
            "granflow_version": _version(),
            "solver": info.solver,
            "scene": scene,
            "scene_digest": scene_digest(scene),
            "status": "running",
            "message": "",
            "started": _now(),
            "finished": "",
            "profile_strains": _json(list(info.profile_strains)),
            "extra_series": list(info.extra_series),
            "pid": os.getpid(),
            "host": _lock.host_name(),
            "writer_token": self.lock_token or "",
            "n_records": 0,
            "n_profiles": 0,
        }
        # the attributes first: a store whose creation fails (a full disk) is still a
        # granflow run, which readers see ``running`` with a dead writer
        g.update_attributes(attrs)
        sg = g.create_group("series")
        units = {**SERIES_UNITS, **dict(info.extra_units)}
        for name in (*SERIES, *info.extra_series):
            self._series[name] = _create_series(sg, name, units.get(name, "dimensionless"))
        from granflow.units import pressure_units  # (pint only once a store is written)

        dim = int(info.scene.get("dimension", 2)) if isinstance(info.scene, Mapping) else 2
        self._series["P_ext"] = _create_series(sg, "P_ext", pressure_units(dim))
        pg = g.create_group("profiles")
        n = int(info.profile_length)
        self._profile_arrays["strain"] = pg.create_array(
            "strain",
            shape=(0,),
            chunks=(64,),
            dtype="f8",
            fill_value=np.nan,
            compressors=None,  # (raw chunks: rows written in place)
            dimension_names=PROFILE_DIMS[:1],
            attributes=array_attrs("strain", "dimensionless"),
        )
        for field in PROFILE_FIELDS:
            self._profile_arrays[field] = pg.create_array(
                field,
                shape=(0, n),
                chunks=(1, max(n, 1)),
                dtype="f8",
                fill_value=np.nan,
                compressors=None,
                dimension_names=PROFILE_DIMS,
                attributes=array_attrs(field, "dimensionless"),
            )
        if "members" in g:
            self._consolidate_root = False
        self._track(g, sg, pg)
        self._commit_meta(
            {name: a.shape for name, a in self._series.items()},
            {name: a.shape for name, a in self._profile_arrays.items()},
            attrs,
            consolidate=True,
        )
        self._last_flush = time.perf_counter()

    def _track(self, g, sg, pg, pre=None) -> None:
        self._nodes = {
            "root": _Node(g),
            "series": _Node(sg, self._series),
            "profiles": _Node(pg, self._profile_arrays),
        }
        if pre is not None:
            self._nodes["preshear"] = _Node(pre, self._pre)
        first = next(iter(self._series.values()), None)
        self._scratch = _local_dir(first) if first is not None else None
        if self._scratch is None or any(n.dir is None for n in self._nodes.values()):
            self._scratch = None  # not a local store: plain zarr writes
        self._inplace = {}
        if self._scratch is not None:
            for arr in (
                *self._series.values(),
                *self._profile_arrays.values(),
                *self._pre.values(),
            ):
                chunk = _inplace_rows(arr)
                if chunk:
                    self._inplace[id(arr)] = chunk

    def _commit_meta(
        self,
        series_shapes: Mapping[str, tuple] | None = None,
        profile_shapes: Mapping[str, tuple] | None = None,
        root_updates: Mapping[str, Any] | None = None,
        consolidate: bool = False,
        preshear_shapes: Mapping[str, tuple] | None = None,
        rescan: bool = False,
    ) -> None:
        """Commit new shapes and root attributes (the second step of the protocol); the root's
        ``zarr.json`` is rewritten at every commit, with the hierarchy's consolidated
        metadata (``rescan``: the nodes outside the writer's groups scanned again)."""
        nodes = self._nodes
        if root_updates is None and self._phase is not None:
            root_updates = {}
        if root_updates is not None and self._phase is not None:
            root_updates = {**root_updates, "phase": dict(self._phase)}
            self._phase_written = time.perf_counter()
        if self._scratch is None:  # another store: the plain zarr calls
            for key, shapes in (
                ("series", series_shapes),
                ("profiles", profile_shapes),
                ("preshear", preshear_shapes),
            ):
                for name, shape in (shapes or {}).items():
                    arr = nodes[key].arrays[name]
                    if tuple(arr.shape) != tuple(shape):
                        arr.resize(tuple(shape))
            if root_updates:
                self._group.update_attributes(dict(root_updates))
                if "root" in nodes:
                    nodes["root"].attrs.update(root_updates)
            return
        c = _Committer(self._scratch)
        if series_shapes or consolidate:
            c.shapes(nodes["series"], series_shapes or {})
        if profile_shapes or consolidate:
            c.shapes(nodes["profiles"], profile_shapes or {})
        if "preshear" in nodes and (preshear_shapes or consolidate):
            c.shapes(nodes["preshear"], preshear_shapes or {})
        # the root last, with the consolidated metadata of every shape committed above
        c.root(nodes["root"], root_updates or {}, self._consolidated(rescan))
        c.commit()

    def _start_resumed(self, g, info: RunInfo) -> None:
        """Continue ``g`` from its checkpoint: rows from the checkpoint's counts on are
        written again in place; the committed counts stay until those rows pass them."""
        self.info = info
        where = str(self.path) if self.member is None else f"{self.path}/members/{self.member}"
        ck = _current_slot(g)
        if ck is None and "members" not in g and self.member is None:
            raise StoreError(f"run store {where!r} has no checkpoint to resume from")
        attrs = g.attrs.asdict()
        committed = _count(attrs, "n_records", where)
        committed_p = _count(attrs, "n_profiles", where)
        pos = int(ck.attrs.get("n_records", 0)) if ck is not None else 0
        pos_p = int(ck.attrs.get("n_profiles", 0)) if ck is not None else 0
        if pos > committed or pos_p > committed_p:
            raise StoreError(
                f"cannot resume run store {where!r}: its checkpoint is at record {pos} and "
                f"profile {pos_p}, past the committed n_records {committed} / n_profiles "
                f"{committed_p}"
            )
        if "series" not in g or "profiles" not in g:
            found = ", ".join(sorted(g.group_keys())) or "no group"
            raise StoreError(
                f"cannot resume run store {where!r}: expected the groups series/ and "
                f"profiles/, found {found}"
            )
        sg, pg = g["series"], g["profiles"]
        for name in sg.array_keys():
            self._series[name] = sg[name]
        for name in pg.array_keys():
            self._profile_arrays[name] = pg[name]
        for group, arrays, count in (("series", self._series, committed),
                                     ("profiles", self._profile_arrays, committed_p)):  # fmt: skip
            for name, arr in arrays.items():
                if arr.shape[0] < count:
                    raise StoreError(
                        f"cannot resume run store {where!r}: {group}/{name} has {arr.shape[0]} "
                        f"rows, fewer than the {count} committed"
                    )
        units = {**SERIES_UNITS, **dict(info.extra_units)}
        first = next(iter(self._series.values()), None)
        dims = tuple(first.metadata.dimension_names or SERIES_DIMS) if first is not None else None
        for name in (*SERIES, *info.extra_series):
            if name not in self._series:  # (NaN up to the committed count)
                self._series[name] = _create_series(
                    sg, name, units.get(name, "dimensionless"), dims=dims or SERIES_DIMS
                )
        committed_pre = _count(attrs, "n_preshear", where)
        pre = None
        if "preshear" in g:
            pre = g["preshear"]
            for name in pre.array_keys():
                self._pre[name] = pre[name]
            if any(a.shape[0] < committed_pre for a in self._pre.values()):
                raise StoreError(
                    f"cannot resume run store {where!r}: preshear/ has fewer rows than the "
                    f"{committed_pre} committed"
                )
        if "members" in g:
            self._consolidate_root = False
        self._track(g, sg, pg, pre)
        if self._scratch is not None:
            nodes = self._nodes.values()
            _sweep_partials([n.dir for n in nodes] + [n.dir / a for n in nodes for a in n.arrays])
        # equal shapes again (a kill between the renames of a commit): the committed counts
        s_shapes = {name: (committed,) for name in self._series}
        p_shapes = {
            name: (committed_p, *arr.shape[1:]) for name, arr in self._profile_arrays.items()
        }
        pre_shapes = {name: (committed_pre,) for name in self._pre}
        self._commit_meta(
            s_shapes,
            p_shapes,
            {
                "status": "running",
                "message": "",
                "finished": "",
                "resumed": int(attrs.get("resumed", 0) or 0) + 1,
                "pid": os.getpid(),
                "host": _lock.host_name(),
                "writer_token": self.lock_token or "",
            },
            consolidate=True,
            preshear_shapes=pre_shapes or None,
            rescan=True,
        )
        self._n_pre = int(ck.attrs.get("n_preshear", committed_pre)) if ck is not None else 0
        self._n_pre = min(self._n_pre, committed_pre)
        self._committed_pre = committed_pre
        self._n_written, self._committed = pos, committed
        self._n_profiles, self._committed_profiles = pos_p, committed_p
        self._last_flush = time.perf_counter()

    @_timed
    def tick(self) -> None:
        """Between two calls of a solver's step loop: flush buffered records that are older
        than ``flush_seconds`` (a long stretch of steps after a burst of records)."""
        now = time.perf_counter()
        if (self._buffer or self._pre_buffer) and now - self._last_flush >= self.flush_seconds:
            self._flush()
        elif (
            self._phase is not None
            and self._group is not None
            and now - self._phase_written >= PHASE_SECONDS
        ):
            self._write_phase()

    @_uninterrupted
    def _write_phase(self) -> None:
        """The root's ``phase`` attribute now (``granflow info`` of a run between records)."""
        self._check()
        try:
            self._commit_meta(root_updates={})
        except OSError as exc:
            raise StoreError(f"cannot write run store {str(self.path)!r}: {exc}") from exc

    def progress(self, phase: str, done: float, total: float) -> None:
        """Where the solver is (``phase``, ``done`` of ``total``): kept as the root attribute
        ``phase`` at the next commit, or after :data:`PHASE_SECONDS` at a ``tick``, and at
        once when the phase changes."""
        new = self._phase is None or self._phase.get("name") != phase
        self._phase = {"name": str(phase), "done": float(done), "total": float(total)}
        if new and self._group is not None and not self._finished:
            self._write_phase()

    @_timed
    def preshear(self, rec: Mapping[str, float]) -> None:
        """A record of the pre-shear (``strain`` relative to the step, <= 0): ``preshear/``,
        committed as the series are (count ``n_preshear``)."""
        if self._group is None:
            return
        if not self._pre:
            self._create_preshear()
        self._pre_buffer.append(rec)
        if time.perf_counter() - self._last_flush >= self.flush_seconds:
            self._flush()

    @_uninterrupted
    def _create_preshear(self) -> None:
        self._check()
        g = self._group
        pre = g.require_group("preshear")
        units = {**SERIES_UNITS, **dict(self.info.extra_units)}
        dims = tuple(next(iter(self._series.values())).metadata.dimension_names or SERIES_DIMS)
        for name, arr in self._series.items():
            u = units.get(name, "dimensionless")
            if name == "P_ext":
                u = str(arr.attrs.get("units", "N/m"))
            self._pre[name] = _create_series(pre, name, u, dims=dims)
        self._nodes["preshear"] = _Node(pre, self._pre)
        for arr in self._pre.values():
            chunk = _inplace_rows(arr) if self._scratch is not None else None
            if chunk:
                self._inplace[id(arr)] = chunk
        self._commit_meta(
            preshear_shapes={name: (0,) for name in self._pre},
            root_updates={"n_preshear": 0},
            consolidate=True,
        )

    @_timed
    def record(self, rec: Mapping[str, float]) -> None:
        self._buffer.append(rec)
        if time.perf_counter() - self._last_flush >= self.flush_seconds:
            self._flush()

    @_timed
    def profile(self, prof: ProfileRecord) -> None:
        pa = self._profile_arrays
        k = self._n_profiles
        n = pa["phi"].shape[1]
        rows = max(k + 1, self._committed_profiles)
        writes = [(pa["strain"], slice(k, k + 1), np.array([float(prof.strain)]), (rows,))]
        for field in PROFILE_FIELDS:
            row = np.asarray(getattr(prof, field), dtype=float).ravel()
            if row.size > n:
                raise StoreError(
                    f"profile '{field}' has {row.size} points, more than the "
                    f"profile_length {n} the solver announced"
                )
            padded = np.full((1, n), np.nan)
            padded[0, : row.size] = row
            writes.append((pa[field], (slice(k, k + 1), slice(None)), padded, (rows, n)))
        self._flush(writes, n_profiles=k + 1)  # the records so far and the profile, at once

    @_timed
    @_uninterrupted
    def checkpoint(self, state: Mapping[str, Any]) -> None:
        """Replace the checkpoint with ``state`` (arrays and scalars), safely.

        The new state goes to the slot not in use; only when it is complete does the
        ``checkpoint`` group's ``current`` attribute switch to it, so a kill at any moment
        leaves the previous checkpoint readable (and what a kill left in the other slot, even
        half of a deletion, is removed before the next checkpoint goes there). The numbers
        of records and profiles written so far are kept with it (a resumed run writes again
        from there).
        """
        self._flush()
        self._check()
        try:
            self._write_checkpoint(state)
        except OSError as exc:
            raise StoreError(f"cannot write the checkpoint of {str(self.path)!r}: {exc}") from exc

    def _write_checkpoint(self, state: Mapping[str, Any]) -> None:
        ck = self._group.require_group("checkpoint")
        cur = ck.attrs.get("current")
        slot = "b" if cur == "a" else "a"
        remove_node(ck, slot)  # (the slot not in use, or what a killed writer left of it)
        sg = ck.create_group(slot)
        from granflow import states

        scalars = states.write_arrays(sg, state, StoreError, "checkpoint")
        seq = int(ck.attrs.get("sequence", 0)) + 1
        sg.update_attributes(
            {
                "scalars": scalars,
                "sequence": seq,
                "n_records": self._n_written,
                "n_profiles": self._n_profiles,
                "n_preshear": self._n_pre,
                "written": _now(),
                "complete": True,
            }
        )
        ck.update_attributes({"current": slot, "sequence": seq})
        self._rescan()

    @_timed
    @_uninterrupted
    def keep_state(self, strain: float, state: Mapping[str, Any]) -> None:
        """Keep a restart state for good in ``states/`` (:func:`granflow.states.write_state`;
        never replaced by later checkpoints): what ``particles.start_from`` branches from."""
        from granflow import states

        self._check()
        states.write_state(self._group, strain, dict(state), {"written": _now()})
        self._rescan()

    @_timed
    @_uninterrupted
    def snapshot(self, strain: float, data: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
        """Write a particle snapshot as ``snapshots/<strain>/``
        (:func:`granflow.runs.snapshots.write_snapshot`: the arrays first, ``complete`` last,
        so a kill in between leaves no snapshot a reader takes for whole)."""
        from granflow.runs import snapshots

        self._check()
        try:
            snapshots.write_snapshot(self._group, strain, dict(data), {**meta, "written": _now()})
        except OSError as exc:
            raise StoreError(f"cannot write a snapshot of {str(self.path)!r}: {exc}") from exc
        self._rescan()

    def _rescan(self) -> None:
        """The writer changed the hierarchy (a checkpoint, a snapshot, a kept state): the
        root's consolidated metadata follows at once."""
        if self._consolidate_root and self._scratch is not None and self.member is None:
            try:
                self._commit_meta(root_updates={}, rescan=True)
            except OSError as exc:
                raise StoreError(f"cannot write run store {str(self.path)!r}: {exc}") from exc

    @_uninterrupted
    def finish(self, status: str, message: str = "") -> None:
        """Write the final status (never raises: a failure is kept in :attr:`error`)."""
        if self._finished:
            return
        self._finished = True
        if self._group is None:  # the run never started: nothing was written
            if self._lock is not None and self._lock.owner:
                self._lock.release()
            return
        try:
            self._check()
        except StoreError:
            return  # the store is not this writer's any more: leave it alone
        t0 = time.perf_counter()
        try:
            self._flush()
        except Exception as exc:  # keep going: the status must be written
            message = f"{message}; the last records could not be written: {exc}".lstrip("; ")
        try:
            if status == "complete":
                self._cut_to_written()
            if self.member is None and "members" in self._group:
                write_member_mean(self.path)  # before the status: a kill leaves it running
        except Exception as exc:
            message = f"{message}; the members' mean could not be written: {exc}".lstrip("; ")
        self.seconds += time.perf_counter() - t0
        attrs = {
            "status": status if status in STATUSES else "failed",
            "message": str(message),
            "finished": _now(),
            "store_seconds": self.seconds,
            **_json(self.extra_attrs),
        }
        try:
            if self.member is None and "members" in self._group:
                # write_member_mean rewrote the root's attributes: read them again
                self._nodes["root"] = _Node(_open_root(self.path, "r+"))
                self._group = self._nodes["root"].group
                # its groups are written: the whole store is consolidated (nothing follows)
                self._nodes = {"root": self._nodes["root"]}
                self._consolidate_root = self.member is None
            self._phase = None
            self._nodes["root"].attrs.pop("phase", None)  # (where a run is: while it goes)
            self._commit_meta(root_updates=attrs, rescan=True)
        except Exception as exc:
            # no final status (a full disk): the lock stays, and readers see a dead writer
            self.error = StoreError(
                f"cannot write the final status {status!r} of run store {str(self.path)!r}: {exc}"
            )
            if self._lock is not None and self._lock.owner:
                self._lock.forget()
            return
        if self._lock is not None and self._lock.owner:
            self._lock.release()

    def _columns(self, rows: list, arrays: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The values of ``rows`` for every array (NaN where a row has none; ``P_ext`` from
        ``J_ext`` and the scene)."""
        cols = {
            name: np.array([float(r.get(name, np.nan)) for r in rows])
            for name in arrays
            if name != "P_ext"
        }
        if "P_ext" in arrays:
            from granflow.units import external_pressure

            cols["P_ext"] = external_pressure(self.info.scene, cols.get("J_ext", np.nan))
        return cols

    def _cut_to_written(self) -> None:
        """A resumed run that completes short of the rows committed before: its own rows."""
        self._flush()
        s = self._n_written < self._committed
        p = self._n_profiles < self._committed_profiles
        if not (s or p):
            return
        self._commit_meta(
            {name: (self._n_written,) for name in self._series} if s else None,
            {name: (self._n_profiles, *a.shape[1:]) for name, a in self._profile_arrays.items()}
            if p
            else None,
            {"n_records": self._n_written, "n_profiles": self._n_profiles},
        )
        self._committed, self._committed_profiles = self._n_written, self._n_profiles

    def flush(self) -> None:
        """Write the buffered records now."""
        self._flush()

    @_uninterrupted
    def _flush(self, more: list | None = None, n_profiles: int | None = None) -> None:
        """Write the buffered records (and the profile writes ``more``): the data, then the
        shapes and the counts ``n_records`` / ``n_profiles`` that make them visible."""
        self._last_flush = time.perf_counter()
        if self._group is None or (not self._buffer and not more and not self._pre_buffer):
            return
        self._check()
        rows = self._buffer
        pre_rows = self._pre_buffer
        q0 = self._n_pre
        q1 = q0 + len(pre_rows)
        q_shape = max(q1, self._committed_pre)
        n0 = self._n_written
        n1 = n0 + len(rows)
        shape = max(n1, self._committed)
        writes = list(more or [])
        if rows:
            for name in rows[0]:
                if name not in self._series and name not in self._warned:
                    import warnings

                    self._warned.add(name)
                    warnings.warn(
                        f"granflow: series {name!r} was not announced in RunInfo.extra_series "
                        "and is not stored",
                        UserWarning,
                        stacklevel=3,
                    )
            cols = self._columns(rows, self._series)
            writes += [
                (self._series[name], slice(n0, n1), values, (shape,))
                for name, values in cols.items()
            ]
        if pre_rows:
            cols = self._columns(pre_rows, self._pre)
            writes += [
                (self._pre[name], slice(q0, q1), values, (q_shape,))
                for name, values in cols.items()
            ]
        p_shape = self._committed_profiles
        if n_profiles is not None:
            p_shape = max(n_profiles, self._committed_profiles)
        try:
            if self._scratch is None:
                _write_all(writes)
            else:
                zarr_writes = []
                for w in writes:
                    arr, sel, values = w[:3]
                    chunk = self._inplace.get(id(arr))
                    if chunk:
                        start = (sel[0] if isinstance(sel, tuple) else sel).start
                        _write_rows(arr, chunk, start, values)
                    else:
                        zarr_writes.append(w)
                if zarr_writes:
                    _write_data(zarr_writes)
            counts = {}
            if rows and shape != self._committed:
                counts["n_records"] = shape
            if p_shape != self._committed_profiles:
                counts["n_profiles"] = p_shape
            if pre_rows and q_shape != self._committed_pre:
                counts["n_preshear"] = q_shape
            self._commit_meta(
                {name: (shape,) for name in self._series} if "n_records" in counts else None,
                {name: (p_shape, *a.shape[1:]) for name, a in self._profile_arrays.items()}
                if "n_profiles" in counts
                else None,
                counts or None,
                preshear_shapes={name: (q_shape,) for name in self._pre}
                if "n_preshear" in counts
                else None,
            )
        except OSError as exc:
            raise StoreError(f"cannot write run store {str(self.path)!r}: {exc}") from exc
        self._n_written = n1
        self._committed = shape
        self._buffer = []
        self._n_pre = q1
        self._committed_pre = q_shape
        self._pre_buffer = []
        if n_profiles is not None:
            self._n_profiles = n_profiles
            self._committed_profiles = p_shape


def _dir_id(path: Path) -> tuple[int, int]:
    st = os.stat(path)
    return (st.st_ino, st.st_dev)


def _resumable_member(g) -> bool:
    """Whether a realisation's group can be continued in place (its series and profiles are
    there); otherwise it is written again from its start."""
    try:
        return "series" in g and "profiles" in g and g.attrs.get("schema") == SCHEMA
    except Exception:
        return False


# ----------------------------------------------------------------------------- realisations


def _consolidate(group) -> None:
    """Write ``group``'s consolidated metadata (its arrays' ``zarr.json`` in its own), so
    readers see all its arrays' shapes at once (local stores; elsewhere nothing)."""
    d = _local_dir(group)
    if d is None:
        return
    docs = {}
    for name in group.array_keys():
        with open(d / name / "zarr.json", "rb") as f:
            docs[name] = json.load(f)
    doc = {
        "attributes": dict(group.attrs.asdict()),
        "zarr_format": 3,
        "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": docs},
        "node_type": "group",
    }
    tmp = d / f".granflow-{secrets.token_hex(6)}.partial"
    tmp.write_bytes(json.dumps(doc).encode())
    os.replace(tmp, d / "zarr.json")


def write_member_mean(path) -> int:
    """Write (or refresh) the root ``series/`` and ``series_stderr/`` of a realisations store.

    The mean and the standard error (``std(ddof=1)/sqrt(n)``) over the members in
    ``members/<k>/``, on the strains of the shortest member (so it can be called while the
    members are still running); profiles are averaged too (``profiles/`` and
    ``profiles_stderr/``) at the profile strains every member has, each member's profile
    interpolated onto the first member's ``y_over_a``. Returns the number of members.
    """
    g = _open_root(path, "r+")
    if "members" not in g:
        raise StoreError(f"run store {str(path)!r} has no members/ to average")
    runs = [
        Run.from_group(g["members"][k], f"{path}/members/{k}", root=path) for k in _member_keys(g)
    ]
    runs = [r for r in runs if r.series]
    if not runs:
        return 0
    names = [n for n in runs[0].series if n != "strain"]
    units = runs[0].units
    aligned = align_series([r.series for r in runs], names)
    if aligned is None:
        return len(runs)
    ref, stacked = aligned
    for group_name in ("series", "series_stderr"):
        remove_node(g, group_name)
    sg = g.create_group("series")
    eg = g.create_group("series_stderr")
    a = _create_series(sg, "strain", "dimensionless")
    a.resize(ref.shape)
    a[:] = ref
    for name in names:
        mean, err = mean_stderr(stacked[name])
        u = units.get(name, "dimensionless")
        for grp, values in ((sg, mean), (eg, err)):
            arr = _create_series(grp, name, u)
            arr.resize(values.shape)
            arr[:] = values
    _consolidate(sg)
    _consolidate(eg)
    _write_profile_mean(g, runs)
    attrs = dict(runs[0].attrs)
    statuses = [r.stored_status for r in runs]
    n_profiles = g["profiles"]["strain"].shape[0] if "profiles" in g else 0
    root_update = {
        "members": len(runs),
        "member_statuses": statuses,
        "n_records": int(ref.size),
        "n_profiles": int(n_profiles),
    }
    if "schema" not in g.attrs:
        for key in ("schema", "granflow_version", "solver", "scene", "scene_digest", "started"):
            root_update[key] = attrs.get(key, "")
        root_update["status"] = "running"
        root_update["message"] = ""
        root_update["finished"] = ""
    g.update_attributes(root_update)
    return len(runs)


def _write_profile_mean(g, runs: list[Run]) -> None:
    """``profiles/`` and ``profiles_stderr/`` of the members' profiles
    (:func:`granflow.runs.statistics.profile_statistics`: at the strains every member has,
    interpolated onto the first member's ``y_over_a``)."""
    for name in ("profiles", "profiles_stderr"):
        remove_node(g, name)
    stats = profile_statistics([r.profiles for r in runs])
    if stats is None:
        return
    strain, y, means, errs = stats
    for group_name, fields in (
        ("profiles", {"y_over_a": y, **means}),
        ("profiles_stderr", errs),
    ):
        grp = g.create_group(group_name)
        st = grp.create_array(
            "strain",
            shape=strain.shape,
            dtype="f8",
            dimension_names=PROFILE_DIMS[:1],
            attributes=array_attrs("strain", "dimensionless"),
        )
        st[:] = strain
        for f, values in fields.items():
            arr = grp.create_array(
                f,
                shape=values.shape,
                dtype="f8",
                fill_value=np.nan,
                dimension_names=PROFILE_DIMS,
                attributes=array_attrs(f, "dimensionless"),
            )
            arr[...] = values
        _consolidate(grp)
