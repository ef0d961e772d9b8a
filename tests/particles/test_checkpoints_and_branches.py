"""Checkpoints change nothing; kept states; branches from another run's state."""

from __future__ import annotations

import numpy as np
import pytest

import granflow
from granflow import states
from granflow.errors import SceneError
from granflow.hooks import MemoryHook
from granflow.particles import stepper
from granflow.particles.measure import shared_contact_fraction
from granflow.particles.solver import RECORDS, ParticleSolver, run_member

from .conftest import small_scene


class Keeper(MemoryHook):
    """A memory hook that also keeps the restart states the run hands out."""

    def __init__(self):
        super().__init__()
        self.kept = {}

    def keep_state(self, strain, state):
        self.kept[float(strain)] = state


def _kept(state, key):
    """The record ``key`` (``"wall"``, ``"prm"``, ``"out"``) of a kept state."""
    return stepper.from_array(RECORDS[key], state[key])


def run(scene, **kw):
    hook = Keeper()
    ParticleSolver().run(scene, [hook], **kw)
    return hook


CASES = {
    "drag-only": {"particles.lubrication": False},
    "lubricated": {"particles.lubrication": True, "engine.springs": "explicit"},
    "lubricated-implicit": {"particles.lubrication": True, "engine.springs": "implicit"},
}


def _scene(case, **over):
    strain = 0.3 if case == "drag-only" else 0.08
    base = {"particles.preshear_strain": strain, "protocol.strain": strain,
            "protocol.record_profiles_at": [0.0, strain]}  # fmt: skip
    return small_scene(**{**base, **CASES[case], **over})


@pytest.mark.parametrize("case", list(CASES))
def test_checkpoint_interval_and_wall_time_change_nothing_in_the_trajectory(case):
    """A checkpoint is taken between two kernel calls and keeps the solve's warm state: a
    run checkpointing at every kernel return (wall interval ~0) and one that never does
    between phases give bit-identical series and profiles (the old engine made checkpoint
    strains kernel goals and dropped the warm state: the bottom pressure moved by 70 %)."""
    never = run(_scene(case, **{"engine.checkpoint_every": 1e3}))
    often = run(_scene(case, **{"engine.checkpoint_every": 0.013,
                                "engine.checkpoint_wall": 1e-9}))  # fmt: skip
    assert len(often.checkpoints) >= len(never.checkpoints) + 3  # (kernel returns are rare)
    for k in never.series:
        assert np.array_equal(never.series[k], often.series[k]), k
    for p, q in zip(never.profiles, often.profiles, strict=True):
        assert np.array_equal(p.Pp_over_Pext, q.Pp_over_Pext)


@pytest.mark.parametrize("case", ["drag-only", "lubricated-implicit"])
def test_resume_from_a_checkpoint_between_kernel_calls_continues_bit_for_bit(case):
    sc = _scene(case, **{"engine.checkpoint_wall": 1e-9})
    full = run(sc)
    cks = full.checkpoints
    picks = [cks[2], cks[len(cks) // 2], cks[-2]]  # pre-shear, mid-run, near the end
    assert {int(c["phase"]) for c in picks} >= {1, 2}
    for ck in picks:
        resumed = run(sc, resume=ck)
        n = len(resumed.series["strain"])
        assert n > 0
        for k in full.series:
            assert np.array_equal(full.series[k][-n:], resumed.series[k]), k


def test_a_short_run_checkpoints_at_the_end_of_preparation_and_at_the_step():
    """A run shorter than checkpoint_every can still be resumed: its phase boundaries are
    checkpoints (the end of the preparation, the step)."""
    h = run(_scene("drag-only", **{"engine.checkpoint_every": 1e3}))
    phases = [int(c["phase"]) for c in h.checkpoints]
    assert phases[:2] == [1, 2]  # the pre-shear about to start, then the step
    at_step = h.checkpoints[1]
    assert _kept(at_step, "out").strain == 0.0 and int(at_step["events_done"]) == 0
    resumed = run(_scene("drag-only", **{"engine.checkpoint_every": 1e3}), resume=at_step)
    for k in h.series:
        assert np.array_equal(h.series[k], resumed.series[k]), k


def test_kept_states_are_at_the_preparation_every_interval_and_the_step():
    sc = _scene("drag-only", **{"particles.preshear_strain": 0.3,
                                "particles.keep_states_every": 0.1})  # fmt: skip
    h = run(sc)
    assert sorted(h.kept) == pytest.approx([-0.3, -0.2, -0.1, 0.0])
    assert int(h.kept[-0.3]["phase"]) == 1 and int(h.kept[0.0]["phase"]) == 1
    assert _kept(h.kept[-0.1], "out").strain == pytest.approx(0.2)


def _source(tmp_path, case="lubricated", **over):
    sc = _scene(case, **over)
    out = tmp_path / "src.zarr"
    granflow.run(sc, out, progress=False)
    return sc, out


def test_a_branch_with_the_source_settings_continues_the_source_bit_for_bit(tmp_path):
    """Branching from the state at the step with the source's own scene and no pre-shear
    reproduces the source's run after the step exactly: a branch differs from its source
    only by what its scene changes."""
    sc, src = _source(tmp_path)
    branch = sc.with_overrides({"particles.start_from": str(src),
                                "particles.preshear_strain": 0.0})  # fmt: skip
    b = granflow.run(branch, tmp_path / "b.zarr", progress=False)
    a = granflow.open_run(src)
    assert b.scene["particles"]["start_from"] == str(src)  # recorded: the branch can be re-run
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k]), k


