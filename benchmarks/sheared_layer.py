"""Shared pieces of the particle benchmarks that time a sheared lubricated layer.

``prepared_state``: one sheared state to continue every setting from (grown, ``prep`` strain
drag-only at J, then ``settle`` strain lubricated with the scene's settings);
``factorisation_counter``: the numba factorisations of the lubricated solve states from now
on; ``rms_distance``: how far two sets of positions lie apart; ``block_stats``: a time
series' mean, block standard error and correlation time; ``run_meta``: the machine and run
description every results file carries.
"""

from __future__ import annotations

import os
import platform
import time

import attrs
import numpy as np

from granflow.particles.solver import Simulation


def prepared_state(scene, J: float, prep: float = 1.0, settle: float = 0.3) -> dict:
    """The state dict of ``scene`` grown, sheared ``prep`` strain drag-only at ``J`` (the cheap
    part), then ``settle`` strain with its own (lubricated) engine."""
    sim = Simulation(scene)
    sim.compress()
    part = sim.part
    sim.part = attrs.evolve(part, lubrication=False)
    sim.advance_to(prep, J)
    sim.part = part
    sim.control.contact_time()
    sim.advance_to(prep + settle, J)
    return sim.state_dict()


def factorisation_counter(sim):
    """A function giving the factorisations of ``sim``'s lubricated solve states since this
    call (the states are rebuilt with the pair list: each new one is counted from zero)."""
    lub = sim._lubricated
    start = {}
    original = lub.advance

    def note(now: bool):
        for st in (lub.state, lub.state_m):
            if st is not None and id(st) not in start:  # (held: its id is not reused)
                start[id(st)] = (st, int(st.prm.factorisations) if now else 0)

    def advance(*args):
        note(False)
        original(*args)
        note(False)

    note(True)
    lub.advance = advance
    return lambda: sum(int(st.prm.factorisations) - c for st, c in start.values())


def rms_distance(width: float, p, q) -> float:
    """RMS over the disks of the distance between positions ``p`` and ``q`` (periodic in x
    over ``width``)."""
    d = np.array(p, float) - np.array(q, float)
    d[:, 0] -= width * np.rint(d[:, 0] / width)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def block_stats(x, blocks: int = 10) -> tuple[float, float, float]:
    """Mean, block standard error (``blocks`` blocks) and the integrated autocorrelation time
    in samples (summed to the first negative autocorrelation)."""
    x = np.asarray(x, float)
    blocks = min(blocks, len(x))
    m = len(x) // blocks * blocks
    b = x[:m].reshape(blocks, -1).mean(axis=1)
    y = x - x.mean()
    c = np.correlate(y, y, "full")[len(y) - 1 :] / (y @ y)
    cut = int(np.argmax(c < 0)) if np.any(c < 0) else len(c)
    tau = 0.5 + float(c[1:cut].sum())
    return float(x.mean()), float(b.std(ddof=1) / np.sqrt(blocks)), tau


def run_meta(t0: float, **more) -> dict:
    """Machine, load, wall time since ``t0`` (``time.perf_counter``) and date, with ``more``."""
    return {
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_end": list(os.getloadavg()),
        **more,
        "wall_seconds": time.perf_counter() - t0,
        "date": time.strftime("%F %T"),
    }
