"""The zarr run store: schema, round trip, P_ext, checkpoints, realisations, open_run errors."""

from __future__ import annotations

import json

import attrs
import numpy as np
import pytest
import zarr

from granflow.errors import GranflowError
from granflow.hooks import SERIES, MemoryHook
from granflow.runs.run import run
from granflow.runs.store import (
    SCHEMA,
    StoreWriter,
    open_run,
    read_checkpoint,
    write_member_mean,
)
from granflow.units import external_pressure


def test_store_holds_every_record_and_profile_the_solver_emitted(fake_scene, tmp_path):
    scene = fake_scene()
    memory = MemoryHook()
    r = run(scene, tmp_path / "r.zarr", hooks=[memory], progress=False)
    assert r.status == "complete"
    for name, values in memory.series.items():
        np.testing.assert_array_equal(r.series[name], values)
    assert [p.strain for p in memory.profiles] == r.profiles["strain"].tolist()
    for k, p in enumerate(memory.profiles):
        np.testing.assert_array_equal(r.profiles["phi"][k], p.phi)
        np.testing.assert_array_equal(r.profiles["Pp_over_Pext"][k], p.Pp_over_Pext)


def test_store_attrs_carry_schema_resolved_scene_and_solver_time(fake_scene, tmp_path):
    scene = fake_scene()
    r = run(scene, tmp_path / "r.zarr", progress=False)
    assert r.attrs["schema"] == SCHEMA
    assert r.solver == "fake"
    assert r.scene == json.loads(json.dumps(scene.to_dict()))
    assert r.attrs["started"] and r.attrs["finished"]
    assert 0 <= r.attrs["solver_seconds"] <= r.attrs["run_seconds"]
    # the stored scene is loadable again and gives the same scene
    from granflow import load_scene

    assert load_scene(r.scene) == scene


def test_every_array_has_dimension_names_and_units_for_readers_without_granflow(
    fake_scene, tmp_path
):
    run(fake_scene(), tmp_path / "r.zarr", progress=False)
    g = zarr.open_group(str(tmp_path / "r.zarr"), mode="r")
    names = set(g["series"].array_keys())
    assert set(SERIES) | {"P_ext", "dt"} <= names
    for group in ("series", "profiles"):
        for name in g[group].array_keys():
            arr = g[group][name]
            assert arr.metadata.dimension_names is not None
            assert len(arr.metadata.dimension_names) == arr.ndim
            assert "units" in arr.attrs
    assert g["series/strain"].metadata.dimension_names == ("strain",)
    assert g["profiles/phi"].metadata.dimension_names == ("strain", "cell")
    assert g["series/P_ext"].attrs["units"] == "N/m"


def test_xarray_reads_the_store_with_named_dimensions(fake_scene, tmp_path):
    xr = pytest.importorskip("xarray")
    run(fake_scene(), tmp_path / "r.zarr", progress=False)
    ds = xr.open_zarr(tmp_path / "r.zarr", group="series", consolidated=False)
    assert ds["H_over_a"].dims == ("strain",)


def test_short_profile_rows_are_nan_padded(fake_scene, tmp_path, fakes):
    scene = fake_scene()
    writer = StoreWriter(tmp_path / "r.zarr")
    solver = fakes.FakeSolver()
    info = solver.info(scene)
    writer.start(attrs.evolve(info, profile_length=12))
    writer.profile(solver.profile(scene, 0.0))
    writer.finish("complete")
    prof = open_run(tmp_path / "r.zarr").profiles
    assert np.isfinite(prof["phi"][0, : solver.cells]).all()
    assert np.isnan(prof["phi"][0, solver.cells :]).all()


def test_P_ext_is_eta_gammadot_a_over_J_when_the_pressure_steps(fake_scene):
    scene = fake_scene()  # 1 mPa s, 50 um, 10 1/s: stress unit 5e-7 N/m
    P = external_pressure(scene.to_dict(), np.array([0.1, 1.6e-3]))
    np.testing.assert_allclose(P, [5e-7 / 0.1, 5e-7 / 1.6e-3], rtol=1e-12)


