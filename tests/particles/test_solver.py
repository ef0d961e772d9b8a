"""The particle solver end to end: records, steps, steady state, reproducibility, resume."""

from __future__ import annotations

import numpy as np
import pytest

import granflow
from granflow.errors import SceneError
from granflow.hooks import SERIES, Hook, MemoryHook
from granflow.particles.solver import EXTRA_SERIES, ParticleSolver, Simulation, quick_scene

from .conftest import small_scene


def run(scene, **kw):
    hook = MemoryHook()
    ParticleSolver().run(scene, [hook], **kw)
    return hook


@pytest.fixture(scope="module")
def dilation_run():
    return run(small_scene(**{"protocol.J_final": 0.1, "protocol.strain": 1.0,
                              "protocol.record_profiles_at": [0.0, 0.01, 1.0]}))  # fmt: skip


def test_run_records_exactly_the_schema_series_and_the_engine_extras(dilation_run):
    h = dilation_run
    assert set(h.series) == set(SERIES) | set(EXTRA_SERIES)
    assert set(h.info.extra_series) == set(EXTRA_SERIES)
    s = h.series["strain"]
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) > 0)
    assert s[1] == pytest.approx(1e-3)  # dense right after the step
    assert [p.strain for p in h.profiles] == [0.0, 0.01, 1.0]
    for p in h.profiles:
        assert len(p.y_over_a) <= h.info.profile_length
        assert np.all(np.diff(p.y_over_a) > 0)
        assert 2.0 <= p.y_over_a[1] - p.y_over_a[0] <= 4.0


def test_dilation_step_raises_the_layer(dilation_run):
    H = dilation_run.series["H_over_a"]
    assert H[-1] > H[0] * 1.015


def test_pressure_right_after_a_step_is_the_old_pressure(dilation_run):
    """At strain 0+ nothing has moved: P_p / P_ext jumps to J_f / J_i (within noise)."""
    h = dilation_run
    assert h.series["J_ext"][0] == 0.1
    assert 3.0 < h.series["Pp_mean_over_Pext"][0] < 20.0  # J_f / J_i = 10
    assert h.profiles[0].Pp_over_Pext.mean() == pytest.approx(
        h.series["Pp_mean_over_Pext"][0], rel=0.2
    )


def test_compaction_step_lowers_the_layer():
    over = {"protocol.J_initial": 0.1, "protocol.J_final": 1e-2, "protocol.strain": 1.0}
    h = run(small_scene(**over, **{"protocol.record_profiles_at": [0.0]}))
    H = h.series["H_over_a"]
    assert H[-1] < H[0] * 0.97


@pytest.mark.slow
def test_steady_state_particle_pressure_equals_the_imposed_pressure_and_is_flat(full_checks):
    """Time averages at constant J_ext: mean, bottom and top P_p equal P_ext within the
    measured noise, and the slab profile is flat."""
    J = 0.01  # steady states are reached fastest (in cost) at small J: D ~ J^-(1+beta)
    n = 300 if full_checks else 120
    sc = small_scene(**{"particles.count": n, "particles.width_over_a": 16.0,
                        "protocol.J_initial": J, "protocol.J_final": J})  # fmt: skip
    sim = Simulation(sc)
    sim.compress()
    sim.advance_to(10.0 if full_checks else 3.0, J)
    sim.start_phase(2)
    sim.measure(J)  # starts the overlap record here
    samples, profiles = [], []
    for s in np.arange(0.05, 30.0 if full_checks else 6.0, 0.05):
        sim.advance_to(s, J)
        rec = sim.measure(J)
        samples.append([rec[k] for k in ("Pp_mean_over_Pext", "Pp_bottom_over_Pext",
                                          "Pp_top_over_Pext", "max_overlap")])  # fmt: skip
        y, _, pp, _ = sim.profiles(J)
        profiles.append(np.interp(np.linspace(0.1, 0.9, 5), y / sim.H, pp))
    x = np.array(samples)
    blocks = x[: len(x) // 8 * 8, :3].reshape(8, -1, 3).mean(axis=1)  # 8 block means
    noise = blocks.std(axis=0, ddof=1) / np.sqrt(8)
    assert np.all(np.abs(x[:, :3].mean(axis=0) - 1.0) < 3 * noise + 0.05)
    prof = np.mean(profiles, axis=0)
    assert np.all(np.abs(prof - 1.0) < 0.3)
    assert x[:, 3].max() < 0.02


def test_same_seed_gives_the_same_run_bit_for_bit_and_another_seed_another_run():
    sc = small_scene(**{"particles.preshear_strain": 0.2, "protocol.strain": 0.05,
                        "protocol.record_profiles_at": [0.0]})  # fmt: skip
    a, b = run(sc), run(sc)
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k]), k
    c = run(sc.with_overrides({"particles.seed": 2}))
    assert not np.array_equal(a.series["H_over_a"], c.series["H_over_a"])
    m1 = run(sc, member=1)
    assert np.array_equal(m1.series["H_over_a"], c.series["H_over_a"])  # member 1 = seed + 1


