"""Stores that fit xarray (issue 13): strain as the coordinate, consolidated metadata that stays
right while a run is written, units pint parses, Run.to_xarray / to_dataframe / the notebook
repr, the pre-shear group, and stores written before the change."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import zarr

from granflow.hooks import RunInfo
from granflow.runs.run import run
from granflow.runs.store import StoreWriter, open_run, write_member_mean

xr = pytest.importorskip("xarray")
pint = pytest.importorskip("pint")

DATA = Path(__file__).parent / "data"


class PreshearFake:
    """The fake solver with a pre-shear (records at strains -1 .. 0 before the step) and a
    series in an engine unit (``dt`` in ``1/shear_rate``), as the particle engine has."""

    def __init__(self, fakes):
        self.base = fakes.FakeSolver()

    def info(self, scene) -> RunInfo:
        i = self.base.info(scene)
        return RunInfo(
            solver=i.solver,
            scene=i.scene,
            profile_length=i.profile_length,
            extra_series=i.extra_series,
            profile_strains=i.profile_strains,
            extra_units={"dt": "1/shear_rate"},
            phases=(("pre-shear", 1.0, 1.0), ("run", scene.protocol.strain, 1.0)),
        )

    def preshear_rows(self, scene):
        return [{**self.base.state(scene, 0.0), "strain": s} for s in np.linspace(-1.0, 0.0, 11)]

    def write(self, scene, writer: StoreWriter, n: int | None = None, finish=True):
        writer.start(self.info(scene))
        for rec in self.preshear_rows(scene):
            writer.progress("pre-shear", rec["strain"] + 1.0, 1.0)
            writer.preshear(rec)
        strains = [0.0, 1e-3, 1e-2, 0.1, 1.0, 2.0][:n]
        for s in strains:
            writer.record(self.base.state(scene, s))
        writer.profile(self.base.profile(scene, strains[-1]))
        if finish:
            writer.finish("complete")
        return strains


@pytest.fixture
def stored(fake_scene, fakes, tmp_path):
    scene = fake_scene()
    out = tmp_path / "r.zarr"
    strains = PreshearFake(fakes).write(scene, StoreWriter(out))
    return scene, out, strains


def _all_arrays(path):
    g = zarr.open_group(str(path), mode="r", use_consolidated=False)
    return [(name, a) for name, a in g.members(max_depth=None) if isinstance(a, zarr.Array)]


def test_xarray_opens_every_group_without_a_warning_with_strain_as_the_coordinate(stored):
    _, out, strains = stored
    r = open_run(out)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(out, group="series")
        prof = xr.open_zarr(out, group="profiles")
        pre = xr.open_zarr(out, group="preshear")
        xr.open_zarr(out)
    assert ds["H_over_a"].dims == ("strain",)
    assert "strain" in ds.coords and ds.indexes["strain"].tolist() == strains
    np.testing.assert_array_equal(ds["J_ext"].values, r.series["J_ext"])
    assert prof["phi"].dims == ("strain", "cell") and "strain" in prof.coords
    assert pre.indexes["strain"].tolist() == pytest.approx(np.linspace(-1, 0, 11).tolist())


def test_every_stored_units_attribute_is_parsed_by_a_plain_pint_registry(stored):
    _, out, _ = stored
    ureg = pint.UnitRegistry()  # not granflow's: what pint-xarray's default reader uses
    arrays = _all_arrays(out)
    assert {n for n, _ in arrays} >= {"series/dt", "preshear/dt", "profiles/phi", "series/P_ext"}
    for name, a in arrays:
        if name.startswith(("series", "profiles", "preshear")):
            ureg.parse_units(a.attrs["units"])  # raises for "1/shear_rate" or "a" (a year!)
            assert a.attrs["long_name"]
    g = zarr.open_group(str(out), mode="r")
    assert g["series/dt"].attrs["units"] == "1"
    assert g["series/dt"].attrs["granflow_units"] == "1/shear_rate"
    assert ureg.parse_units(g["series/P_ext"].attrs["units"]) == ureg.parse_units("N/m")


def test_to_xarray_in_si_turns_engine_units_into_the_scene_s_seconds(stored):
    scene, out, _ = stored
    r = open_run(out)
    ds = r.to_xarray()
    np.testing.assert_array_equal(ds["dt"].values, r.series["dt"])
    si = r.to_xarray(si=True)
    gammadot = scene.protocol.shear_rate.to("1/s").magnitude
    np.testing.assert_allclose(si["dt"].values, r.series["dt"] / gammadot, rtol=1e-12)
    assert si["dt"].attrs["units"] == "s"
    np.testing.assert_array_equal(si["H_over_a"].values, r.series["H_over_a"])
    assert ds["profile_phi"].dims == ("profile_strain", "cell")
    assert json.loads(ds.attrs["scene"]) == r.scene
    assert ds.attrs["status"] == "complete"


def test_the_series_never_hold_pre_shear_strains_unless_asked(stored):
    _, out, strains = stored
    r = open_run(out)
    assert r.series["strain"].tolist() == strains
    assert r.preshear["strain"].min() == -1.0 and r.preshear["strain"].max() == 0.0
    assert r.attrs["n_preshear"] == 11
    ds = r.to_xarray(preshear=True)
    assert ds.sizes["strain"] == 11 + len(strains)
    assert ds["preshear"].values.sum() == 11
    assert (ds["strain"].values[ds["preshear"].values] <= 0).all()
    df = r.to_dataframe()
    assert df.index.name == "strain" and df.index.tolist() == strains
    assert df.attrs["units"]["dt"] == "1"


def test_the_notebook_repr_names_status_records_and_series(stored):
    _, out, _ = stored
    html = open_run(out)._repr_html_()
    assert "complete" in html and "records" in html and "H_over_a" in html
    assert "1/shear_rate" in html and "pre-shear records" in html


def test_consolidated_metadata_follows_a_live_run_at_every_flush_and_checkpoint(
    fake_scene, fakes, tmp_path
):
    scene = fake_scene()
    out = tmp_path / "live.zarr"
    writer = StoreWriter(out, flush_seconds=3600.0)
    solver = PreshearFake(fakes)
    solver.write(scene, writer, n=3, finish=False)  # (the profile flushed them)
    for n in (3, 4):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            ds = xr.open_zarr(out, group="series").load()
        assert ds.sizes["strain"] == n == open_run(out).attrs["n_records"]
        writer.record(solver.base.state(scene, 0.5 * n))
        writer.flush()
    # a group the writer adds (a checkpoint) is in the root's consolidated view at once
    writer.checkpoint({"x": np.arange(3.0)})
    g = zarr.open_group(str(out), mode="r")  # the consolidated view, as plain zarr opens it
    assert g.metadata.consolidated_metadata is not None
    ck = g["checkpoint"]
    np.testing.assert_array_equal(ck[ck.attrs["current"]]["x"][...], np.arange(3.0))
    assert g["series/strain"].shape == (5,)
    writer.finish("complete")
    g = zarr.open_group(str(out), mode="r")
    assert g.attrs["status"] == "complete" and g["series/strain"].shape == (5,)


def test_a_realisations_store_has_no_stale_root_view_while_members_write(
    fake_scene, fakes, tmp_path
):
    scene = fake_scene()
    out = tmp_path / "m.zarr"
    root = StoreWriter(out)
    root.start(fakes.FakeSolver().info(scene))
    members = [root.for_member(k) for k in range(2)]
    # no consolidated root while other writers add members/<k>/: readers use the nodes'
    assert "consolidated_metadata" not in json.loads((out / "zarr.json").read_text())
    for m in members:
        fakes.FakeSolver().run(scene, [m])
        m.finish("complete")
    root.finish("complete")
    g = zarr.open_group(str(out), mode="r")
    assert g.metadata.consolidated_metadata is not None
    assert sorted(g["members"].group_keys()) == ["0", "1"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(out, group="series")
    np.testing.assert_array_equal(ds["H_over_a"].values, open_run(out).series["H_over_a"])


def test_the_member_mean_is_the_ensemble_s_statistics_number_for_number(
    fake_scene, fakes, tmp_path
):
    from granflow.runs.statistics import member_statistics

    out = tmp_path / "m.zarr"
    root = StoreWriter(out)
    scene = fake_scene()
    root.start(fakes.FakeSolver().info(scene))
    for k in range(3):
        m = root.for_member(k)
        sc = fake_scene("fake", f"layer.height_over_a={20 + 5 * k}")
        fakes.FakeSolver().run(sc, [m])
        m.finish("complete")
    root.finish("complete")
    r = open_run(out)
    stats = member_statistics(r.members)
    for name, v in stats.series.items():
        np.testing.assert_array_equal(r.series[name], v)
    for name, v in stats.series_stderr.items():
        if name != "strain":
            np.testing.assert_array_equal(r.series_stderr[name], v)
    for name, v in stats.profiles.items():
        np.testing.assert_array_equal(r.profiles[name], v)
    assert write_member_mean(out) == 3


def test_a_store_written_before_issue_13_opens_with_the_same_series(tmp_path):
    """``data/pre13.zarr``: written by the fake solver with the granflow of commit 28c458d
    (dimensions ``record``/``profile``, no root consolidated metadata, no pre-shear)."""
    import shutil

    want = np.load(DATA / "pre13_expected.npz")
    src = tmp_path / "pre13.zarr"
    shutil.copytree(DATA / "pre13.zarr", src)
    r = open_run(src)
    assert r.status == "complete" and r.preshear == {}
    for key in want.files:
        group, name = key.split("/")
        np.testing.assert_array_equal(getattr(r, group)[name], want[key])
    ds = r.to_xarray()
    np.testing.assert_array_equal(ds["strain"].values, want["series/strain"])
    assert ds["H_over_a"].attrs["units"] == "dimensionless"
    # xarray reads it as it did (dimension "record", the fallback warning of no root view)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        old = xr.open_zarr(src, group="series")
    assert old["H_over_a"].dims == ("record",)


def test_resuming_a_store_written_before_issue_13_keeps_its_dimension_names(
    fake_scene, fakes, tmp_path
):
    import shutil

    src = tmp_path / "pre13.zarr"
    shutil.copytree(DATA / "pre13.zarr", src)
    g = zarr.open_group(str(src), mode="r+", use_consolidated=False)
    g.update_attributes({"status": "interrupted"})
    del g["series"]["dt"]  # a series this granflow writes and that store lacks
    scene = fake_scene("fake", "protocol.strain=2", "protocol.records_per_decade=4")
    fakes.FakeSolver.checkpoint_every = 20
    try:
        r = run(scene, src, resume=True, progress=False)
    finally:
        fakes.FakeSolver.checkpoint_every = None
    want = np.load(DATA / "pre13_expected.npz")
    np.testing.assert_array_equal(r.series["H_over_a"], want["series/H_over_a"])
    g = zarr.open_group(str(src), mode="r", use_consolidated=False)
    assert {tuple(g["series"][k].metadata.dimension_names) for k in g["series"].array_keys()} == {
        ("record",)
    }