def test_a_branch_takes_its_own_stiffness_and_settles_before_the_step(tmp_path):
    sc, src = _source(tmp_path, "drag-only")
    k_src = float(_kept(states.read_state(str(src))[0], "prm").k_n)
    branch = sc.with_overrides({"particles.start_from": f"{src}:0",
                                "particles.stiffness": 4 * k_src,
                                "particles.preshear_strain": 0.1})  # fmt: skip
    h = run(branch)
    assert np.all(h.series["stiffness"] == 4 * k_src)
    assert np.all(np.isfinite(h.series["Pp_bottom_over_Pext"]))
    assert h.series["max_overlap"].max() < 0.02 / 2  # four times stiffer: smaller overlaps


def test_realisations_branch_one_per_listed_state(tmp_path):
    sc, src = _source(tmp_path, "drag-only", **{"particles.keep_states_every": 0.1})
    specs = [f"{src}:-0.2", f"{src}:-0.1", f"{src}:0"]
    branch = sc.with_overrides({"particles.start_from": specs, "particles.realizations": 3,
                                "particles.preshear_strain": 0.0})  # fmt: skip
    run_ = granflow.run(branch, tmp_path / "ens.zarr", progress=False)
    H0 = [m.series["H_over_a"][0] for m in run_.members]
    src_H = [float(_kept(states.read_state(s)[0], "wall").H) for s in specs]
    assert H0 == pytest.approx(src_H, rel=1e-2)
    assert len(set(H0)) == 3  # three different starting layers
    # the member of the source's own step state continues the source exactly
    assert np.array_equal(run_.members[2].series["H_over_a"],
                          granflow.open_run(src).series["H_over_a"])  # fmt: skip


@pytest.mark.parametrize(
    "over, key, fragment",
    [
        ({"particles.count": 90}, "particles.count", "80 mobile disks"),
        ({"particles.width_over_a": 15.0}, "particles.width_over_a", "box width"),
        ({"suspension.size_ratio": 1.2}, "suspension.size_ratio", "radii"),
    ],
)
def test_a_branch_of_another_geometry_is_refused_naming_the_key(tmp_path, over, key, fragment):
    sc, src = _source(tmp_path, "drag-only")
    branch = sc.with_overrides({"particles.start_from": str(src), **over})
    with pytest.raises(SceneError, match=key) as err:
        run(branch)
    assert fragment in str(err.value)


def test_a_missing_kept_state_is_refused_listing_the_kept_ones(tmp_path):
    sc, src = _source(tmp_path, "drag-only")
    with pytest.raises(SceneError, match="particles.start_from") as err:
        run(sc.with_overrides({"particles.start_from": f"{src}:-5"}))
    assert "keeps states at" in str(err.value)
    with pytest.raises(SceneError, match="particles.start_from"):
        run(sc.with_overrides({"particles.start_from": str(tmp_path / "nowhere.zarr")}))


