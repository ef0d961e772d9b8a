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
