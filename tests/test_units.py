import pytest

from granflow import units
from granflow.errors import SceneError


def test_quantities_round_trip_through_their_strings():
    q = units.parse_quantity("k", "1 mPa*s", units.VISCOSITY)
    assert units.parse_quantity("k", units.quantity_string(q), units.VISCOSITY) == q


@pytest.mark.parametrize("value", ["3 s", "1 m", 1.0, "not a unit"])
def test_a_viscosity_must_have_viscosity_units(value):
    with pytest.raises(SceneError, match="suspension.fluid_viscosity"):
        units.parse_quantity("suspension.fluid_viscosity", value, units.VISCOSITY)


def test_pressure_is_a_force_per_length_in_2d_and_a_pressure_in_3d():
    units.parse_quantity("p", "1 N/m", units.pressure_dimension(2))
    units.parse_quantity("p", "1 Pa", units.pressure_dimension(3))
    with pytest.raises(SceneError):
        units.parse_quantity("p", "1 Pa", units.pressure_dimension(2))


def test_scales_give_J_equal_to_eta_gammadot_a_over_P_in_2d():
    s = units.Scales(units.Q_("50 um"), units.Q_("1 mPa*s"), units.Q_("10 1/s"), 2)
    P = s.pressure(1e-3)
    assert P.to("N/m").magnitude == pytest.approx(1e-3 * 10 * 50e-6 / 1e-3)
    assert s.viscous_number(P, units.Q_("10 1/s")) == pytest.approx(1e-3)
    assert s.time.to("s").magnitude == pytest.approx(0.1)
