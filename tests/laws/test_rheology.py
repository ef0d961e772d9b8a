import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from granflow.errors import SceneError, UnknownKeyError
from granflow.laws.rheology import PowerLaw

J_values = st.floats(min_value=1e-8, max_value=10.0, allow_nan=False)
law = PowerLaw()


@given(J=J_values)
def test_phi_ss_inverse_round_trips_over_eight_decades_of_J(J):
    assert law.J_of_phi(law.phi_ss(J)) == pytest.approx(J, rel=1e-10)


@given(J=J_values, factor=st.floats(min_value=1.0001, max_value=100.0))
def test_phi_ss_decreases_with_J_so_faster_shear_dilates(J, factor):
    assert law.phi_ss(J * factor) < law.phi_ss(J)


@given(J=J_values)
def test_dphi_ss_dJ_matches_a_central_difference(J):
    h = 1e-6 * J
    fd = (law.phi_ss(J + h) - law.phi_ss(J - h)) / (2 * h)
    assert law.dphi_ss_dJ(J) == pytest.approx(fd, rel=1e-6)


@given(J=J_values)
def test_log_pressure_derivative_is_minus_J_times_dphi_dJ(J):
    assert law.dphi_ss_dlogP(1 / J) == pytest.approx(-J * law.dphi_ss_dJ(J), rel=1e-12)


@given(J=st.floats(min_value=1e-8, max_value=1.0))
def test_mu_increases_with_J_and_exceeds_mu_c(J):
    assert law.mu(J * 1.01) > law.mu(J) > law.mu_c


def test_phi_ss_reaches_phi_c_only_at_zero_viscous_number():
    assert law.phi_ss(0.0) == law.phi_c
    assert law.phi_ss_of_P(np.inf) == law.phi_c


def test_inverse_refuses_fractions_at_or_above_jamming():
    with pytest.raises(ValueError, match="phi_c"):
        law.J_of_phi(np.array([0.5, 0.8]))


def test_vectorised_calls_match_scalar_calls():
    J = np.logspace(-6, 0, 7)
    assert np.array_equal(law.phi_ss(J), [law.phi_ss(j) for j in J])
    assert np.allclose(law.mu(J), [law.mu(j) for j in J], rtol=1e-15)


def test_paper_parameters_are_the_defaults():
    assert (law.K, law.beta, law.phi_c) == (0.67, 0.44, 0.80)


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"phi_c": 1.2}, "rheology.phi_c"),
        ({"K": -1}, "rheology.K"),
        ({"beta": 0}, "rheology.beta"),
        ({"mu_c": 0.5, "mu_2": 0.4}, "rheology.mu_2"),
    ],
)
def test_out_of_range_parameters_name_their_key(table, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        PowerLaw.from_table(table, "rheology")


def test_unknown_parameter_suggests_the_nearest():
    with pytest.raises(UnknownKeyError, match="did you mean 'beta'"):
        PowerLaw.from_table({"betta": 0.5}, "rheology")
