"""The hindered-settling drag plugin: its law, its discovery, and both engines using it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import granflow
from granflow import registry
from granflow.hooks import MemoryHook
from granflow.testing import check_drag
from granflow_hindered_drag import HinderedDrag


def test_the_plugin_honours_granflows_drag_contract():
    check_drag(HinderedDrag(R0=6.0, n=3.0))
    check_drag(HinderedDrag(R0="auto", n=4.65))


def test_the_plugin_is_discovered_through_its_entry_point():
    entry = registry.available("drag")["hindered"]
    assert entry.distribution == "granflow-hindered-drag"
    assert registry.get("drag", "hindered") is HinderedDrag


def test_resistance_is_richardson_zaki_and_dilute_limit_is_R0():
    law = HinderedDrag(R0=6.0, n=3.0)
    assert law.resistance(0.0) == pytest.approx(6.0)
    assert law.resistance(0.5) == pytest.approx(6.0 * 8.0)
    assert law.dresistance_dphi(0.5) == pytest.approx(3 * 6.0 * 16.0)


def test_particle_drag_is_stokes_times_the_hindrance_of_the_local_area_fraction():
    law = HinderedDrag(R0=6.0, n=2.0, phi_clip=0.9)
    radii = np.array([0.8, 1.2, 1.0])
    trans, rot = law.particle_coefficients(radii, np.array([0.0, 0.5, 0.99]))
    f = np.array([1.0, 4.0, 100.0])  # 0.99 is clipped at 0.9
    assert trans == pytest.approx(6 * math.pi * radii * f)
    assert rot == pytest.approx(8 * math.pi * radii**3 * f)


def test_scene_selects_the_plugin_and_refuses_a_bad_exponent():
    sc = granflow.load_scene("dilation", ["drag.law=hindered", "drag.n=2", "drag.R0=auto"])
    assert isinstance(sc.drag, HinderedDrag) and sc.drag.R0 == pytest.approx(6.17, abs=0.01)
    with pytest.raises(granflow.SceneError, match=r"drag\.n"):
        granflow.load_scene("dilation", ["drag.law=hindered", "drag.n=-1"])


def _continuum_H(drag):
    from granflow.continuum.solver import ContinuumSolver

    sc = granflow.load_scene(
        "dilation",
        [*drag, "protocol.strain=1", "protocol.record_profiles_at=[0, 1]", "engine.cells=60"],
    )
    hook = MemoryHook()
    ContinuumSolver().run(sc, [hook])
    return hook.series["H_over_a"]


def test_continuum_dilation_is_slower_through_a_hindered_drag():
    """A larger resistance slows the pore-pressure relaxation: less dilation at strain 1."""
    H_stokes = _continuum_H(["drag.law=stokes"])
    H_hind = _continuum_H(["drag.law=hindered", "drag.n=2"])
    assert H_hind[0] == pytest.approx(H_stokes[0])
    assert H_stokes[-1] - H_stokes[0] > 1.5 * (H_hind[-1] - H_hind[0]) > 0


def _particle_run(drag):
    from granflow.particles.solver import ParticleSolver, Simulation

    over = {
        "particles.count": 80,
        "particles.width_over_a": 14.0,
        "particles.preshear_strain": 0.5,
        "protocol.J_initial": 1e-2,
        "protocol.J_final": 0.1,
        "protocol.strain": 0.5,
        "protocol.record_profiles_at": [0.0],
        **drag,
    }
    sc = granflow.load_scene("particles-dilation", over)
    hook = MemoryHook()
    ParticleSolver().run(sc, [hook])
    return sc, hook.series["H_over_a"], Simulation


def test_particle_engine_gives_each_disk_the_drag_of_its_local_area_fraction():
    sc, _, Simulation = _particle_run({"drag.law": "hindered", "drag.n": 2.0})
    sim = Simulation(sc)
    sim.compress()
    r = sim.radii[: sim.layout.n_mobile]
    f = sim.c_t / (6 * math.pi * r)
    assert np.all(f >= 1.0) and f.max() > 1.5 * f.min()
    assert np.median(f) == pytest.approx((1 - 0.75) ** -2, rel=0.5)


def test_particle_layer_sheared_through_a_hindered_drag_is_looser():
    """On the particle side the drag both drives the shear and resists the dilation: a
    (1 - phi)^-2 hindrance raises the effective viscous number, so the pre-sheared layer at
    the same J_ext is looser (taller) than with plain Stokes drag."""
    _, H_stokes, _ = _particle_run({})
    _, H_hind, _ = _particle_run({"drag.law": "hindered", "drag.n": 2.0})
    assert H_hind[0] > 1.02 * H_stokes[0]


def test_the_kernel_gives_the_python_resistance():
    from granflow.laws.kernels import check_kernel

    check_kernel(HinderedDrag(R0=6.0, n=3.0))
    check_kernel(HinderedDrag(R0="auto", n=4.65).resolve(1.4))