def test_P_ext_stays_at_its_initial_value_when_the_shear_rate_steps(fake_scene):
    scene = fake_scene("fake", "protocol.shear_rate_final=625 1/s")
    assert scene.protocol.step_by == "shear_rate"
    assert scene.protocol.J_final == pytest.approx(0.1)
    P = external_pressure(scene.to_dict(), np.array([0.1, 0.1]))
    np.testing.assert_allclose(P, 5e-7 / 1.6e-3, rtol=1e-12)


def test_P_ext_is_a_pressure_in_pascal_in_3d(fake_scene):
    scene = fake_scene().to_dict()
    scene["dimension"] = 3
    P = external_pressure(scene, np.array([0.1]))
    np.testing.assert_allclose(P, 1e-3 * 10 / 0.1, rtol=1e-12)


def test_existing_store_is_refused_unless_overwrite(fake_scene, tmp_path):
    out = tmp_path / "r.zarr"
    run(fake_scene(), out, progress=False)
    with pytest.raises(GranflowError, match="already exists"):
        run(fake_scene(), out, progress=False)
    r = run(fake_scene("fake", "protocol.J_final=0.05"), out, progress=False, overwrite=True)
    assert r.scene["protocol"]["J_final"] == 0.05
    assert r.scene["derived"]["schedule"][0]["J"] == 0.05


def test_overwrite_never_deletes_a_folder_that_is_not_a_store(fake_scene, tmp_path):
    folder = tmp_path / "precious"
    folder.mkdir()
    (folder / "thesis.tex").write_text("x")
    with pytest.raises(GranflowError, match="not a zarr store"):
        run(fake_scene(), folder, progress=False, overwrite=True)
    assert (folder / "thesis.tex").exists()


def test_open_run_of_a_missing_path_is_a_clear_error(tmp_path):
    with pytest.raises(GranflowError, match="does not exist"):
        open_run(tmp_path / "nothing.zarr")


def test_open_run_of_a_plain_folder_is_a_clear_error(tmp_path):
    with pytest.raises(GranflowError, match="not a granflow run store"):
        open_run(tmp_path)


def test_open_run_of_a_foreign_zarr_group_is_a_clear_error(tmp_path):
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w").attrs["x"] = 1
    with pytest.raises(GranflowError, match="not a granflow run"):
        open_run(tmp_path / "other.zarr")


def test_records_reach_the_disk_before_the_run_finishes(fake_scene, tmp_path, fakes):
    scene = fake_scene()
    solver = fakes.FakeSolver()
    writer = StoreWriter(tmp_path / "r.zarr", flush_seconds=0.0)
    writer.start(solver.info(scene))
    for s in (0.0, 0.01, 0.02):
        writer.record(solver.state(scene, s))
    on_disk = open_run(tmp_path / "r.zarr")
    assert on_disk.status == "running"
    np.testing.assert_array_equal(on_disk.series["strain"], [0.0, 0.01, 0.02])


def test_records_are_buffered_between_flushes(fake_scene, tmp_path, fakes):
    scene = fake_scene()
    solver = fakes.FakeSolver()
    writer = StoreWriter(tmp_path / "r.zarr", flush_seconds=3600.0)
    writer.start(solver.info(scene))
    for s in (0.0, 0.01):
        writer.record(solver.state(scene, s))
    assert open_run(tmp_path / "r.zarr").series["strain"].size == 0
    writer.profile(solver.profile(scene, 0.01))  # a profile flushes
    assert open_run(tmp_path / "r.zarr").series["strain"].size == 2


def test_a_tick_between_step_loop_calls_flushes_records_older_than_the_interval(
    fake_scene, tmp_path, fakes
):
    """A burst of records followed by a long stretch of steps: the engines' ticks between
    their step-loop calls flush what waited longer than ``flush_seconds``."""
    import time

    scene = fake_scene()
    solver = fakes.FakeSolver()
    writer = StoreWriter(tmp_path / "r.zarr", flush_seconds=0.5)
    writer.start(solver.info(scene))
    writer.record(solver.state(scene, 0.0))
    writer.tick()  # too early: nothing written yet
    early = open_run(tmp_path / "r.zarr").series["strain"].size
    time.sleep(0.6)
    writer.tick()
    assert early == 0
    assert open_run(tmp_path / "r.zarr").series["strain"].size == 1


