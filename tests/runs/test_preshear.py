"""The particle engine's pre-shear records and phases (issue 13): the approach to the steady
state before the step is recorded (``preshear/``) without changing the run."""

from __future__ import annotations

import numpy as np
import pytest

import granflow
from granflow.hooks import MemoryHook
from granflow.particles import solver as psolver

SMALL = {
    "particles.lubrication": False,
    "particles.count": 80,
    "particles.width_over_a": 14.0,
    "particles.preshear_strain": 0.3,
    "protocol.J_initial": 1e-2,
    "protocol.J_final": 2e-2,
    "protocol.strain": 0.05,
    "protocol.record_profiles_at": [0.0, 0.05],
    "protocol.first_record": 1e-3,
    "protocol.records_per_decade": 4,
}


@pytest.fixture(scope="module")
def scene():
    return granflow.load_scene("particles-dilation", SMALL)


def _run(scene, monkeypatch=None, quiet=False):
    hook = MemoryHook()
    if quiet:  # the engine as before issue 13: no progress, no pre-shear records
        monkeypatch.setattr(psolver._Progress, "__call__", lambda self, sim: None)
        monkeypatch.setattr(psolver._Progress, "record", lambda self, sim: None)
        monkeypatch.setattr(psolver._Progress, "start", lambda self, sim: None)
    psolver.run_member(scene, [hook])
    return hook


def test_pre_shear_records_come_before_the_step_with_negative_strains_up_to_0(scene):
    hook = _run(scene)
    pre = hook.preshear_rows
    s = np.array([r["strain"] for r in pre])
    assert s[0] == -0.3 and s[-1] == 0.0 and np.all(np.diff(s) > 0)
    assert len(pre) > 5  # (at most PRESHEAR_RECORDS + 1: at kernel returns)
    assert {r["J_ext"] for r in pre} == {1e-2}  # at J_initial, before the step
    assert all(np.isfinite(r["H_over_a"]) and r["H_over_a"] > 0 for r in pre)
    assert (hook.series["strain"] >= 0).all()  # the series start at the step


def test_the_phases_are_named_in_order_prepare_pre_shear_run(scene):
    names = [p[0] for p in _run(scene).phases]
    order = [n for k, n in enumerate(names) if k == 0 or names[k - 1] != n]
    assert order == ["prepare", "pre-shear", "run"]


def test_recording_the_pre_shear_changes_nothing_after_the_step(scene, monkeypatch):
    a = _run(scene)
    b = _run(scene, monkeypatch, quiet=True)
    assert b.preshear_rows == []
    assert a.series.keys() == b.series.keys()
    for name in a.series:
        np.testing.assert_array_equal(a.series[name], b.series[name])
    for pa, pb in zip(a.profiles, b.profiles, strict=True):
        np.testing.assert_array_equal(pa.phi, pb.phi)


def test_a_particle_store_keeps_the_pre_shear_in_its_own_group(scene, tmp_path):
    r = granflow.run(scene, tmp_path / "p.zarr", progress=False)
    assert r.preshear["strain"][0] == -0.3 and r.preshear["strain"][-1] == 0.0
    assert r.series["strain"].min() == 0.0
    assert r.attrs["n_preshear"] == r.preshear["strain"].size
    assert "phase" not in r.attrs  # (only while the run goes)
