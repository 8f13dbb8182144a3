"""Streaming verdict: equal to ``run_metrics`` on the full trajectories, sample by sample fed."""

from __future__ import annotations

import numpy as np
import pytest

from hil.core.metrics import VerdictBasis, dwell_figures, run_metrics
from hil.core.reference import parse_reference
from hil.studies.batched_metrics import PairwiseSum, StreamingMetrics, _dwell_columns, _dwell_verdict

PERIOD_S = 0.008


def _response(time_s: np.ndarray, reference: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """A second-order response to the reference's steps (discretised, independent of the metrics)."""
    y, v, out = 0.0, 0.0, np.empty_like(reference)
    for k, r in enumerate(reference):
        out[k] = y
        a = wn * wn * (r - y) - 2.0 * zeta * wn * v
        v += a * PERIOD_S
        y += v * PERIOD_S
    return out


def _runs(duration_s: float, spec: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(4)
    ref = parse_reference(spec)
    time_s = np.array([k * PERIOD_S for k in range(round(duration_s / PERIOD_S))])
    reference = np.array([ref.angle_rad(t) for t in time_s])
    outputs = [
        _response(time_s, reference, 0.7, 6.0),  # clean steps
        _response(time_s, reference, 0.05, 3.0),  # ringing: leaves the band
        _response(time_s, reference, 0.7, 6.0) + 0.004 * np.sin(2 * np.pi * 1.7 * time_s),  # oscillation in the band
        _response(time_s, reference, 0.7, 6.0) + 1e-4 * rng.normal(size=len(time_s)),
        np.exp(time_s / 3.0) - 1.0,  # diverging
        _response(time_s, reference, 0.7, 6.0),
    ]
    outputs[5][len(time_s) // 2] = np.nan  # a non-finite sample
    torques = [0.3 * np.sign(np.sin(40 * time_s)) if i == 0 else rng.normal(size=len(time_s)) * 0.01 * i
               for i in range(len(outputs))]
    return time_s, reference, np.array(outputs).T, np.array(torques).T


@pytest.mark.parametrize(("duration_s", "spec"), [(30.0, "square:0.5:10"), (27.0, "square:0.5:10"),
                                                   (12.0, "square:-0.3:4"), (6.0, "step:0.5")])
def test_streamed_verdict_equals_run_metrics_bit_for_bit(duration_s, spec):
    time_s, reference, outputs, torques = _runs(duration_s, spec)
    bases = [VerdictBasis(2.2, 2.0), VerdictBasis(0.25, 2.0), VerdictBasis(2.2, 0.5), VerdictBasis(1.0, 2.0),
             VerdictBasis(2.2, 2.0), VerdictBasis(2.2, 2.0)]  # 0.25 Hz: a 6-s dwell
    streaming = StreamingMetrics(time_s, reference, bases)
    for k in range(len(time_s)):
        streaming.add(k, outputs[k], torques[k])
    results = streaming.results()
    for m, basis in enumerate(bases):
        expected = run_metrics(time_s, outputs[:, m], reference, torques[:, m], basis)
        assert repr(results[m].as_dict()) == repr(expected.as_dict())  # repr: NaN figures compare equal


def test_the_cases_cover_each_verdict():
    time_s, reference, outputs, torques = _runs(30.0, "square:0.5:10")
    verdicts = {run_metrics(time_s, outputs[:, m], reference, torques[:, m], VerdictBasis(2.2, 2.0)).verdict
                for m in range(outputs.shape[1])}
    assert {"converged", "not converged", "diverged"} <= verdicts


def test_samples_must_come_in_order_and_all_before_results():
    time_s, reference, outputs, torques = _runs(6.0, "square:0.5:4")
    streaming = StreamingMetrics(time_s, reference, [VerdictBasis(2.2, 2.0)] * outputs.shape[1])
    with pytest.raises(ValueError, match="sample 1 given, 0 expected"):
        streaming.add(1, outputs[1], torques[1])
    streaming.add(0, outputs[0], torques[0])
    with pytest.raises(ValueError, match="1 of 750 samples"):
        streaming.results()


@pytest.mark.parametrize("length", [1, 5, 7, 8, 9, 15, 16, 127, 128, 129, 200, 1000, 1250, 12500])
def test_pairwise_sum_follows_numpy_summation_order(length):
    values = np.random.default_rng(length).normal(size=(3, length)) * 10.0 ** np.arange(3)[:, None]
    total = PairwiseSum(3, length)
    for k in range(length):
        total.add(values[:, k])
    np.testing.assert_array_equal(total.total(), np.sum(values, axis=1))


@pytest.mark.parametrize(("before", "step"), [(0.5, -0.5), (-0.25, 0.75)])
def test_dwell_verdicts_of_a_batch_equal_dwell_figures_run_by_run(before, step):
    """The batched twin of ``dwell_figures``: every branch (settled, band, peak-to-peak, chatter, non-finite)."""
    rng = np.random.default_rng(7)
    length, basis = 375, VerdictBasis(2.2, 2.0)
    tip = 1.0 + 1e-3 * rng.normal(size=(7, length))
    hf = 1e-3 * rng.normal(size=(7, length))
    tip[1, 100] = 1.05  # leaves the 2 % band
    tip[2] = 1.0 + 0.009 * np.sin(np.linspace(0.0, 20.0, length))  # in the band, peak-to-peak over 1 %
    hf[3] *= 1e3  # chatter
    tip[4, 7] = np.nan
    hf[5, 9] = np.inf
    tip[6, 11] = -np.inf
    tip_rad = before + tip * step  # what the buffers hold; normalised again as step_metrics does
    expected = [dwell_figures((tip_rad[m] - before) / step, hf[m], step, basis) for m in range(tip.shape[0])]
    columns = _dwell_columns(tip_rad, before, step, hf.copy())
    reasons = set()
    for m in range(tip.shape[0]):
        got = _dwell_verdict(*(column[m] for column in columns), step, basis)
        assert repr(got) == repr(expected[m])
        reasons.add(expected[m][3].split(" ")[0])
    assert reasons == {"settled", "left", "peak-to-peak", "torque", "non-finite"}


@pytest.mark.parametrize("length", [5, 8, 13, 128, 129, 1000, 1250, 12500])
def test_pairwise_sum_of_rows_in_chunks_equals_numpy_sum(length):
    """``add_rows`` in chunks of every alignment (the groups of 8 it adds at once and the single rows between)."""
    rng = np.random.default_rng(length)
    values = rng.normal(size=(length, 3)) * 10.0 ** np.arange(3)
    total = PairwiseSum(3, length)
    start = 0
    while start < length:
        end = min(length, start + int(rng.integers(1, 40)))
        total.add_rows(values[start:end])
        start = end
    np.testing.assert_array_equal(total.total(), [np.sum(values[:, i].copy()) for i in range(3)])
