"""The one range check every config dataclass uses."""

import math

import pytest

from splatblox_ros.core.checks import check_range


def test_values_inside_pass_and_the_message_names_the_parameter_and_the_range():
    check_range("a", 0.0, 0.0, 1.0)
    check_range("a", 1, 0, 1)
    check_range("a", 1e9, 0.0)  # no upper bound
    check_range("a", -1e9, hi=0.0)
    with pytest.raises(ValueError, match=r"^resolution must be in \(0.01, 1.0\] m, got 5.0$"):
        check_range("resolution", 5.0, 0.01, 1.0, lo_open=True, unit="m")
    with pytest.raises(ValueError, match=r"^a must be in \[0, 1\), got 1$"):
        check_range("a", 1, 0, 1, hi_open=True)
    with pytest.raises(ValueError, match=r"a must be in \[-inf, 2\]"):
        check_range("a", 3, hi=2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, True, "1", None])
def test_non_finite_non_numbers_and_bools_fail(bad):
    with pytest.raises(ValueError, match="must be in"):
        check_range("a", bad, -10.0, 10.0)
