"""hil.core.display: figures with the precision they have; absent ones as "—" with their reason."""

import math

from hil.core.display import absent, figure, seconds, time_decimals


def test_a_time_on_the_sample_grid_prints_to_one_sample():
    assert seconds(7.783999999999999, 0.008) == "7.784 s"
    assert seconds(1.08, 0.008) == "1.080 s"
    assert [time_decimals(p) for p in (0.008, 0.001, 0.01, 0.00025)] == [3, 3, 2, 4]


def test_an_absent_figure_prints_as_a_dash_with_its_reason():
    assert seconds(None, 0.008, "lock-step run: no deadlines") == "— (lock-step run: no deadlines)"
    assert figure(math.nan, ".3g", "%", "not scored") == "— (not scored)"
    assert figure(3, "d") == "3" and absent(None) == "—"