@pytest.mark.parametrize(
    "lubrication, springs",
    [(False, "auto"), (True, "explicit"), (True, "implicit")],
    ids=["drag-only", "lubricated", "lubricated-implicit"],
)
def test_resume_from_a_checkpoint_continues_bit_for_bit(lubrication, springs):
    # lubricated: the solve's warm state (factorisation, CG start) is dropped at checkpoints;
    # implicit springs: also the second state and the step carried from call to call
    strain = 0.1 if lubrication else 0.3
    sc = small_scene(**{"particles.preshear_strain": strain, "protocol.strain": strain,
                        "engine.checkpoint_every": 0.04 if lubrication else 0.1,
                        "particles.lubrication": lubrication, "engine.springs": springs,
                        "protocol.record_profiles_at": [0.0, strain]})  # fmt: skip
    full = run(sc)
    assert len(full.checkpoints) >= 4  # pre-shear and run
    for ck in (full.checkpoints[1], full.checkpoints[-1]):
        resumed = run(sc, resume=ck)
        n = len(resumed.series["strain"])
        for k in full.series:
            assert np.array_equal(full.series[k][-n:], resumed.series[k]), k
        assert np.array_equal(full.profiles[-1].Pp_over_Pext, resumed.profiles[-1].Pp_over_Pext)


