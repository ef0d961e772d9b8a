"""Progress through every phase (issue 13): one bar over the named phases, an ETA that is sane
from the start, fed synthetic wall times (behaviour, not timings)."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.hooks import RunInfo
from granflow.runs.progress import ProgressClock, ProgressHook


def _particle_like_clock():
    """A particle run: a short preparation, a pre-shear of strain 2 at 20 s per strain, then
    strain 2 after the step at 15 s per strain, records log-spaced from 1e-4."""
    records = [0.0, *np.geomspace(1e-4, 2.0, 35)]
    phases = (("prepare", 1.0, 0.0), ("pre-shear", 2.0, 1.0), ("run", 2.0, 1.0))
    return ProgressClock(phases, 2.0, records, by="records+strain"), records


def test_no_eta_before_anything_is_measured_and_a_phase_of_weight_0_is_not_predicted():
    clock, _ = _particle_like_clock()
    clock.report("prepare", 0.0, now=0.0)
    clock.report("prepare", 0.5, now=10.0)
    assert clock.eta(10.0) is None
    assert clock.fraction == 0.0 and clock.phase == "prepare"


def test_the_eta_early_in_the_pre_shear_is_within_a_fifth_of_the_true_time_left():
    clock, _ = _particle_like_clock()
    clock.report("prepare", 1.0, now=30.0)  # (the preparation's 30 s are not a rate)
    t = 30.0
    for s in np.linspace(0.0, 0.2, 11):
        clock.report("pre-shear", s, now=t + 20.0 * s)
    now = t + 20.0 * 0.2
    true_left = 20.0 * 1.8 + 15.0 * 2.0
    assert clock.eta(now) == pytest.approx(true_left, rel=0.2)
    assert clock.phase == "pre-shear" and 0.04 < clock.fraction < 0.06


def test_the_eta_in_the_run_uses_what_the_pre_shear_measured():
    clock, _ = _particle_like_clock()
    clock.report("pre-shear", 0.0, now=0.0)
    clock.report("pre-shear", 2.0, now=40.0)
    clock.record(0.0, now=40.0)
    eta = clock.eta(40.0)
    assert eta == pytest.approx(40.0, rel=0.05)  # strain 2 at the pre-shear's rate
    assert clock.phase == "run" and clock.describe().startswith("run strain")


def test_a_solver_that_resolves_log_spaced_records_alike_gets_a_sane_first_eta():
    """The continuum demo: kernels compiled before the first record, then every log-spaced
    record costs the same wall time; the strain of the first records is tiny, so a bar over
    strain extrapolated a first ETA of thousands of hours."""
    records = [0.0, *np.geomspace(1e-4, 50.0, 60)]
    clock = ProgressClock((), 50.0, records)  # the continuum's RunInfo: no phases, by records
    t0 = 120.0  # set-up and compilation before the first record
    clock.record(records[0], now=t0)
    for k, s in enumerate(records[1:4], start=1):
        clock.record(s, now=t0 + 0.5 * k)
    now = t0 + 1.5
    true_left = 0.5 * (len(records) - 4)
    assert clock.eta(now) == pytest.approx(true_left, rel=0.1)
    naive = (now - 0.0) / (records[3] / 50.0) * (1 - records[3] / 50.0)  # over strain
    assert naive > 1e6  # (what the bar over strain said)


def test_the_bar_names_the_phase_and_reaches_the_end(monkeypatch):
    clock_now = [0.0]
    hook = ProgressHook(2.0, delay=0.0, desc="particles")
    scene = {"protocol": {"strain": 2.0}}
    info = RunInfo(
        solver="particles",
        scene=scene,
        profile_length=4,
        phases=(("prepare", 1.0, 0.0), ("pre-shear", 1.0, 1.0), ("run", 2.0, 1.0)),
        progress_by="records+strain",
    )
    hook.start(info)
    hook._clock_fn = lambda: clock_now[0]
    hook._started = 0.0
    for k, s in enumerate(np.linspace(0, 1, 6)):
        clock_now[0] = 1.0 + k
        hook._shown = -1.0
        hook.progress("pre-shear", s, 1.0)
    assert "pre-shear strain 1/1" in hook._bar.unit and "ETA" in hook._bar.unit
    for k, s in enumerate([0.0, 0.5, 1.0, 2.0]):
        clock_now[0] = 10.0 + k
        hook._shown = -1.0
        hook.record({"strain": s})
    assert hook.clock.fraction == pytest.approx(1.0)
    assert hook._bar.n == 1000 and "run strain 2/2" in hook._bar.unit
    hook.finish("complete")
