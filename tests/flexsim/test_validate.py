"""flexsim.validate: the shared range checks."""

import math

import pytest

from flexsim.validate import check_integer, check_range


def test_check_range_accepts_the_closed_interval_and_names_owner_field_and_range():
    check_range("Owner", "x", 1.0, 1.0, 2.0)
    check_range("Owner", "x", 2, 1.0, 2.0)
    with pytest.raises(ValueError, match=r"Owner.x = 2.5 is out of range; allowed 1.0 <= x <= 2.0"):
        check_range("Owner", "x", 2.5, 1.0, 2.0)


@pytest.mark.parametrize("value", [math.nan, math.inf, True, "1", None])
def test_check_range_rejects_non_numbers(value):
    with pytest.raises(ValueError, match="is not a finite number"):
        check_range("Owner", "x", value, 0.0, 10.0)


@pytest.mark.parametrize("value", [1.0, True, 0, 17])
def test_check_integer_rejects_floats_bools_and_out_of_range(value):
    with pytest.raises(ValueError, match=r"Owner.n = .* allowed an integer 1 <= n <= 16"):
        check_integer("Owner", "n", value, 1, 16)
    check_integer("Owner", "n", 16, 1, 16)
