import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from granflow.errors import SceneError
from granflow.laws.closures import Closure, DarcyReynolds, SteadyState
from granflow.laws.rheology import PowerLaw

rheo = PowerLaw()


@given(J=st.floats(min_value=1e-8, max_value=1.0))
def test_steady_state_is_a_fixed_point_of_both_closures(J):
    phi = rheo.phi_ss(J)
    for law in (SteadyState(), DarcyReynolds(gamma0=0.3)):
        assert law.residual(phi, 0.0, 1 / J, rheo) == pytest.approx(0.0, abs=1e-14)


def test_darcy_reynolds_relaxes_phi_towards_phi_ss_over_gamma0():
    # F = 0 gives phidot = -(phi - phi_SS)/gamma0: a dilating state has phidot < 0
    law = DarcyReynolds(gamma0=0.5)
    J = 1e-2
    phi = rheo.phi_ss(J) + 0.02
    _, F_dot, _ = law.partials(phi, 0.0, 1 / J, rheo)
    phidot = -law.residual(phi, 0.0, 1 / J, rheo) / F_dot
    assert phidot == pytest.approx(-0.02 / 0.5, rel=1e-12)


def test_steady_state_closure_is_algebraic_and_refuses_a_jammed_start():
    assert not SteadyState.uses_rate
    with pytest.raises(SceneError, match="protocol.J_initial"):
        SteadyState().check_initial_state(rheo.phi_c, 0.0, rheo)
    DarcyReynolds().check_initial_state(rheo.phi_c, 0.0, rheo)  # allowed


def test_finite_difference_default_partials_match_exact_ones():
    class FDOnly(Closure):
        def residual(self, phi, phidot, P, rheology):
            return DarcyReynolds(gamma0=0.4).residual(phi, phidot, P, rheology)

    phi = np.array([0.7, 0.75, 0.78])
    rate = np.array([-0.1, 0.0, 0.2])
    P = np.array([10.0, 1e3, 1e5])
    exact = DarcyReynolds(gamma0=0.4).partials(phi, rate, P, rheo)
    approx = FDOnly().partials(phi, rate, P, rheo)
    for a, b in zip(exact, approx):
        assert np.allclose(a, b, rtol=1e-6)


def test_negative_gamma0_is_refused_naming_the_key():
    with pytest.raises(SceneError, match=r"closure\.gamma0.*> 0.*-1"):
        DarcyReynolds.from_table({"gamma0": -1}, "closure")
