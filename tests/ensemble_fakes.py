"""Helpers of the ensemble tests, importable by worker processes (the tests put this folder on
their ``PYTHONPATH``): solvers passed to ``granflow.sweep(..., solver=...)`` by pickle, and
the small scenes the tests sweep."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import granflow
from granflow.continuum.solver import ContinuumSolver
from granflow.particles.solver import ParticleSolver

#: a continuum scene that runs in a fraction of a second
TINY = ["engine.cells=16", "protocol.strain=0.5", "protocol.record_profiles_at=[0, 0.5]"]


class FlakySolver(ContinuumSolver):
    """The continuum engine, except that a layer of ``height_over_a == 13`` raises an error
    that is not a granflow error (a bug in a plugin, say): the sweep must keep the others."""

    def run(self, scene, hooks=(), **options):
        if scene.layer.height_over_a == 13:
            raise ZeroDivisionError("a plugin divided by zero")
        return super().run(scene, hooks, **options)


def particle_scene(**over):
    """A small particle scene (N = 80, drag only) whose members run a few seconds and
    checkpoint often (every 0.05 strain and 0.2 s of wall time)."""
    base = {
        "particles.lubrication": False,
        "particles.count": 80,
        "particles.width_over_a": 14.0,
        "particles.preshear_strain": 0.2,
        "protocol.J_initial": 1e-2,
        "protocol.J_final": 1e-2,
        "protocol.strain": 0.6,
        "protocol.record_profiles_at": [0.0, 0.6],
        "protocol.first_record": 1e-3,
        "protocol.records_per_decade": 5,
        "engine.checkpoint_every": 0.05,
        "engine.checkpoint_wall": "0.2 s",
    }
    base.update(over)
    return granflow.load_scene("particles-dilation", base)


class KilledInACheckpointSolver(ParticleSolver):
    """The particle engine, except that the first start of a member (no ``resume``, no
    ``marker`` file yet) SIGKILLs its own process in the middle of deleting an old checkpoint
    slot in the run (after the slot's ``zarr.json`` and half of its arrays are gone: what
    ``shutil.rmtree``, file by file, leaves at that moment), writing ``marker`` first."""

    def __init__(self, marker: str = ""):
        self.marker = str(marker)

    def run(self, scene, hooks=(), **options):
        if options.get("resume") is None and not os.path.exists(self.marker):
            real = shutil.rmtree

            def cut(path, *args, **kwargs):
                p = Path(path)
                if p.parent.name == "checkpoint" and _n_records(p.parent.parent) > 2:
                    (p / "zarr.json").unlink()
                    arrays = sorted(q for q in p.iterdir() if q.is_dir())
                    for q in arrays[: len(arrays) // 2]:
                        real(q)
                    Path(self.marker).write_text(str(p))
                    os.kill(os.getpid(), signal.SIGKILL)
                return real(path, *args, **kwargs)

            shutil.rmtree = cut
        return super().run(scene, hooks, **options)


def _n_records(member: Path) -> int:
    return json.loads((member / "zarr.json").read_bytes())["attributes"].get("n_records", 0)
