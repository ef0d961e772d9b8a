import math

import pytest

from granflow.errors import SceneError
from granflow.protocol import Schedule


def test_single_step_holds_J_final_from_strain_zero():
    s = Schedule.single_step(1e-3, 0.1)
    assert s(-1.0) == 1e-3 and s(0.0) == 0.1 and s(1e3) == 0.1
    assert s.jumps() == () and s.kinks() == ()


def test_ramp_is_log_linear_and_continuous():
    s = Schedule.from_table(
        1e-3, [{"strain": 0, "J": 1e-2}, {"strain": 2, "J": 1e-4, "kind": "ramp"}]
    )
    assert s(1.0) == pytest.approx(1e-3)  # geometric midpoint of 1e-2 and 1e-4
    assert s(2.0) == pytest.approx(1e-4) and s(5.0) == pytest.approx(1e-4)
    assert s(math.nextafter(2.0, 0)) == pytest.approx(1e-4)
    assert s.kinks() == (2.0,)


def test_later_steps_are_reported_as_jumps():
    s = Schedule.from_table(1e-3, [{"strain": 0, "J": 0.1}, {"strain": 5, "J": 0.01}])
    assert s.jumps() == (5.0,)
    assert s(4.999) == 0.1 and s(5.0) == 0.01


@pytest.mark.parametrize(
    ("items", "key"),
    [
        ([{"strain": 1, "J": 0.1}], r"schedule\[0\]\.strain"),
        ([{"strain": 0, "J": -0.1}], r"schedule\[0\]\.J"),
        ([{"strain": 0, "J": 0.1}, {"strain": 0, "J": 0.2}], r"protocol\.schedule"),
        ([{"strain": 0, "J": 0.1, "kind": "jump"}], r"schedule\[0\]\.kind"),
        ([{"strain": 0, "J": 0.1, "kinds": "step"}], r"did you mean 'kind'"),
    ],
)
def test_bad_schedules_name_the_entry(items, key):
    with pytest.raises(SceneError, match=key):
        Schedule.from_table(1e-3, items)
