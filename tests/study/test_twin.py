"""The continuum twin of a run: its scene, and what a particle run gives it (H_i, kappa)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from study_helpers import fake_state, particle_scene_dict

import granflow
from granflow.runs.store import Run
from granflow.study.twin import continuum_scene, twin_inputs


def _series(n=12, H=11.0, J=0.1):
    strain = np.concatenate([[0.0], np.logspace(-2, np.log10(2.0), n - 1)])
    return {
        "strain": strain,
        "J_ext": np.full(n, J),
        "H_over_a": H + 0.1 * strain,
        "phi_mean": np.full(n, 0.7),
        "Pp_bottom_over_Pext": np.ones(n),
        "Pp_mean_over_Pext": np.ones(n),
        "tau_mean_over_Pext": np.full(n, 0.5),
    }


def test_a_continuum_runs_twin_is_its_own_scene_with_the_closure_replaced(step_run):
    run = step_run("dilation", 0.3)
    twin = continuum_scene(run, closure={"law": "darcy-reynolds", "gamma0": 0.7})
    own = granflow.load_scene(run.scene)
    assert twin.closure.gamma0 == 0.7
    assert twin.layer == own.layer
    assert twin.protocol.record_strains() == own.protocol.record_strains()
    assert twin.walls.top == own.walls.top
    assert twin_inputs(run).source == "scene"


def test_a_particle_runs_twin_takes_H_i_and_kappa_from_its_kept_state(particle_store):
    scene = particle_scene_dict()
    top = np.array([0.833, 1.167] * 6)
    path = particle_store(
        "p.zarr", _series(H=11.0), scene=scene, state=fake_state(12.5, width=20.0, top=top)
    )
    inputs = twin_inputs(path)
    assert inputs.source == "states/0"
    assert inputs.H_i == 12.5  # the state's, not the series' 11 at strain 0
    # the particle engine's "auto": 6 pi sum(a_top) / l_x of the run's own wall disks
    assert inputs.kappa == pytest.approx(6 * math.pi * top.sum() / 20.0, rel=1e-12)
    radii = fake_state(12.5, top=top)["radii"]
    area = math.pi * (np.sum(radii[:40] ** 2) + 0.5 * np.sum(radii[40:] ** 2))
    assert inputs.phi_particle == pytest.approx(area / (20.0 * 12.5), rel=1e-12)
    twin = continuum_scene(path)
    assert twin.engine.solver == "continuum"
    assert twin.layer.height_over_a == 12.5
    assert twin.walls.top.kappa == pytest.approx(inputs.kappa, rel=1e-12)
    assert twin.protocol.J_final == pytest.approx(0.1)
    # the continuum starts at phi_SS(J_i) of the rheology, not at the particles' fraction
    assert twin.phi_initial == pytest.approx(twin.rheology.phi_ss(1.6e-3))


def test_a_realisations_store_averages_its_members_kept_states(particle_store):
    scene = particle_scene_dict()
    members = [(_series(H=11.0), [], fake_state(12.0)), (_series(H=11.4), [], fake_state(13.0))]
    path = particle_store("m.zarr", scene=scene, members=members)
    inputs = twin_inputs(path)
    assert inputs.H_i == pytest.approx(12.5)
    assert inputs.members == 2
    assert inputs.source == "states/0 of 2 of 2 members"


def test_a_particle_store_without_kept_states_falls_back_to_H_at_strain_0(particle_store):
    scene = particle_scene_dict()
    path = particle_store("n.zarr", _series(H=11.25), scene=scene)
    inputs = twin_inputs(path)
    assert inputs.H_i == 11.25
    assert "no kept state" in inputs.source
    # kappa of the wall the engine builds for this box: 6 pi sum(a_top) / l_x
    loaded = granflow.load_scene(scene)
    radii = loaded.suspension.radii
    _, r = loaded.walls.top.frozen_disks(20.0, radii, np.random.default_rng(5))
    assert inputs.kappa == pytest.approx(6 * math.pi * r.sum() / 20.0, rel=1e-12)
    # in memory (no path): the same fallback
    mem = Run({"schema": "granflow-run/1", "solver": "particles", "scene": scene}, _series(H=9.5))
    assert twin_inputs(mem).H_i == 9.5
