"""``granflow export`` (GSD, extended XYZ) and ``granflow plot --particles / --movie``."""

from __future__ import annotations

import re

import numpy as np
import pytest

import granflow
from granflow.cli import main
from granflow.errors import GranflowError
from granflow.export import TYPES, export_run

TINY = {
    "particles.count": 80,
    "particles.width_over_a": 14.0,
    "particles.preshear_strain": 0.2,
    "protocol.J_initial": 1e-2,
    "protocol.J_final": 0.1,
    "protocol.strain": 0.05,
    "protocol.record_profiles_at": [0.0, 0.01, 0.05],
    "protocol.first_record": 1e-3,
    "protocol.records_per_decade": 5,
}


def _run(out, lubrication, **over):
    sc = granflow.load_scene("particles-dilation", {**TINY, "particles.lubrication": lubrication,
                                                    **over})  # fmt: skip
    return granflow.run(sc, out, progress=False)


@pytest.fixture(scope="module")
def lubricated(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("exp") / "lub.zarr", True)


@pytest.fixture(scope="module")
def drag_only(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("exp") / "drag.zarr", False)


def parse_extxyz(text: str) -> list[dict]:
    """Frames of an extended XYZ file: header keys and the columns of ``Properties``."""
    lines = text.splitlines()
    frames, i = [], 0
    while i < len(lines):
        n = int(lines[i])
        keys = {k: v.strip('"') for k, v in re.findall(r'(\w+)=("[^"]*"|\S+)', lines[i + 1])}
        rows = [line.split() for line in lines[i + 2 : i + 2 + n]]
        assert len(rows) == n
        spec = keys["Properties"].split(":")
        cols, c = {}, 0
        for name, kind, count in zip(spec[::3], spec[1::3], spec[2::3]):
            m = int(count)
            block = [r[c : c + m] for r in rows]
            conv = {"R": float, "I": int, "S": str}[kind]
            values = np.array([[conv(x) for x in b] for b in block])
            cols[name] = values[:, 0] if m == 1 else values
            c += m
        assert all(len(r) == c for r in rows)  # no column left over
        frames.append({"keys": keys, "cols": cols})
        i += 2 + n
    return frames


def test_gsd_round_trip_gives_a_frame_per_snapshot_with_types_box_and_forces(lubricated, tmp_path):
    import gsd.hoomd

    out = export_run(lubricated.path, "gsd", tmp_path / "t.gsd")
    strains = lubricated.snapshot_strains
    with gsd.hoomd.open(str(out), "r") as traj:
        assert len(traj) == len(strains)
        for frame, s in zip(traj, strains):
            snap = lubricated.snapshot(s)
            n = snap["radius"].size
            assert frame.configuration.dimensions == 2
            box = frame.configuration.box
            assert box[0] == pytest.approx(snap["width_over_a"]) and box[2] == 0.0
            assert list(frame.particles.types) == list(TYPES)
            assert frame.particles.N == n
            want_type = np.array([0, 1, 2, 2])[snap["species"]]
            assert np.array_equal(frame.particles.typeid, want_type)
            ox, oy = frame.log["granflow/origin"]
            back = frame.particles.position[:, :2].astype(float) + np.array([ox, oy])
            assert np.allclose(back, snap["position"], rtol=0, atol=1e-4)
            assert np.all(np.abs(frame.particles.position[:, 1]) < box[1] / 2)  # nothing wraps
            assert np.allclose(frame.particles.diameter, 2 * snap["radius"], rtol=1e-6)
            assert np.allclose(frame.particles.velocity[:, :2], snap["velocity"], rtol=1e-6,
                               atol=1e-5)  # fmt: skip
            f_lub = frame.log["particles/lubrication_force"]
            assert np.allclose(f_lub[:, :2], snap["lubrication_force"], rtol=1e-6, atol=1e-4)
            assert float(frame.log["granflow/strain"][0]) == s
            wall = frame.log["particles/wall"]
            assert np.array_equal(wall, np.array([0, 0, 1, 2])[snap["species"]])


def test_extxyz_carries_lattice_properties_and_every_disk_ovito_reads(lubricated, tmp_path):
    out = export_run(lubricated.path, "extxyz", tmp_path / "t.xyz")
    frames = parse_extxyz(out.read_text())
    assert len(frames) == len(lubricated.snapshot_strains)
    for fr, s in zip(frames, lubricated.snapshot_strains):
        snap = lubricated.snapshot(s)
        lat = np.array(fr["keys"]["Lattice"].split(), float).reshape(3, 3)
        assert lat[0, 0] == pytest.approx(snap["width_over_a"]) and lat[1, 1] > snap["H_over_a"]
        assert fr["keys"]["pbc"] == "T F F" and float(fr["keys"]["Time"]) == s
        origin_y = float(fr["keys"]["Origin"].split()[1])
        y = snap["position"][:, 1]
        assert origin_y <= (y - snap["radius"]).min() and (y + snap["radius"]).max() <= (
            origin_y + lat[1, 1] + 1e-9
        )
        c = fr["cols"]
        assert np.allclose(c["pos"][:, :2], snap["position"], rtol=1e-11)
        assert np.allclose(c["radius"], snap["radius"], rtol=1e-11)
        assert np.allclose(c["velo"][:, :2], snap["velocity"], rtol=1e-10, atol=1e-12)
        assert np.allclose(c["omega"][:, 2], snap["angular_velocity"], rtol=1e-10, atol=1e-12)
        assert np.allclose(c["lubrication_force"][:, :2], snap["lubrication_force"], rtol=1e-10,
                           atol=1e-9)  # fmt: skip
        assert list(c["species"]) == [TYPES[t] for t in np.array([0, 1, 2, 2])[snap["species"]]]
        assert np.array_equal(c["id"], np.arange(snap["radius"].size))


