"""Closed-loop step-response metrics from a sampled trajectory (shared by sim, HIL and reports).

The trajectory is split at the reference's steps (jumps larger than 1 % of the largest jump);
each segment is scored as a step response from its old to its new reference value, normalised
so the response goes 0 -> 1:

- rise time: 10 % -> 90 % crossing (s); None if 90 % is never reached
- overshoot: peak beyond 1, in % of the step
- undershoot: the nonminimum-phase dip, the most negative value before the 10 % crossing, in %
- settling time: after the step, the last time the response is outside the 2 % band (s);
  None if it is still outside at the end of the segment
- steady-state error: mean(reference - output) over the last 10 % of the segment (rad)

Whole-run figures: RMS tracking error (rad), peak |torque| (N*m). The reported step metrics are
those of the last segment (the learned behaviour), and ``converged`` is the verdict:

  converged = every sample finite, |output| never beyond 5 step amplitudes, and each of the last
  two segments (the last one when there is only one) settled within the 2 % band with
  |steady-state error| <= 2 % of its step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

SETTLING_BAND = 0.02
STEADY_STATE_TOLERANCE = 0.02
DIVERGENCE_FACTOR = 5.0


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one reference step (see module docstring for definitions)."""

    start_s: float
    step_rad: float
    rise_time_s: float | None
    overshoot_pct: float
    undershoot_pct: float
    settling_time_s: float | None
    steady_state_error_rad: float

    @property
    def settled(self) -> bool:
        """Inside the 2 % band at the end with a steady-state error within 2 % of the step."""
        return (
            self.settling_time_s is not None
            and abs(self.steady_state_error_rad) <= STEADY_STATE_TOLERANCE * abs(self.step_rad)
        )


@dataclass(frozen=True)
class RunMetrics:
    """Whole-run metrics: the last step's figures, run-wide errors, the verdict, all steps."""

    rise_time_s: float | None
    overshoot_pct: float
    undershoot_pct: float
    settling_time_s: float | None
    steady_state_error_rad: float
    rms_error_rad: float
    peak_torque_nm: float
    converged: bool
    steps: tuple[StepMetrics, ...]

    def as_dict(self) -> dict:
        """Plain dict for JSON (steps as a list of dicts)."""
        return asdict(self) | {"steps": [asdict(s) for s in self.steps]}


def step_metrics(time_s: np.ndarray, output: np.ndarray, before: float, after: float) -> StepMetrics:
    """Metrics of one step segment: ``output`` sampled at ``time_s``, reference ``before`` -> ``after``."""
    step = after - before
    if step == 0.0:
        raise ValueError("step_metrics: the step size (after - before) must be non-zero")
    z = (output - before) / step
    t0 = float(time_s[0])
    reach10 = _first_index(z >= 0.1)
    reach90 = _first_index(z >= 0.9)
    rise = None if reach10 is None or reach90 is None else float(time_s[reach90] - time_s[reach10])
    dip_window = z if reach10 is None else z[: reach10 + 1]
    outside = np.flatnonzero(np.abs(z - 1.0) > SETTLING_BAND)
    if outside.size == 0:
        settling: float | None = 0.0
    elif outside[-1] == len(z) - 1:
        settling = None
    else:
        settling = float(time_s[outside[-1] + 1] - t0)
    tail = output[int(0.9 * len(output)):]
    return StepMetrics(
        start_s=t0,
        step_rad=float(step),
        rise_time_s=rise,
        overshoot_pct=float(max(0.0, np.max(z) - 1.0) * 100.0),
        undershoot_pct=float(max(0.0, -np.min(dip_window)) * 100.0),
        settling_time_s=settling,
        steady_state_error_rad=float(after - np.mean(tail)),
    )


def run_metrics(time_s: np.ndarray, output: np.ndarray, reference: np.ndarray, torque_nm: np.ndarray) -> RunMetrics:
    """Score a whole run (arrays of equal length, one sample per control period)."""
    time_s, output, reference, torque_nm = (np.asarray(a, dtype=float) for a in (time_s, output, reference, torque_nm))
    if not len(time_s) == len(output) == len(reference) == len(torque_nm) >= 2:
        raise ValueError("run_metrics: time_s, output, reference and torque_nm need equal lengths >= 2")
    steps = tuple(_segments(time_s, output, reference))
    if not steps:
        raise ValueError("run_metrics: the reference has no step")
    amplitude = max(abs(s.step_rad) for s in steps)
    finite = bool(np.all(np.isfinite(output)) and np.all(np.isfinite(torque_nm)))
    bounded = finite and float(np.max(np.abs(output))) <= DIVERGENCE_FACTOR * amplitude
    last = steps[-1]
    return RunMetrics(
        rise_time_s=last.rise_time_s,
        overshoot_pct=last.overshoot_pct,
        undershoot_pct=last.undershoot_pct,
        settling_time_s=last.settling_time_s,
        steady_state_error_rad=last.steady_state_error_rad,
        rms_error_rad=float(np.sqrt(np.mean((reference - output) ** 2))),
        peak_torque_nm=float(np.max(np.abs(torque_nm))),
        converged=bounded and all(s.settled for s in steps[-2:]),
        steps=steps,
    )


def _segments(time_s: np.ndarray, output: np.ndarray, reference: np.ndarray):
    """Yield the StepMetrics of each reference step (a step at sample 0 is from 0 rad)."""
    jumps = np.abs(np.diff(reference, prepend=0.0))
    largest = float(np.max(jumps))
    if largest == 0.0:
        return
    starts = np.flatnonzero(jumps > 0.01 * largest)
    ends = np.append(starts[1:], len(reference))
    for start, end in zip(starts, ends):
        before = 0.0 if start == 0 else float(reference[start - 1])
        yield step_metrics(time_s[start:end], output[start:end], before, float(reference[start]))


def _first_index(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None