EXTREMES = {
    "J=1e-5": {"protocol.J_initial": 1e-5, "protocol.J_final": 1e-5 * 1e3},
    "J=1": {"protocol.J_initial": 1.0, "protocol.J_final": 1e-3},
    "dilation 1e-4 to 1e-1": {"protocol.J_initial": 1e-4, "protocol.J_final": 1e-1},
    "kappa=0": {"walls.top.kappa": 0.0, "protocol.J_final": 1.0},
    "kappa=1e3": {"walls.top.kappa": 1e3, "protocol.J_final": 1e-4},
    "N=50": {"particles.count": 50, "particles.width_over_a": 10.0},
    "N=2000": {"particles.count": 2000, "particles.width_over_a": 60.0},
    "N=5000": {"particles.count": 5000, "particles.width_over_a": 120.0},
    "frictionless": {"particles.friction": 0.0, "protocol.J_final": 1e-1},
    # lubricated (auto springs: implicit where the stiff springs would bound the explicit step)
    "lubricated J=1e-5": {"particles.lubrication": True, "protocol.J_initial": 1e-5,
                          "protocol.J_final": 1e-2},
    "lubricated J=1": {"particles.lubrication": True, "protocol.J_initial": 1.0,
                       "protocol.J_final": 1e-3},
    "lubricated kappa=0": {"particles.lubrication": True, "walls.top.kappa": 0.0,
                           "protocol.J_final": 1.0},
    "lubricated N=2000": {"particles.lubrication": True, "particles.count": 2000,
                          "particles.width_over_a": 60.0},
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("case", list(EXTREMES))
def test_extreme_scenes_run_without_nan_escape_or_excess_overlap(case, full_checks):
    # the cost per strain scales with the stiffness, ~ 1/J_initial: shorter runs at small J
    J_i = EXTREMES[case].get("protocol.J_initial", 1e-2)
    f = min(1.0, J_i / 1e-2) ** 0.25
    over = {"particles.preshear_strain": (0.5 if full_checks else 0.05) * f,
            "protocol.strain": (1.0 if full_checks else 0.02) * f,
            "protocol.record_profiles_at": [0.0], "protocol.first_record": 1e-4}  # fmt: skip
    over.update(EXTREMES[case])
    h = run(small_scene(**over))
    s = h.series
    for k in s:
        assert np.all(np.isfinite(s[k])), k
    assert np.all(s["max_overlap"][1:] < 0.02)  # the auto stiffness bound
    assert np.all(s["H_over_a"] > 0)


@pytest.mark.parametrize(
    ("over", "key"),
    [
        ({"particles.width_over_a": 5.0}, "particles.width_over_a"),
        ({"particles.count": 5}, "particles.count"),
        ({"particles.count": 12, "particles.width_over_a": 66.0}, "particles.count"),
        ({"suspension.size_ratio": 0.0}, "suspension.size_ratio"),
        ({"suspension.size_ratio": 6.0, "particles.width_over_a": 11.0},
         "particles.width_over_a"),
        ({"particles.stiffness": -3.0}, "particles.stiffness"),
        ({"particles.friction": -0.1}, "particles.friction"),
        ({"particles.width_over_a": 30.0, "particles.aspect_ratio": 2.0},
         "particles.aspect_ratio"),
        ({"particles.displacement_limit": 0.5}, "particles.displacement_limit"),
        ({"protocol.J_initial": 0.0}, "protocol.J_initial"),
        ({"engine.skin": 0.0}, "engine.skin"),
    ],
)  # fmt: skip
def test_impossible_particle_scene_is_refused_naming_the_key(over, key):
    with pytest.raises(SceneError) as err:
        granflow.load_scene("particles-dilation", over)
    assert err.value.key == key
    assert key in str(err.value)


def test_unknown_particle_key_suggests_the_nearest():
    with pytest.raises(SceneError, match="did you mean 'count'"):
        granflow.load_scene("particles-dilation", {"particles.cuont": 100})


def test_quick_size_is_small_and_keeps_the_step():
    sc = granflow.load_scene("particles-compaction")
    q = quick_scene(sc)
    assert q.particles.count < sc.particles.count
    assert q.protocol.J_initial == sc.protocol.J_initial
    assert q.protocol.J_final == sc.protocol.J_final
    assert max(q.protocol.record_profiles_at) == q.protocol.strain


def test_particle_scenes_are_built_in_and_use_the_particle_engine():
    for name in ("particles-dilation", "particles-compaction"):
        sc = granflow.load_scene(name)
        assert sc.engine.solver == "particles"
        assert sc.particles.count == 600


def test_realisations_run_as_independent_members_and_store_their_mean(tmp_path):
    import zarr

    from granflow.runs.run import run as run_store

    sc = small_scene(**{"particles.realizations": 2, "engine.workers": 2,
                        "particles.preshear_strain": 0.1, "protocol.strain": 0.05,
                        "protocol.record_profiles_at": [0.0, 0.05]})  # fmt: skip
    out = tmp_path / "members.zarr"
    result = run_store(sc, out, progress=False)
    assert "complete" in repr(result)
    g = zarr.open_group(str(out), mode="r")
    h0 = g["members/0/series/H_over_a"][:]
    h1 = g["members/1/series/H_over_a"][:]
    assert not np.array_equal(h0, h1)
    assert g["series/H_over_a"][:] == pytest.approx(0.5 * (h0 + h1), rel=1e-12)
    # each member is the single run of its seed, bit-for-bit (threads share nothing)
    alone = run(sc.with_overrides({"particles.realizations": 1}), member=1)
    assert np.array_equal(alone.series["H_over_a"], h1)


@pytest.mark.slow
def test_steady_area_fraction_falls_with_the_viscous_number(full_checks):
    """Through the engine's records: phi_SS(J) decreases over J in [1e-3, 1e-1], and the
    recorded friction mu = tau/P (top-wall stress) is that of a frictional granular flow.
    (mu rising with J, with statistical errors: tests/particles/test_steady_rheology.py.)"""
    Js = [1e-3, 1e-2, 1e-1] if full_checks else [1e-2, 1e-1]
    phi, mu = [], []
    for J in Js:
        sc = small_scene(**{"protocol.J_initial": J, "protocol.J_final": J})
        sim = Simulation(sc)
        sim.compress()
        sim.advance_to(3.0 if full_checks else 1.5, J)
        sim.measure(J)
        recs = []
        for _ in range(60 if full_checks else 20):
            sim.advance_to(sim.strain + 0.05, J)
            recs.append(sim.measure(J))
        phi.append(np.mean([r["phi_mean"] for r in recs]))
        mu.append(np.mean([r["tau_mean_over_Pext"] for r in recs]))
    assert np.all(np.diff(phi) < -0.02)
    assert np.all((np.array(mu) > 0.2) & (np.array(mu) < 0.8))


class _InterruptOnFirstRecord(Hook):
    """A root hook whose member hooks note their events and press Ctrl-C (SIGINT to this
    process, delivered to the main thread) at the first record of any member."""

    def __init__(self):
        import threading

        self.events, self.sent_at, self.lock = [], None, threading.Lock()

    def for_member(self, k):
        import os
        import signal
        import time

        root = self

        class Member(Hook):
            def start(self, info):
                root.events.append((k, "start"))

            def record(self, rec):
                with root.lock:
                    if root.sent_at is None:
                        root.sent_at = time.perf_counter()
                        os.kill(os.getpid(), signal.SIGINT)

            def finish(self, status, message=""):
                root.events.append((k, status))

        return Member()


def test_ctrl_c_stops_every_threaded_member_at_its_next_kernel_call():
    # engine.workers = 2, three members (one queued): Ctrl-C reaches the main thread only; the
    # running members must stop at once (they used to run to their end), the queued one never
    # starts, and each stopped member reports "interrupted"
    import signal
    import time

    from granflow.particles.solver import run_members

    sc = small_scene(**{"particles.realizations": 3, "engine.workers": 2,
                        "particles.preshear_strain": 0.05, "protocol.strain": 30.0,
                        "protocol.record_profiles_at": [0.0]})  # fmt: skip
    hook = _InterruptOnFirstRecord()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_members(sc, [hook])
    finally:
        signal.signal(signal.SIGINT, previous)
    stopped_after = time.perf_counter() - hook.sent_at
    assert stopped_after < 5.0  # s (a member runs ~30 strain: minutes)
    started = {k for k, e in hook.events if e == "start"}
    assert started == {0, 1}
    assert sorted(k for k, e in hook.events if e == "interrupted") == [0, 1]
