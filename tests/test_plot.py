"""Figures: the paper's series and profile panels from one or several run stores."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from granflow import load_scene
from granflow.plot import plot_runs
from granflow.runs.run import run
from granflow.runs.store import StoreWriter, open_run

sys.path.insert(0, str(Path(__file__).parent / "runs"))
import fake_solvers


@pytest.fixture
def stores(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    out = []
    for law in ("darcy-reynolds", "steady-state"):
        overrides = ["engine.solver=fake"] + (
            [f"closure.law={law}"] if law != "darcy-reynolds" else []
        )
        out.append(run(load_scene("dilation", overrides), tmp_path / f"{law}.zarr", progress=False))
    return out


def _series_axes(fig):
    return [ax for ax in fig.axes if ax.get_xscale() == "log" and "strain" in ax.get_xlabel()]


def test_figure_has_the_four_series_panels_on_a_log_strain_axis_and_two_profiles(stores):
    fig = plot_runs(stores)
    series = _series_axes(fig)
    assert [ax.get_ylabel() for ax in series] == [
        r"$P_\mathrm{p}(0)/P_\mathrm{ext}$",
        r"$H/a$",
        r"$\bar P_\mathrm{p}/P_\mathrm{ext}$",
        r"$\bar\tau/P_\mathrm{ext}$",
    ]
    profiles = [ax for ax in fig.axes if ax.get_ylabel() == r"$y/a$"]
    assert len(profiles) == 2


def test_series_are_drawn_only_at_positive_strain(stores):
    fig = plot_runs(stores)
    for ax in _series_axes(fig):
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), dtype=float)
            if x.size > 2:  # not a reference line
                assert x.min() > 0


def test_runs_are_labelled_by_solver_and_closure(stores):
    fig = plot_runs(stores)
    texts = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts}
    assert {"fake, darcy-reynolds", "fake, steady-state"} <= texts


def test_one_profile_line_per_recorded_strain_and_run(stores):
    fig = plot_runs(stores)
    ax_pp = next(ax for ax in fig.axes if "P_\\mathrm{p}(y)" in ax.get_xlabel())
    n = sum(r.profiles["strain"].size for r in stores)
    profile_lines = [ln for ln in ax_pp.get_lines() if len(ln.get_xdata()) > 2]  # no axvline
    assert len(profile_lines) == n


def test_figure_is_written_as_png(stores, tmp_path):
    out = tmp_path / "fig" / "cmp.png"
    plot_runs([s.path for s in stores], out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_realisations_store_is_drawn_with_its_standard_error_band(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    scene = load_scene("dilation", ["engine.solver=fake"])
    root = StoreWriter(tmp_path / "ens.zarr")
    root.start(fake_solvers.FakeSolver().info(scene))
    for k, f in enumerate((0.97, 1.0, 1.04)):

        class Noisy(fake_solvers.FakeSolver):
            def state(self, scene, s, f=f):
                rec = super().state(scene, s)
                rec["H_over_a"] *= f
                return rec

        w = StoreWriter(tmp_path / "ens.zarr", member=k)
        Noisy().run(scene, [w])
        w.finish("complete")
    root.finish("complete")
    r = open_run(tmp_path / "ens.zarr")
    fig = plot_runs(r)
    ax_H = next(ax for ax in _series_axes(fig) if ax.get_ylabel() == r"$H/a$")
    assert len(ax_H.collections) == 1  # the band
    assert r.label == "fake, darcy-reynolds (mean of 3)"


def test_a_run_without_profiles_still_plots(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    scene = load_scene("dilation", ["engine.solver=fake"])
    solver = fake_solvers.FakeSolver()
    w = StoreWriter(tmp_path / "r.zarr")
    w.start(solver.info(scene))
    for s in (0.0, 0.01, 0.1, 1.0):
        w.record(solver.state(scene, s))
    w.finish("interrupted")
    fig = plot_runs(tmp_path / "r.zarr")
    assert len(_series_axes(fig)) == 4


def test_runs_with_the_same_label_are_told_apart_by_their_store(stores, tmp_path, monkeypatch):
    again = run(
        load_scene("dilation", ["engine.solver=fake", "closure.gamma0=0.3"]),
        tmp_path / "slower.zarr",
        progress=False,
    )
    fig = plot_runs([stores[0], again])
    texts = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts}
    assert {"fake, darcy-reynolds [darcy-reynolds]", "fake, darcy-reynolds [slower]"} <= texts


def test_profiles_show_the_initial_and_final_steady_fractions(stores):
    scene = load_scene("dilation")
    fig = plot_runs(stores)
    ax_phi = next(ax for ax in fig.axes if ax.get_xlabel() == r"$\phi(y)$")
    xs = {
        round(float(ln.get_xdata()[0]), 12)
        for ln in ax_phi.get_lines()
        if ln.get_xdata()[0] == ln.get_xdata()[-1] and len(ln.get_xdata()) == 2
    }
    phi_i = float(scene.rheology.phi_ss(scene.protocol.J_initial))
    phi_f = float(scene.rheology.phi_ss(scene.protocol.J_final))
    assert {round(phi_i, 12), round(phi_f, 12)} <= xs


def test_nan_padded_profile_rows_are_drawn_without_the_padding(monkeypatch, tmp_path):
    import attrs

    fake_solvers.register(monkeypatch)
    scene = load_scene("dilation", ["engine.solver=fake"])
    solver = fake_solvers.FakeSolver()
    w = StoreWriter(tmp_path / "r.zarr")
    w.start(attrs.evolve(solver.info(scene), profile_length=solver.cells + 5))
    w.record(solver.state(scene, 0.01))
    w.profile(solver.profile(scene, 0.01))
    w.finish("complete")
    fig = plot_runs(tmp_path / "r.zarr")
    ax_pp = next(ax for ax in fig.axes if "P_\\mathrm{p}(y)" in ax.get_xlabel())
    (line,) = [ln for ln in ax_pp.get_lines() if len(ln.get_xdata()) > 2]
    assert len(line.get_ydata()) == solver.cells


# ----------------------------------------------------------------------------- issue 13


def _title(fig) -> str:
    return fig._suptitle.get_text()


def test_the_title_states_the_resolved_scene_not_its_stale_title(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    scene = load_scene(
        "compaction", ["engine.solver=fake", "layer.height_over_a=140", "protocol.J_final=2e-4"]
    )
    assert "H/a = 33" in scene.title and "1e-4" in scene.title  # the title as the file says
    fig = plot_runs(run(scene, tmp_path / "c.zarr", progress=False))
    title = _title(fig)
    assert "H_i/a = 140" in title and "33" not in title
    assert "1e-2 → 2e-4" in title and "compaction" in title


def _particle_store(path, scene, values):
    """A particle run's store written by hand (what the particle engine writes, without it)."""
    from granflow.hooks import RunInfo

    w = StoreWriter(path)
    w.start(RunInfo(solver="particles", scene=scene.to_dict(), profile_length=4))
    for s, v in zip((0.0, 0.01, 0.1, 1.0), values):
        w.record(
            {
                "strain": s,
                "J_ext": scene.protocol.schedule(s),
                "H_over_a": 36.0 + s,
                "phi_mean": 0.76,
                "Pp_bottom_over_Pext": v,
                "Pp_mean_over_Pext": v,
                "tau_mean_over_Pext": 0.4 * v,
            }
        )
    return w