def test_ctrl_c_during_a_store_write_takes_effect_when_the_write_is_done(
    fake_scene, tmp_path, fakes, monkeypatch
):
    # zarr writes in a background thread: a KeyboardInterrupt in the middle would abandon a
    # write that could still land after the final status
    import os
    import signal

    from granflow.runs import writer as store_writer

    scene = fake_scene()
    solver = fakes.FakeSolver()
    writer = StoreWriter(tmp_path / "r.zarr", flush_seconds=3600.0)
    writer.start(solver.info(scene))
    for s in (0.0, 0.01):
        writer.record(solver.state(scene, s))
    write_rows = store_writer._write_rows

    def interrupted(*args):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the arrays are being written
        write_rows(*args)

    monkeypatch.setattr(store_writer, "_write_rows", interrupted)
    # Ctrl-C as in a terminal, also when pytest was started with SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            writer.flush()
    finally:
        signal.signal(signal.SIGINT, previous)
        monkeypatch.setattr(store_writer, "_write_rows", write_rows)
    r = open_run(tmp_path / "r.zarr")  # before finish, which would write them again
    assert r.status == "running" and r.attrs["n_records"] == 2
    np.testing.assert_array_equal(r.series["strain"], [0.0, 0.01])


class _Killed(BaseException):
    """The writer process dying at this point of a commit (nothing catches it)."""


#: where a flush (two records and a profile) is killed: after its data, after half of its
#: arrays' new shapes, after all of them, after the series group's consolidated metadata,
#: after both groups' (before the root's committed counts)
KILL_POINTS = {"data": (0, 0), "half-shapes": (6, 0), "shapes": (None, 0),
               "series-group": (None, 1), "groups": (None, 2)}  # fmt: skip


@pytest.mark.filterwarnings("error:Failed to open Zarr store with consolidated metadata")
@pytest.mark.parametrize("point", KILL_POINTS)
def test_a_kill_in_the_middle_of_a_flush_leaves_whole_rows_for_every_reader(
    point, fake_scene, tmp_path, fakes, monkeypatch
):
    from granflow.runs import writer as store_writer

    scene = fake_scene()
    solver = fakes.FakeSolver()
    out = tmp_path / "r.zarr"
    writer = StoreWriter(out, flush_seconds=3600.0)
    writer.start(solver.info(scene))
    strains = [0.0, 0.01, 0.02, 0.03, 0.04]
    for s in strains[:3]:
        writer.record(solver.state(scene, s))
    writer.profile(solver.profile(scene, 0.02))
    # the next flush (two records and a profile) killed at `point`
    n_over, n_renames = KILL_POINTS[point]
    overwrite_all, rename_all = store_writer._overwrite_all, store_writer._rename_all

    def overwrite(items):
        overwrite_all(items[:n_over])
        if n_over is not None:
            raise _Killed

    def rename(files):
        rename_all(files[:n_renames])
        raise _Killed

    monkeypatch.setattr(store_writer, "_overwrite_all", overwrite)
    monkeypatch.setattr(store_writer, "_rename_all", rename)
    for s in strains[3:]:
        writer.record(solver.state(scene, s))
    with pytest.raises(_Killed):
        writer.profile(solver.profile(scene, 0.04))
    monkeypatch.undo()
    want = {name: [solver.state(scene, s)[name] for s in strains] for name in SERIES}
    # open_run: the records and profiles of the last whole flush
    r = open_run(out)
    assert {v.size for v in r.series.values()} == {3}
    for name in SERIES:
        np.testing.assert_array_equal(r.series[name], want[name][:3])
    assert r.profiles["strain"].tolist() == [0.02]
    # xarray (the root's consolidated metadata, renamed last): the committed records
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(out, group="series").load()
    assert ds.sizes["strain"] == 3
    for name in SERIES:
        np.testing.assert_array_equal(ds[name].values, want[name][: ds.sizes["strain"]])
    assert not np.isnan(xr.open_zarr(out, group="profiles")["phi"].values).any()
    # a reader of each array's own metadata: every row it sees whole
    g = zarr.open_group(str(out), mode="r", use_consolidated=False)
    for name in SERIES:
        v = g["series"][name][...]
        assert v.size in (3, 5)
        np.testing.assert_array_equal(v, want[name][: v.size])


