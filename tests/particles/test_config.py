"""The "number or 'auto'" keys of the particle scenes: one validator shape, clear errors."""

import pytest

from granflow import load_scene
from granflow.errors import SceneError


@pytest.mark.parametrize(
    ("key", "value"),
    [("particles.stiffness", "5e5"), ("engine.skin", "2"), ("engine.contact_time_fraction", "1")],
)
def test_a_number_in_range_or_auto_is_accepted(key, value):
    load_scene("particles-dilation", [f"{key}={value}"])
    load_scene("particles-dilation", [f'{key}="auto"'])


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("particles.stiffness", "-5", "a finite spring constant > 0 (units eta_f gammadot)"),
        ("particles.stiffness", '"autox"', "a finite spring constant > 0 (units eta_f gammadot)"),
        ("engine.skin", "3", "a neighbour-list skin in (0, 2] a"),
        ("engine.skin", "-1", "a neighbour-list skin in (0, 2] a"),
        ("engine.contact_time_fraction", "0", "a fraction in (0, 1]"),
        ("engine.contact_time_fraction", '"no"', "a fraction in (0, 1]"),
    ],
)
def test_a_bad_value_is_refused_naming_the_key_what_it_takes_and_the_value(key, value, expected):
    with pytest.raises(SceneError) as err:
        load_scene("particles-dilation", [f"{key}={value}"])
    text = str(err.value)
    assert key in text and f'{expected} or "auto"' in text and value.strip('"') in text
