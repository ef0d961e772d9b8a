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


@pytest.mark.parametrize(
    "value",
    ["1,5 mPa*s", "1 mPa*s; 3", "1, 2 Pa*s", "[1, 2] Pa*s", "1 2 mPa*s", "1 mPa*s*2", "mPa*s"],
)
def test_a_string_pint_would_misread_is_refused_naming_the_key(value):
    # pint reads these as 15, 3, 2, 2, 2 and 2 mPa*s: granflow takes one number and one unit
    with pytest.raises(SceneError, match=r"suspension\.fluid_viscosity.*one number and one unit"):
        units.parse_quantity("suspension.fluid_viscosity", value, units.VISCOSITY)


def test_a_decimal_comma_in_a_rate_is_refused_with_a_hint():
    with pytest.raises(SceneError, match=r"protocol\.shear_rate.*decimal point, not a comma"):
        units.parse_quantity("protocol.shear_rate", "2,5 1/s", units.RATE)


@pytest.mark.parametrize(
    "text, dimensionality, magnitude",
    [
        ("1 mPa*s", units.VISCOSITY, 1.0),
        ("1 mPa * s", units.VISCOSITY, 1.0),
        ("2 mPa s", units.VISCOSITY, 2.0),
        ("1.5e-3 Pa*s", units.VISCOSITY, 1.5e-3),
        (".5 kg/(m*s)", units.VISCOSITY, 0.5),
        ("10 1/s", units.RATE, 10.0),
        ("10.0 / s", units.RATE, 10.0),
        ("10 s^-1", units.RATE, 10.0),
        ("50 um", units.LENGTH, 50.0),
        ("50 µm", units.LENGTH, 50.0),
        ("5e-6 N/m", "[force]/[length]", 5e-6),
        ("1 N*m**-1", "[force]/[length]", 1.0),
    ],
)
def test_one_number_and_one_unit_is_read_as_written(text, dimensionality, magnitude):
    assert units.parse_quantity("k", text, dimensionality).magnitude == magnitude


@pytest.mark.parametrize("value", ["1" + "0" * 400 + " mPa*s", "inf mPa*s", "nan mPa*s"])
def test_a_magnitude_that_is_not_a_finite_float_is_refused_in_a_short_message(value):
    with pytest.raises(SceneError, match="a finite quantity") as info:
        units.parse_quantity("suspension.fluid_viscosity", value, units.VISCOSITY)
    assert len(str(info.value)) < 250
