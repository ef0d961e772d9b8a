"""The laws' compiled kernels: each matches its law's Python methods, a subclass that changes a
method falls back to Python, and the top wall's contract with the continuum engine."""

import attrs
import numpy as np
import pytest

import granflow
from granflow import registry
from granflow.errors import SceneError
from granflow.laws import kernels
from granflow.laws.closures import DarcyReynolds, SteadyState
from granflow.laws.drags import Stokes
from granflow.laws.rheology import PowerLaw
from granflow.laws.walls import FixedBottomWall, PressureTopWall, Wall


def _with_kernels(kind):
    return sorted(
        (name, cls)
        for name, cls in registry.loadable(kind).items()
        if kernels.kernel_of(cls(), kind) is not None
    )


@pytest.mark.parametrize(("name", "cls"), _with_kernels("rheology"))
def test_every_rheology_kernel_gives_the_python_steady_law(name, cls):
    kernels.check_kernel(cls())


@pytest.mark.parametrize(("name", "cls"), _with_kernels("closure"))
def test_every_closure_kernel_gives_the_python_residual_and_partials(name, cls):
    kernels.check_kernel(cls())


@pytest.mark.parametrize(("name", "cls"), _with_kernels("drag"))
def test_every_drag_kernel_gives_the_python_resistance(name, cls):
    kernels.check_kernel(cls().resolve(1.4))


def test_the_built_in_laws_have_kernels_with_named_parameters():
    assert DarcyReynolds(gamma0=0.3).kernel_parameters().gamma0 == 0.3
    assert PowerLaw(K=0.5).kernel_parameters()._asdict() == {"phi_c": 0.8, "K": 0.5, "beta": 0.44}
    assert Stokes(resistance="auto").resolve(1.0).kernel_parameters().resistance == 6.0
    assert SteadyState().kernel_parameters() == ()
    for law, kind in ((DarcyReynolds(), "closure"), (PowerLaw(), "rheology"), (Stokes(), "drag")):
        assert kernels.kernel_of(law, kind) is not None


def test_a_subclass_that_changes_a_method_falls_back_instead_of_using_a_stale_kernel():
    @attrs.frozen
    class Shifted(DarcyReynolds):
        def residual(self, phi, phidot, P, rheology):
            return super().residual(phi, phidot, P, rheology) + 1e-3

    @attrs.frozen
    class Renamed(DarcyReynolds):  # no method changed: the kernel still applies
        name = "renamed"

    assert kernels.kernel_of(Shifted(), "closure") is None
    assert kernels.kernel_of(Renamed(), "closure") is not None


def test_a_kernel_that_disagrees_with_its_law_fails_the_check():
    @attrs.frozen
    class Wrong(DarcyReynolds):
        kernel = "granflow.laws.compiled:steady_state"  # forgets the rate term

    with pytest.raises(AssertionError, match="F = "):
        kernels.check_kernel(Wrong())


def test_the_pressure_wall_gives_the_continuum_its_hydraulic_resistance():
    assert PressureTopWall(kappa=2.5).hydraulic_resistance(0.5) == 2.5
    assert PressureTopWall().hydraulic_resistance(0.5) == pytest.approx(3 * np.pi)


def test_a_top_wall_without_a_hydraulic_resistance_is_named_not_an_attribute_error():
    @attrs.frozen
    class Sieve(Wall):
        name = "sieve"
        position = "top"

    with pytest.raises(SceneError, match=r"walls\.top\.law.*hydraulic resistance.*sieve"):
        Sieve().hydraulic_resistance(0.5)
    with pytest.raises(SceneError, match="hydraulic_resistance"):
        FixedBottomWall().hydraulic_resistance(0.5)


def test_a_plugin_top_wall_with_the_contract_runs_the_continuum_engine():
    from granflow.continuum.solver import ContinuumEngine
    from granflow.hooks import MemoryHook

    @attrs.frozen
    class FixedKappa(Wall):
        name = "fixed-kappa"
        position = "top"

        def hydraulic_resistance(self, wall_particles_per_length):
            return 0.0

    base = granflow.load_scene("dilation", ["engine.cells=20", "protocol.strain=0.1"])
    ref = granflow.load_scene(
        "dilation", ["engine.cells=20", "protocol.strain=0.1", "walls.top.kappa=0"]
    )
    a, b = MemoryHook(), MemoryHook()
    scene = attrs.evolve(base, walls=attrs.evolve(base.walls, top=FixedKappa()))
    ContinuumEngine(scene).run(a)
    ContinuumEngine(ref).run(b)
    assert np.array_equal(a.series["Pp_bottom_over_Pext"], b.series["Pp_bottom_over_Pext"])
