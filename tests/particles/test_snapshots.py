"""Particle snapshots: where they are taken, what they hold, how the store keeps them."""

from __future__ import annotations

import math

import numpy as np
import pytest

import granflow
from granflow import states
from granflow.errors import SceneError
from granflow.hooks import SNAPSHOT_FIELDS, MemoryHook
from granflow.particles import solver as psolver
from granflow.particles import stepper
from granflow.runs import snapshots as rsnap
from granflow.runs.store import StoreError

from .conftest import small_scene

STRAIN = {"drag-only": 0.2, "lubricated": 0.06}


def _scene(case, **over):
    s = STRAIN[case]
    base = {"particles.preshear_strain": 0.2, "protocol.strain": s,
            "protocol.J_final": 0.1, "protocol.record_profiles_at": [0.0, 0.01, s],
            "particles.lubrication": case == "lubricated"}  # fmt: skip
    return small_scene(**{**base, **over})


@pytest.fixture(scope="module", params=["drag-only", "lubricated"])
def stored(request, tmp_path_factory):
    case = request.param
    out = tmp_path_factory.mktemp("snap") / f"{case}.zarr"
    return case, granflow.run(_scene(case), out, progress=False)


def _kept(run, strain=0.0):
    st, _ = states.read_state(f"{run.path}:{strain}")
    return st


def test_snapshots_come_at_the_profile_strains_and_the_end_by_default(stored):
    case, run = stored
    assert run.snapshot_strains == [0.0, 0.01, STRAIN[case]]


def test_the_snapshot_at_the_step_holds_the_kept_state_s_disks_exactly(stored):
    _, run = stored
    snap, st = run.snapshot(0.0), _kept(run)
    assert np.array_equal(snap["position"], st["pos"])
    assert np.array_equal(snap["radius"], st["radii"])
    assert snap["H_over_a"] == float(stepper.from_array(stepper.WALL_DTYPE, st["wall"]).H)


def test_every_mobile_disk_is_force_free_contact_plus_lubrication_plus_drag(stored):
    """The overdamped balance of the engine (resistance.py): F_contact + F_lub - c_i (U_i -
    U_inf(y_i)) = 0 for each mobile disk, with U_inf = (gammadot y, 0). The drag coefficient
    comes from the kept state, the velocities from the snapshot's solve, the forces from the
    pair routines: a wrong sign, pair convention or missing force breaks it."""
    case, run = stored
    st = _kept(run)
    nm = int(st["layout"][0])
    c_t = st["c_t"]  # Stokes drag: the same at every strain
    for s in run.snapshot_strains:
        snap = run.snapshot(s)
        pos, vel = snap["position"], snap["velocity"]
        rel = vel[:nm] - np.column_stack([pos[:nm, 1], np.zeros(nm)])
        total = snap["contact_force"][:nm] - c_t[:, None] * rel
        assert ("lubrication_force" in snap) == (case == "lubricated")
        if case == "lubricated":
            total = total + snap["lubrication_force"][:nm]
            # the lubrication carries part of the load: without it the balance fails
            lub = np.abs(snap["lubrication_force"][:nm]).max()
            assert lub > 1e-3 * np.abs(snap["contact_force"][:nm]).max()
        scale = np.abs(snap["contact_force"][:nm]).max()
        assert scale > 0
        assert np.abs(total).max() <= 1e-9 * scale, s


def test_the_walls_move_as_the_engine_moves_them(stored):
    _, run = stored
    snap = run.snapshot(run.snapshot_strains[-1])
    sp, vel = snap["species"], snap["velocity"]
    assert set(np.unique(sp[: snap["n_mobile"]])) == {0, 1}
    assert np.all(sp[snap["n_mobile"] : snap["n_mobile"] + snap["n_bottom"]] == 2)
    assert np.all(sp[-snap["n_top"] :] == 3)
    assert np.all(vel[sp == 2] == 0.0) and np.all(snap["angular_velocity"][sp >= 2] == 0.0)
    top = vel[sp == 3]
    assert np.allclose(top[:, 0], snap["H_over_a"]) and np.all(top[:, 1] == snap["wall_velocity"])


def test_the_disk_pressures_sum_to_the_contact_virial_from_the_overlaps(tmp_path):
    """sum_i pi a_i^2 P_i = (1/2) sum_contacts |r| k_n delta (drag only): the tangential
    forces are normal to the branch and drop out of r . F, so the overlaps and the stiffness
    alone give the total, independently of the pair list and the force kernel."""
    run = granflow.run(_scene("drag-only"), tmp_path / "p.zarr", progress=False)
    for s in run.snapshot_strains:
        snap = run.snapshot(s)
        pos, r, lx = snap["position"], snap["radius"], snap["width_over_a"]
        d = pos[None, :, :] - pos[:, None, :]
        d[..., 0] -= lx * np.rint(d[..., 0] / lx)
        dist = np.hypot(d[..., 0], d[..., 1])
        overlap = r[:, None] + r[None, :] - dist
        iu = np.triu_indices(r.size, 1)
        touch = overlap[iu] > 0
        virial = 0.5 * np.sum(dist[iu][touch] * snap["stiffness"] * overlap[iu][touch])
        total = np.sum(math.pi * r**2 * snap["pressure_over_Pext"]) / snap["J_ext"]
        assert total == pytest.approx(virial, rel=1e-9)
        assert total > 0


def test_each_array_carries_its_dimension_names_and_units(stored):
    import zarr

    _, run = stored
    g = zarr.open_group(str(run.path), mode="r")["snapshots"]["0.01"]
    assert g.attrs["complete"] is True
    for name in g.array_keys():
        dims, units = SNAPSHOT_FIELDS[name]
        assert tuple(g[name].metadata.dimension_names) == dims
        assert g[name].attrs.get("granflow_units", g[name].attrs["units"]) == units
    assert run.snapshot(0.01)["units"]["velocity"] == "mean_radius*shear_rate"


