"""``granflow info RUN.zarr`` (also while the run goes) and ``granflow show RUN.zarr``."""

from __future__ import annotations

import numpy as np

from granflow import cli, load_scene
from granflow.runs.run import run
from granflow.runs.store import StoreWriter


def test_info_prints_status_progress_records_and_timings_of_a_finished_run(
    fake_scene, tmp_path, capsys
):
    out = tmp_path / "r.zarr"
    r = run(fake_scene(), out, progress=False)
    assert cli.main(["info", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    n = r.series["strain"].size
    assert "complete" in text and f"records {n} (strain 0 .. 50)" in text
    assert "progress strain 50 of 50 (100 %)" in text
    assert "timings" in text and "solver" in text


def test_info_reads_a_store_while_its_writer_is_in_the_middle_of_a_phase(
    fake_scene, fakes, tmp_path, capsys
):
    scene = fake_scene()
    solver = fakes.FakeSolver()
    out = tmp_path / "r.zarr"
    writer = StoreWriter(out, flush_seconds=3600.0)
    writer.start(solver.info(scene))
    writer.progress("pre-shear", 0.5, 2.0)  # a new phase: written at once
    assert cli.main(["info", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "running" in text and "pre-shear (25 %)" in text and "records 0" in text
    for s in (0.0, 0.1, 5.0):
        writer.record(solver.state(scene, s))
    writer.flush()
    assert cli.main(["info", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "records 3 (strain 0 .. 5)" in text and "strain 5 of 50 (10 %)" in text
    assert "running for" in text and "writer" in text
    writer.finish("interrupted", "stopped by the test")
    assert cli.main(["info", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "interrupted" in text and "stopped by the test" in text


def test_show_prints_the_stored_scene_which_loads_again_as_that_scene(fake_scene, tmp_path, capsys):
    scene = fake_scene("fake", "protocol.J_final=0.05")
    out = tmp_path / "r.zarr"
    r = run(scene, out, progress=False)
    assert cli.main(["show", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"# the scene of run store {out}")
    toml = tmp_path / "again.toml"
    toml.write_text(text)
    assert load_scene(toml) == load_scene(r.scene)
    assert load_scene(toml).protocol.J_final == 0.05
    assert cli.main(["show", str(out), "--set", "protocol.J_final=0.02"]) == 0
    again = tmp_path / "set.toml"
    again.write_text(capsys.readouterr().out)
    assert np.isclose(load_scene(again).protocol.J_final, 0.02)
