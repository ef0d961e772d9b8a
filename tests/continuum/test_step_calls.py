"""Calls of the step loop are bounded by a step budget: records reach the hooks while a long
run goes, Ctrl-C acts between calls, and the trajectory does not depend on the budget.

(It used to be 64 landing strains per numba call: with ``engine.fixed_step = 2e-5`` the
records reached the store in batches half a minute apart and Ctrl-C took 32 s to act.)
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import granflow
from granflow.continuum.solver import FIRST_BUDGET, ContinuumEngine
from granflow.hooks import MemoryHook

SCHEDULE = (
    "protocol.schedule=[{strain=0, J=0.1}, {strain=1, J=0.01}, "
    "{strain=2, J=0.05, kind='ramp'}, {strain=3, J=2e-3}]"
)


class TickHook(MemoryHook):
    """A memory hook that notes, at every ``tick`` (after each call of the step loop), how
    many records it holds and how many steps the engine has tried; it can raise
    KeyboardInterrupt at a given tick (a Ctrl-C arriving during that call)."""

    def __init__(self, engine, stop_at=None):
        super().__init__()
        self.engine = engine
        self.stop_at = stop_at
        self.ticks: list[tuple[int, int]] = []

    def tick(self):
        c = self.engine.counters
        self.ticks.append((len(self._rows), int(c[0] + c[1])))
        if self.stop_at is not None and len(self.ticks) >= self.stop_at:
            raise KeyboardInterrupt


def _engine(overrides, budget):
    engine = ContinuumEngine(granflow.load_scene("dilation", overrides))
    engine.step_budget = budget
    return engine


@pytest.mark.parametrize("jit", ["true", "false"])
def test_the_trajectory_is_bit_for_bit_the_same_whatever_the_step_budget(jit):
    common = ["engine.cells=30", "protocol.strain=6", SCHEDULE, f"engine.jit={jit}"]
    runs = []
    for budget in (1, 7, 1000, None):
        engine = _engine(common, budget)
        hook = TickHook(engine)
        engine.run(hook)
        runs.append((hook, engine))
        if budget is not None:  # the calls really stopped that often
            assert len(hook.ticks) >= engine.steps / budget
    ref = runs[0][0]
    for hook, engine in runs[1:]:
        assert engine.steps == runs[0][1].steps
        for name, values in ref.series.items():
            if name != "solver_seconds":
                assert np.array_equal(hook.series[name], values), name
        assert len(hook.profiles) == len(ref.profiles)
        for a, b in zip(hook.profiles, ref.profiles, strict=True):
            assert a.strain == b.strain
            assert np.array_equal(a.phi, b.phi) and np.array_equal(a.Pp_over_Pext, b.Pp_over_Pext)


@pytest.mark.parametrize("budget", [300, None])
def test_records_reach_the_hooks_in_many_batches_during_a_long_run(budget):
    """10 000 fixed steps: the records arrive call by call, each call at most ``budget``
    step attempts (the default budget grows at most 4-fold per call from 32, so such a run
    takes at least 5 calls whatever the machine's speed)."""
    engine = _engine(["engine.cells=40", "engine.fixed_step=2e-4", "protocol.strain=2"], budget)
    hook = TickHook(engine)
    engine.run(hook)
    assert engine.steps >= 10_000
    sizes = [n for n, _ in hook.ticks]
    batches = np.count_nonzero(np.diff([1, *sizes]))  # ticks at which new records arrived
    if budget is None:
        assert len(hook.ticks) >= 5 and batches >= 3
        assert hook.ticks[0][1] <= FIRST_BUDGET
        return
    assert len(hook.ticks) >= 10_000 / budget and batches >= 20
    tried = [0] + [s for _, s in hook.ticks]
    assert max(np.diff(tried)) <= budget
    # every record handed over at a tick was reached within the steps tried by then
    steps = hook.series["steps"]
    for (n, s), (n0, _) in zip(hook.ticks, [(1, 0), *hook.ticks[:-1]], strict=True):
        assert np.all(steps[n0:n] <= s)


def test_a_ctrl_c_during_a_call_stops_the_solve_within_one_call():
    """The hook raising KeyboardInterrupt at its 3rd tick stands for Ctrl-C arriving in the
    3rd call: the solve stops there, after at most 3 budgets of steps of the 25 000 the run
    needs."""
    engine = _engine(["engine.cells=40", "engine.fixed_step=2e-4", "protocol.strain=5"], 200)
    hook = TickHook(engine, stop_at=3)
    with pytest.raises(KeyboardInterrupt):
        engine.run(hook)
    assert int(engine.counters[0] + engine.counters[1]) <= 3 * 200
    assert len(hook.ticks) == 3


CHILD = textwrap.dedent(
    """
    import signal, sys
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import granflow
    from granflow.continuum.solver import ContinuumEngine
    from granflow.hooks import Hook

    class Tick(Hook):
        def tick(self):
            c = engine.counters
            print("tick", int(c[0] + c[1]), flush=True)

    scene = granflow.load_scene("dilation", ["engine.fixed_step=2e-5"])  # 2.5e6 steps
    engine = ContinuumEngine(scene)
    engine.step_budget = 2000
    try:
        engine.run(Tick())
    except KeyboardInterrupt:
        c = engine.counters
        print("stopped", int(c[0] + c[1]), flush=True)
        sys.exit(0)
    print("finished", flush=True)
    """
)


def test_sigint_stops_a_long_fixed_step_run_within_one_call_of_the_step_loop():
    """A real SIGINT to a child running the dilation scene with engine.fixed_step = 2e-5
    (2.5 million steps): it stops within one budget of steps after the last call it reported
    (the timeouts below only keep a broken build from hanging the test)."""
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in child.stdout], daemon=True).start()
    try:
        seen = []
        while len(seen) < 3:
            line = lines.get(timeout=120)
            assert line.startswith("tick"), line
            seen.append(line)
        child.send_signal(signal.SIGINT)
        child.wait(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    rest = []
    while True:
        try:
            rest.append(lines.get(timeout=5))
        except queue.Empty:
            break
    out = seen + rest
    assert out[-1].startswith("stopped"), (out[-3:], child.stderr.read()[-2000:])
    ticks = [int(x.split()[1]) for x in out if x.startswith("tick")]
    stopped = int(out[-1].split()[1])
    assert stopped <= ticks[-1] + 2000 < 2_500_000