def test_a_quick_particle_run_is_titled_with_the_particle_count_it_ran(tmp_path):
    from granflow.particles.solver import quick_scene

    scene = quick_scene(load_scene("particles-dilation"))
    assert "N = 600" in scene.title  # the title the scene file gives
    w = _particle_store(tmp_path / "p.zarr", scene, (40.0, 30.0, 20.0, 10.0))
    w.finish("complete")
    title = _title(plot_runs(tmp_path / "p.zarr"))
    assert f"N = {scene.particles.count}" in title and "600" not in title
    assert "dilation after a step J 1.6e-3 → 0.1" in title


def test_a_run_still_going_says_so_in_its_title_and_label(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    scene = load_scene("dilation", ["engine.solver=fake"])
    solver = fake_solvers.FakeSolver()
    w = StoreWriter(tmp_path / "live.zarr")
    w.start(solver.info(scene))
    for s in (0.0, 0.01, 0.1, 0.3):
        w.record(solver.state(scene, s))
    w.flush()
    try:
        fig = plot_runs(tmp_path / "live.zarr")
        assert "running at strain 0.3 of 50 so far" in _title(fig)
        texts = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts}
        assert "fake, darcy-reynolds (running at strain 0.3 of 50)" in texts
    finally:
        w.finish("complete")
    assert "running" not in _title(plot_runs(tmp_path / "live.zarr"))


