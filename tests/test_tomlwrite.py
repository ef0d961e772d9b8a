"""The minimal TOML writer behind ``granflow show``: what it writes, tomllib reads back."""

from __future__ import annotations

import math
import tomllib

import pytest

from granflow.tomlwrite import dumps


def test_nested_tables_lists_and_inline_tables_read_back_equal():
    table = {
        "title": 'a "quoted" title\nwith a newline and µm',
        "dimension": 2,
        "flag": True,
        "walls": {"top": {"law": "pressure", "kappa": "auto"}, "bottom": {"law": "fixed"}},
        "protocol": {
            "J_initial": 1.6e-3,
            "schedule": [{"strain": 0.0, "J": 0.1, "kind": "step"}],
            "record_profiles_at": [0.0, 0.01, 50.0],
        },
        "odd keys": {"a.b": 1, "with space": 2},
    }
    assert tomllib.loads(dumps(table)) == table


def test_floats_round_trip_exactly():
    values = [0.1, 1 / 3, 1.6e-3, 5e-324, 1.7976931348623157e308, -0.0]
    back = tomllib.loads(dumps({"v": values}))["v"]
    assert [v.hex() for v in back] == [v.hex() for v in values]


def test_none_values_are_left_out_so_defaults_apply():
    back = tomllib.loads(dumps({"engine": {"cells": 20, "max_step": None}}))
    assert back == {"engine": {"cells": 20}}


def test_infinities_are_written_as_toml_infinities():
    back = tomllib.loads(dumps({"x": math.inf, "y": -math.inf}))
    assert back == {"x": math.inf, "y": -math.inf}


def test_a_value_toml_cannot_hold_is_refused():
    with pytest.raises(TypeError, match="cannot write"):
        dumps({"x": object()})
