"""The task of a sweep member: run one realisation of one point and report its outcome.

:func:`run_sweep_member` is what an executor runs for member ``k`` of point ``i``: it takes
the member's lease (:mod:`granflow.runs.leases`), continues from the member's checkpoint when
the solver resumes, writes into the member's group (the ``store`` transport) or keeps the
records in memory to send back (``client``), and never raises for the member's own failure.
:class:`StopHook` is how a running member hears the ensemble's stop (Ctrl-C).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError
from granflow.executors import failure
from granflow.hooks import Hook, Hooks, MemoryHook
from granflow.runs import lock as _lock
from granflow.runs.leases import Lease, leases_dir
from granflow.runs.store import StoreError, _now, read_checkpoint
from granflow.runs.sweep_store import MemberWriter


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
            lease, out["restarted_after"] = Lease.acquire(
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
            writer = MemberWriter(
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
            status, (message, out["traceback"]) = "failed", failure(exc)
        hk.finish(status, message)
        if writer is not None and writer.error is not None:
            status, message = "failed", str(writer.error)
        out.update(status=status, message=message)
        if memory is not None:
            out["payload"] = _payload(memory)
    except GranflowError as exc:
        out.update(status="failed", message=" ".join(str(exc).split()))
    except Exception as exc:
        out["message"], out["traceback"] = failure(exc)
    finally:
        if lease is not None:
            lease.release()
        out["finished"] = _now()
        out["seconds"] = time.perf_counter() - t0
    return out


__all__ = ["StopHook", "run_sweep_member"]
