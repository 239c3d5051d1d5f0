"""The validation helpers every config dataclass uses."""

import math

import numpy as np
import pytest

from splatblox_ros.core.checks import check_choice, check_range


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


def test_numpy_scalars_pass_and_integer_requires_an_integer():
    check_range("a", np.float32(0.5), 0.0, 1.0)
    check_range("a", np.int64(3), 1, 5, integer=True)
    check_range("a", 3, 1, 5, integer=True)
    for bad in (3.0, np.float64(3.0), True, np.bool_(True)):
        with pytest.raises(ValueError, match=r"^a must be an integer in \[1, 5\] px, got "):
            check_range("a", bad, 1, 5, integer=True, unit="px")
    with pytest.raises(ValueError, match=r"^r must be in \[0, 0.8\] m, got 1.0 \(at most inflation_radius\)$"):
        check_range("r", 1.0, 0, 0.8, unit="m", hint="at most inflation_radius")


def test_check_choice_names_the_parameter_and_the_choices():
    check_choice("backend", "edt", ("edt", "scipy"))
    with pytest.raises(ValueError, match=r"^backend must be one of \['edt', 'scipy'\], got 'x'$"):
        check_choice("backend", "x", ("edt", "scipy"))
    with pytest.raises(ValueError, match=r"^device must be one of \['cpu'\], got \['cpu'\] \(or cuda:N\)$"):
        check_choice("device", ["cpu"], {"cpu"}, hint="or cuda:N")  # unhashable against a set