def test_particle_and_continuum_runs_of_one_scene_get_the_same_axis_scales(monkeypatch, tmp_path):
    """The particle run's noisy pressures span less than a decade; the scales come from the
    scene's step (J 1.6e-3 -> 0.1), so both figures have log pressure axes."""
    fake_solvers.register(monkeypatch)
    cont = run(load_scene("dilation", ["engine.solver=fake"]), tmp_path / "c.zarr", progress=False)
    part = _particle_store(
        tmp_path / "p.zarr", load_scene("particles-dilation"), (30.0, 28.0, 25.0, 20.0)
    )
    part.finish("complete")

    def scales(fig):
        return [(ax.get_ylabel(), ax.get_yscale()) for ax in _series_axes(fig)]

    assert scales(plot_runs(cont)) == scales(plot_runs(tmp_path / "p.zarr"))
    assert dict(scales(plot_runs(cont)))[r"$P_\mathrm{p}(0)/P_\mathrm{ext}$"] == "log"


def test_a_small_step_is_drawn_on_linear_pressure_axes(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    scene = load_scene("dilation", ["engine.solver=fake", "protocol.J_final=2e-3"])
    fig = plot_runs(run(scene, tmp_path / "s.zarr", progress=False))
    assert {ax.get_yscale() for ax in _series_axes(fig)} == {"linear"}


def test_values_a_log_axis_cannot_show_are_counted_on_the_panel(tmp_path):
    w = _particle_store(tmp_path / "p.zarr", load_scene("particles-dilation"), (3, -0.2, 0, 2))
    w.finish("complete")
    fig = plot_runs(tmp_path / "p.zarr")
    ax = next(a for a in _series_axes(fig) if a.get_ylabel().startswith(r"$P_\mathrm{p}(0)"))
    assert any("2 values <= 0 not shown" in t.get_text() for t in ax.texts)


def test_J_ext_is_drawn_on_a_right_axis_only_when_it_changes_after_the_step(monkeypatch, tmp_path):
    fake_solvers.register(monkeypatch)
    step = run(load_scene("dilation", ["engine.solver=fake"]), tmp_path / "a.zarr", progress=False)
    schedule = load_scene(
        "dilation",
        [
            "engine.solver=fake",
            "protocol.J_initial=1e-3",
            'protocol.schedule=[{strain=0, J=0.1}, {strain=5, J=0.01, kind="ramp"}]',
        ],
    )
    sched = run(schedule, tmp_path / "b.zarr", progress=False)

    def J_axes(fig):
        return [ax for ax in fig.axes if "J_\\mathrm{ext}" in ax.get_ylabel()]

    assert J_axes(plot_runs(step)) == []
    (ax,) = J_axes(plot_runs(sched))
    (line,) = ax.get_lines()
    assert max(line.get_ydata()) == pytest.approx(0.1, rel=1e-3) and min(line.get_ydata()) < 0.02
    assert "schedule J 1e-3 → 0.1 → 1e-2" in _title(plot_runs(sched))