# ----------------------------------------------------------------------------- checkpoints


def _writer_with_run(tmp_path, scene, solver):
    writer = StoreWriter(tmp_path / "r.zarr")
    writer.start(solver.info(scene))
    return writer


def test_checkpoint_round_trips_arrays_and_scalars_exactly(fake_scene, tmp_path, fakes):
    writer = _writer_with_run(tmp_path, fake_scene(), fakes.FakeSolver())
    rng = np.random.default_rng(1)
    state = {
        "x": rng.random((7, 2)),
        "ids": np.arange(5, dtype=np.int32),
        "t": np.float64(0.1) + 1e-17,
        "step": 41,
        "rng": {"state": 2**70, "inc": 3},
    }
    writer.checkpoint(state)
    back = open_run(tmp_path / "r.zarr").checkpoint()
    np.testing.assert_array_equal(back["x"], state["x"])
    assert back["ids"].dtype == np.int32
    assert back["t"] == state["t"] and back["step"] == 41 and back["rng"] == state["rng"]


def test_a_kill_while_writing_a_checkpoint_leaves_the_previous_one(fake_scene, tmp_path, fakes):
    writer = _writer_with_run(tmp_path, fake_scene(), fakes.FakeSolver())
    writer.checkpoint({"step": 1, "x": np.zeros(3)})
    writer.checkpoint({"step": 2, "x": np.ones(3)})
    # a third checkpoint killed half-way: its slot exists, arrays partly written, not complete
    g = zarr.open_group(str(tmp_path / "r.zarr"), mode="r+")
    ck = g["checkpoint"]
    spare = "b" if ck.attrs["current"] == "a" else "a"
    del ck[spare]
    half = ck.create_group(spare)
    half.create_array("x", shape=(3,), dtype="f8")
    assert read_checkpoint(g)["step"] == 2
    # even with the pointer pointing at the half-written slot, the complete one is used
    ck.attrs["current"] = spare
    assert read_checkpoint(zarr.open_group(str(tmp_path / "r.zarr"), mode="r"))["step"] == 2


def test_a_run_without_checkpoint_reports_none(fake_scene, tmp_path):
    assert run(fake_scene(), tmp_path / "r.zarr", progress=False).checkpoint() is None


# ----------------------------------------------------------------------------- realisations


def _member_run(tmp_path, scene, solver, k, scale):
    class Noisy(type(solver)):
        def state(self, scene, s):
            rec = super().state(scene, s)
            rec["H_over_a"] *= scale
            return rec

    w = StoreWriter(tmp_path / "ens.zarr", member=k)
    Noisy().run(scene, [w])
    w.finish("complete")


