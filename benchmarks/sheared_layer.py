"""Shared pieces of the particle benchmarks that time a sheared lubricated layer.

``prepared_state``: one sheared state to continue every setting from (grown, ``prep`` strain
drag-only at J, then ``settle`` strain lubricated with the scene's settings);
``factorisation_counter``: the numba factorisations of the lubricated solve states from now
on; ``run_meta``: the machine and run description every results file carries.
"""

from __future__ import annotations

import os
import platform
import time

import attrs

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