def test_taking_snapshots_changes_nothing_in_the_trajectory(monkeypatch):
    """Series and profiles of a run whose snapshots are evaluated equal, bit for bit, those
    of the same run with the evaluation replaced by nothing (the forces are evaluated on
    copies: the springs, the stepper and the tuning are untouched)."""
    sc = _scene("lubricated")
    with_snaps = MemoryHook()
    psolver.run_member(sc, [with_snaps])
    assert sorted(with_snaps.snapshots) == [0.0, 0.01, STRAIN["lubricated"]]
    monkeypatch.setattr(psolver, "particle_snapshot", lambda sim, J: ({}, {}))
    without = MemoryHook()
    psolver.run_member(sc, [without])
    for k in with_snaps.series:
        assert np.array_equal(with_snaps.series[k], without.series[k], equal_nan=True), k
    for p, q in zip(with_snaps.profiles, without.profiles, strict=True):
        assert np.array_equal(p.Pp_over_Pext, q.Pp_over_Pext)


def test_snapshot_every_adds_its_strains_from_the_step_and_keeps_the_end():
    sc = _scene("drag-only", **{"engine.snapshot_every": 0.07})
    hook = MemoryHook()
    psolver.run_member(sc, [hook])
    want = sorted({0.0, 0.07, 0.14, 0.01, 0.2})
    assert sorted(hook.snapshots) == pytest.approx(want, abs=1e-15)
    data, meta = hook.snapshots[0.2]
    assert meta["strain"] == 0.2 and data["position"].shape == (meta["n_mobile"]
                                                                + meta["n_bottom"]
                                                                + meta["n_top"], 2)  # fmt: skip
    # a strain of the record grid within round-off is that record's strain
    rec = np.asarray(sc.protocol.record_strains())
    for s in hook.snapshots:
        assert s in rec or s in (0.07, 0.14)


@pytest.mark.parametrize("value", [0, -0.5, "often", True])
def test_a_bad_snapshot_interval_is_refused_naming_the_key(value):
    with pytest.raises(SceneError, match="engine.snapshot_every"):
        _scene("drag-only", **{"engine.snapshot_every": value})


def test_a_continuum_scene_has_no_snapshot_key():
    with pytest.raises(SceneError, match="engine.snapshot_every"):
        granflow.load_scene("dilation", ["engine.snapshot_every=1"])


class _Explodes:
    """An array whose conversion is interrupted: a writer killed in the middle of a snapshot."""

    def __array__(self, dtype=None, copy=None):
        raise KeyboardInterrupt


def test_a_snapshot_killed_half_written_is_neither_listed_nor_read(stored, tmp_path):
    import shutil

    import zarr

    _, run = stored
    copy = tmp_path / "copy.zarr"
    shutil.copytree(run.path, copy)
    g = zarr.open_group(str(copy), mode="r+", use_consolidated=False)  # (as a writer)
    snap = run.snapshot(0.01)
    data = {k: snap[k] for k in ("position", "radius")} | {"velocity": _Explodes()}
    with pytest.raises(KeyboardInterrupt):
        rsnap.write_snapshot(g, 0.03, data, {"J_ext": 0.1})
    assert "0.03" in g["snapshots"] and "position" in g["snapshots"]["0.03"]  # (written)
    again = granflow.open_run(copy)
    assert 0.03 not in again.snapshot_strains
    with pytest.raises(StoreError, match=r"no particle snapshot at strain 0\.03; it has"):
        again.snapshot(0.03)


def test_an_interrupted_run_resumes_to_the_same_snapshots(stored, tmp_path):
    class StopAtSecondSnapshot(MemoryHook):
        def snapshot(self, strain, data, meta):
            super().snapshot(strain, data, meta)
            if len(self.snapshots) == 2:
                raise KeyboardInterrupt

    case, whole = stored
    sc = _scene(case)  # (resumed from the step: the snapshots there are written again)
    out = tmp_path / "cut.zarr"
    with pytest.raises(KeyboardInterrupt):
        granflow.run(sc, out, hooks=[StopAtSecondSnapshot()], progress=False)
    assert granflow.open_run(out).snapshot_strains == [0.0, 0.01]
    resumed = granflow.run(None, out, resume=True, progress=False)
    assert resumed.snapshot_strains == whole.snapshot_strains
    for s in whole.snapshot_strains:
        a, b = whole.snapshot(s), resumed.snapshot(s)
        for k in a["units"]:
            assert np.array_equal(a[k], b[k]), (s, k)


def test_realisations_keep_their_snapshots_per_member(tmp_path):
    sc = _scene("drag-only", **{"particles.realizations": 2, "protocol.strain": 0.05,
                                "protocol.record_profiles_at": [0.0, 0.05]})  # fmt: skip
    run = granflow.run(sc, tmp_path / "r.zarr", progress=False)
    assert run.snapshot_strains == []
    with pytest.raises(StoreError, match="2 realisations"):
        run.snapshot(0.05)
    pos = [m.snapshot(0.05)["position"] for m in run.members]
    assert [m.snapshot(0.05)["member"] for m in run.members] == [0, 1]
    assert not np.array_equal(pos[0], pos[1])


def test_a_continuum_run_has_no_snapshots(tmp_path):
    run = granflow.run(granflow.load_scene("dilation", ["protocol.strain=0.01",
                                                        "engine.cells=20"]),
                       tmp_path / "c.zarr", progress=False)  # fmt: skip
    assert run.snapshot_strains == []
    with pytest.raises(StoreError, match="no particle snapshots"):
        run.snapshot(0.0)