def test_member_mean_and_stderr_are_those_of_the_members(fake_scene, tmp_path, fakes):
    scene = fake_scene()
    root = StoreWriter(tmp_path / "ens.zarr")
    root.start(fakes.FakeSolver().info(scene))
    scales = (0.98, 1.0, 1.05)
    for k, f in enumerate(scales):
        _member_run(tmp_path, scene, fakes.FakeSolver(), k, f)
    root.finish("complete")
    r = open_run(tmp_path / "ens.zarr")
    assert len(r.members) == 3 and r.attrs["members"] == 3
    H = np.vstack([m.series["H_over_a"] for m in r.members])
    np.testing.assert_allclose(r.series["H_over_a"], H.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(
        r.series_stderr["H_over_a"], H.std(axis=0, ddof=1) / np.sqrt(3), rtol=1e-10
    )
    # identical members: the phi mean is theirs and its standard error 0
    np.testing.assert_allclose(r.series["phi_mean"], r.members[0].series["phi_mean"])
    np.testing.assert_allclose(r.series_stderr["phi_mean"], 0.0, atol=1e-15)
    assert r.profiles["strain"].tolist() == r.members[0].profiles["strain"].tolist()
    assert r.members[1].status == "complete" and r.members[1].solver == "fake"


def test_members_starting_at_once_all_find_the_members_group(
    fake_scene, tmp_path, fakes, monkeypatch
):
    # realisations in threads start together: another member creates members/ between this
    # writer's look for it and its own creation of it
    from zarr.core.group import AsyncGroup

    create = AsyncGroup.create_group
    raced = []

    async def create_after_another_writer(self, name, **kwargs):
        if name == "members" and not raced:
            raced.append(await create(self, name, **kwargs))
        return await create(self, name, **kwargs)

    monkeypatch.setattr(AsyncGroup, "create_group", create_after_another_writer)
    scene = fake_scene()
    root = StoreWriter(tmp_path / "ens.zarr")
    root.start(fakes.FakeSolver().info(scene))
    for k in range(2):
        _member_run(tmp_path, scene, fakes.FakeSolver(), k, 1.0)
    root.finish("complete")
    assert raced
    r = open_run(tmp_path / "ens.zarr")
    assert [m.status for m in r.members] == ["complete", "complete"]


def test_member_mean_uses_the_records_every_member_has(fake_scene, tmp_path, fakes):
    scene = fake_scene()
    _member_run(tmp_path, scene, fakes.FakeSolver(), 0, 1.0)

    class Short(fakes.FakeSolver):
        stop_after = 10
        stop_with = KeyboardInterrupt

    w = StoreWriter(tmp_path / "ens.zarr", member=1)
    with pytest.raises(KeyboardInterrupt):
        Short().run(scene, [w])
    w.finish("interrupted")
    assert write_member_mean(tmp_path / "ens.zarr") == 2
    r = open_run(tmp_path / "ens.zarr")
    assert r.series["strain"].size == 10
    assert r.attrs["member_statuses"] == ["complete", "interrupted"]


def test_a_particle_run_is_labelled_without_a_closure():
    from granflow.runs.store import Run

    scene = {"closure": {"law": "darcy-reynolds"}, "particles": {"count": 600}}
    assert Run({"solver": "particles", "scene": scene}).label == "particles"
    scene.pop("particles")
    assert Run({"solver": "continuum", "scene": scene}).label == "continuum, darcy-reynolds"


@pytest.mark.filterwarnings("ignore:Object at .* is not recognized")
def test_a_snapshot_or_kept_state_left_half_deleted_by_a_kill_is_written_again(tmp_path):
    """A resumed run writes its snapshots and kept states again at the same strains, deleting
    the old ones first; a kill in the middle of that deletion (file by file) leaves their
    arrays under a group without its ``zarr.json``: the next write replaces that remnant
    (it once failed on it with ``ContainsArrayError``)."""
    from granflow import states
    from granflow.runs import snapshots

    path = tmp_path / "g.zarr"
    g = zarr.open_group(str(path), mode="w", zarr_format=3)
    data = {"position": np.zeros((3, 2)), "radius": np.ones(3)}
    snapshots.write_snapshot(g, 0.5, data, {"J_ext": 0.1})
    states.write_state(g, 0.0, {"pos": np.zeros(3), "phase": 2})
    (path / "snapshots" / "0.5" / "zarr.json").unlink()
    (path / "states" / "0" / "zarr.json").unlink()
    g = zarr.open_group(str(path), mode="r+")
    assert snapshots.snapshot_strains(g) == []  # (the remnant is no snapshot)
    snapshots.write_snapshot(g, 0.5, {k: v + 1 for k, v in data.items()}, {"J_ext": 0.1})
    states.write_state(g, 0.0, {"pos": np.ones(3), "phase": 2})
    assert np.array_equal(snapshots.read_snapshot(g, 0.5)["position"], np.ones((3, 2)))
    assert np.array_equal(states.read_state(f"{path}:0")[0]["pos"], np.ones(3))


@pytest.mark.parametrize("name", ["", "/a", "..", "a/../b", "./a", "a//b"])
def test_remove_node_refuses_a_name_that_could_reach_beyond_its_node(tmp_path, name):
    from granflow import states

    g = zarr.open_group(str(tmp_path / "g.zarr"), mode="w", zarr_format=3)
    g.create_group("a").create_group("b")
    with pytest.raises(ValueError, match="node name below the group"):
        states.remove_node(g, name)
    assert "a" in g and "b" in g["a"]
    states.remove_node(g["a"], "b")  # a plain name: that node only
    states.remove_node(g, "ab")  # nothing there: a no-op
    assert "a" in g and "b" not in g["a"]
