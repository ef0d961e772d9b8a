import numpy as np
import pytest

import granflow
from granflow import registry
from granflow.laws.closures import DarcyReynolds
from granflow.laws.rheology import PowerLaw
from granflow.testing import check_closure
from granflow_gamma0_phi import Gamma0OfPhi


def test_the_plugin_honours_granflows_closure_contract():
    check_closure(Gamma0OfPhi(gamma0_c=0.3, alpha=2.0))


def test_the_plugin_is_discovered_through_its_entry_point():
    entry = registry.available("closure")["darcy-reynolds-phi"]
    assert entry.distribution == "granflow-gamma0-phi"
    assert registry.get("closure", "darcy-reynolds-phi") is Gamma0OfPhi


def test_alpha_zero_is_the_constant_gamma0_closure():
    rheo = PowerLaw()
    phi = np.array([0.7, 0.75, 0.79])
    rate = np.array([0.1, -0.2, 0.05])
    P = np.array([10.0, 300.0, 1e5])
    a = Gamma0OfPhi(gamma0_c=0.48, alpha=0.0).residual(phi, rate, P, rheo)
    b = DarcyReynolds(gamma0=0.48).residual(phi, rate, P, rheo)
    assert np.allclose(a, b, rtol=0, atol=1e-15)


def test_looser_packings_relax_over_longer_strains_when_alpha_is_positive():
    rheo = PowerLaw()
    law = Gamma0OfPhi(gamma0_c=0.3, alpha=2.0)
    assert law.gamma0(0.6, rheo) > law.gamma0(0.75, rheo) > law.gamma0(rheo.phi_c, rheo) * 0.999


def test_a_scene_can_select_the_plugin_and_set_its_parameters():
    scene = granflow.load_scene(
        "dilation", ["closure.law=darcy-reynolds-phi", "closure.alpha=2", "closure.gamma0_c=0.4"]
    )
    assert isinstance(scene.closure, Gamma0OfPhi)
    assert scene.closure.alpha == 2.0
    with pytest.raises(granflow.SceneError, match=r"closure\.alpha"):
        granflow.load_scene("dilation", ["closure.law=darcy-reynolds-phi", "closure.alpha=-1"])


def test_the_kernel_gives_the_python_residual_and_partials():
    from granflow.laws.kernels import check_kernel

    for alpha in (0.0, 1.0, 2.5):
        check_kernel(Gamma0OfPhi(gamma0_c=0.3, alpha=alpha))