def test_a_list_of_states_must_have_one_per_realisation():
    with pytest.raises(SceneError, match="particles.start_from"):
        small_scene(**{"particles.start_from": ["a.zarr", "b.zarr"],
                       "particles.realizations": 3})  # fmt: skip
    with pytest.raises(SceneError, match="checkpoint_wall"):
        small_scene(**{"engine.checkpoint_wall": "3 m"})
    assert (
        small_scene(**{"engine.checkpoint_wall": "2 min"}).engine.options.checkpoint_wall_seconds
        == 120
    )


def test_states_of_one_preshear_a_few_strain_apart_have_rearranged_their_contacts():
    """How realisations branched from one long pre-shear are made independent: kept states a
    few strain apart have rearranged most of their contact network (the microstructure the
    early response depends on). The shared fraction falls steadily with the strain between
    them, to under a third of its short-lag value by 3 strain (measured: 0.98 at 0.01, 0.57 at
    0.5, 0.40 at 1, 0.22 at 3, 0.18 at 4 here, N = 80 at J = 1e-2: contacts between disks at
    the same height, sheared together, live longest). The study using such states also
    checks that the responses of neighbouring realisations are uncorrelated
    (benchmarks/rigid_limit.py)."""
    sc = small_scene(**{"particles.preshear_strain": 4.0, "particles.keep_states_every": 0.5,
                        "protocol.strain": 1e-3, "protocol.record_profiles_at": [0.0]})  # fmt: skip
    h = Keeper()
    run_member(sc, [h])
    k = h.kept
    near = shared_contact_fraction(k[-0.5], k[-0.5])
    assert near == 1.0
    lag = {d: np.mean([shared_contact_fraction(k[s - d], k[s]) for s in k if s - d in k])
           for d in (0.5, 1.0, 2.0, 3.0)}  # fmt: skip
    assert lag[0.5] > lag[1.0] > lag[2.0] > lag[3.0]
    assert lag[3.0] < 1.0 / 3.0


class StopAt(MemoryHook):
    """Raise Ctrl-C at the ``n``-th record (a run killed part-way)."""

    def __init__(self, n):
        super().__init__()
        self.n = n

    def record(self, rec):
        super().record(rec)
        if len(self._rows) >= self.n:
            raise KeyboardInterrupt


@pytest.mark.parametrize("case", ["drag-only", "lubricated"])
def test_an_interrupted_store_resumes_to_the_uninterrupted_series(tmp_path, case):
    """Interrupted after a few records, with no strain checkpoint due (only the phase
    boundaries and the wall-time ones), a run resumes from its store to the series of a run
    that was never interrupted, bit for bit."""
    sc = _scene(case, **{"engine.checkpoint_every": 1e3, "engine.checkpoint_wall": 1e-9})
    whole = granflow.run(sc, tmp_path / "whole.zarr", progress=False)
    out = tmp_path / "cut.zarr"
    with pytest.raises(KeyboardInterrupt):
        granflow.run(sc, out, hooks=[StopAt(6)], progress=False)
    assert granflow.open_run(out).status == "interrupted"
    resumed = granflow.run(None, out, resume=True, progress=False)
    assert resumed.status == "complete"
    for k in whole.series:
        assert np.array_equal(whole.series[k], resumed.series[k]), k


def test_the_cli_branches_with_from_and_records_it_in_the_scene(tmp_path, capsys):
    from granflow.cli import main

    sc, src = _source(tmp_path, "drag-only", **{"particles.keep_states_every": 0.1})
    toml = tmp_path / "scene.toml"
    toml.write_text(_toml(sc))
    out = tmp_path / "b.zarr"
    code = main(["run", str(toml), "--from", f"{src}:-0.1", "--from", f"{src}:0",
                 "--set", "particles.preshear_strain=0.0", "-o", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    run_ = granflow.open_run(out)
    assert run_.scene["particles"]["start_from"] == [f"{src}:-0.1", f"{src}:0"]
    assert run_.scene["particles"]["realizations"] == 2 and len(run_.members) == 2
    assert main(["run", "dilation", "--from", str(src), "-o", str(tmp_path / "c.zarr")]) == 2
    assert "particles" in capsys.readouterr().err


def _toml(scene) -> str:
    from granflow.tomlwrite import dumps

    return dumps(scene.to_dict())
