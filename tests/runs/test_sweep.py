import pytest

from granflow.runs.sweep import product, sweep

TINY = ["engine.cells=16", "protocol.strain=0.5", "protocol.record_profiles_at=[0, 0.5]"]


def test_product_is_the_cartesian_product_of_the_axes():
    pts = product({"a.x": [1, 2], "b.y": ["u", "v", "w"]})
    assert len(pts) == 6 and {"a.x": 2, "b.y": "w"} in pts


@pytest.fixture(scope="module")
def base():
    from granflow.scene import load_scene

    return load_scene("dilation", TINY)


def test_a_sweep_runs_every_point_and_reports_a_bad_one_without_stopping(base):
    pts = [{"layer.height_over_a": 5}, {"layer.height_over_a": -1}, {"layer.height_over_a": 10}]
    res = sweep(base, pts, workers=1, progress=False)
    assert [p.ok for p in res] == [True, False, True]
    assert "layer.height_over_a" in res[1].error
    # a thicker layer keeps more of the steady-state response at the bottom (larger H/ell)
    p5 = res[0].run.at_strain("Pp_bottom_over_Pext", 0.0)
    p10 = res[2].run.at_strain("Pp_bottom_over_Pext", 0.0)
    assert 1.0 < p5 < p10


def test_parallel_sweep_gives_the_same_numbers_as_a_serial_one(base, tmp_path):
    pts = product({"layer.height_over_a": [5, 10]})
    serial = sweep(base, pts, workers=1, progress=False)
    parallel = sweep(base, pts, tmp_path / "sweep.zarr", workers=2, progress=False)
    for a, b in zip(serial, parallel):
        assert a.run.series["H_over_a"].tolist() == b.run.series["H_over_a"].tolist()
    # one store for the sweep: a group per point, each with its member
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.zarr"]
    points = (tmp_path / "sweep.zarr" / "points").iterdir()
    assert sorted(p.name for p in points if p.is_dir()) == ["0", "1"]