def test_one_strain_gives_one_frame_and_a_drag_only_run_no_lubrication_column(drag_only, tmp_path):
    out = export_run(drag_only.path, "extxyz", tmp_path / "one.xyz", strain=0.01)
    (frame,) = parse_extxyz(out.read_text())
    assert float(frame["keys"]["strain"]) == 0.01
    assert "lubrication_force" not in frame["cols"] and "contact_force" in frame["cols"]


def test_the_cli_writes_beside_the_store_by_default(drag_only, tmp_path, capsys):
    import shutil

    store = tmp_path / "d.zarr"
    shutil.copytree(drag_only.path, store)
    assert main(["export", str(store), "--format", "gsd"]) == 0
    assert (tmp_path / "d.gsd").stat().st_size > 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--format", "pdb"], "--format 'pdb': expected one of gsd, extxyz"),
        (["--format", "gsd", "--strain", "0.3"],
         r"no particle snapshot at strain 0.3; it has snapshots at 0, 0.01, 0.05"),
        (["--format", "extxyz", "--member", "1"], "is a single run"),
    ],
)  # fmt: skip
def test_bad_export_requests_get_one_line_and_exit_2(drag_only, tmp_path, capsys, argv, message):
    code = main(["export", str(drag_only.path), "-o", str(tmp_path / "x"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_a_continuum_store_cannot_be_exported(tmp_path):
    sc = granflow.load_scene("dilation", ["protocol.strain=0.01", "engine.cells=20"])
    run = granflow.run(sc, tmp_path / "c.zarr", progress=False)
    with pytest.raises(GranflowError, match="only particle runs keep particle snapshots"):
        export_run(run.path, "extxyz")


def test_a_realisations_store_exports_the_member_asked_for(tmp_path):
    run = _run(tmp_path / "r.zarr", False, **{"particles.realizations": 2,
                                               "protocol.strain": 0.01,
                                               "protocol.record_profiles_at": [0.01]})  # fmt: skip
    frames = [parse_extxyz(export_run(run.path, "extxyz", tmp_path / f"{k}.xyz",
                                      member=k).read_text()) for k in (0, 1)]  # fmt: skip
    assert len(frames[0]) == len(frames[1]) == 1
    assert not np.array_equal(frames[0][0]["cols"]["pos"], frames[1][0]["cols"]["pos"])
    with pytest.raises(GranflowError, match="holds the realisations 0, 1"):
        export_run(run.path, "extxyz", tmp_path / "x.xyz", member=2)


# ----------------------------------------------------------------------------- pictures


@pytest.mark.parametrize("color", ["speed", "pressure", "contact", "lubrication", "species"])
def test_plot_particles_draws_a_snapshot_coloured_by_each_quantity(lubricated, tmp_path, color):
    out = tmp_path / f"{color}.png"
    code = main(["plot", str(lubricated.path), "--particles", "0.01", "--color-by", color,
                 "-o", str(out)])  # fmt: skip
    assert code == 0 and out.read_bytes()[:4] == b"\x89PNG"


def test_the_disks_are_drawn_to_scale_with_their_periodic_images(lubricated):
    from matplotlib.collections import EllipseCollection
    from matplotlib.figure import Figure

    from granflow.plot_particles import draw_snapshot

    snap = lubricated.snapshot(0.01)
    ax = Figure().add_subplot()
    draw_snapshot(ax, snap, "pressure")
    colls = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    walls, mobile = colls
    x, r, lx = snap["position"][:, 0], snap["radius"], snap["width_over_a"]
    crossing = np.sum((x - r < 0) | (x + r > lx))
    n_wall = snap["n_bottom"] + snap["n_top"]
    assert len(walls.get_offsets()) + len(mobile.get_offsets()) == r.size + crossing
    assert len(walls.get_offsets()) >= n_wall
    assert ax.get_xlim() == (0.0, lx)
    # the colour values are the disks' pressures (mobile disks, images included)
    vals = np.asarray(mobile.get_array())
    assert set(np.round(vals, 12)) <= set(np.round(snap["pressure_over_Pext"], 12))


def test_a_gif_movie_has_a_frame_per_snapshot(lubricated, tmp_path):
    from PIL import Image

    out = tmp_path / "m.gif"
    assert main(["plot", str(lubricated.path), "--movie", str(out), "--color-by", "speed"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == len(lubricated.snapshot_strains)


def test_an_mp4_without_ffmpeg_says_so_and_offers_a_gif(lubricated, tmp_path, capsys,
                                                         monkeypatch):  # fmt: skip
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    out = tmp_path / "m.mp4"
    assert main(["plot", str(lubricated.path), "--movie", str(out)]) == 2
    err = capsys.readouterr().err
    assert "needs ffmpeg, which is not installed" in err and ".gif" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--particles", "0.01", "--color-by", "lubrication"], "no lubrication forces"),
        (["--particles", "0.01", "--color-by", "heat"], "--color-by 'heat': expected one of"),
        (["--particles", "0.02"], "no particle snapshot at strain 0.02"),
        (["--movie", "m.avi.txt"], "expected a .gif"),
    ],
)  # fmt: skip
def test_bad_particle_plots_get_one_line(drag_only, tmp_path, capsys, argv, message):
    code = main(["plot", str(drag_only.path), "-o", str(tmp_path / "f.png"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err
