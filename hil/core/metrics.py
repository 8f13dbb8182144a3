"""Closed-loop step-response metrics and the settling verdict (shared by sim, paper, accuracy, HIL, reports).

The trajectory is split at the reference's steps (jumps larger than 1 % of the largest jump);
each segment is scored as a step response from its old to its new reference value, normalised
so the response goes 0 -> 1:

- rise time: 10 % -> 90 % crossing (s); None if 90 % is never reached
- overshoot: peak beyond 1, in % of the step
- undershoot: the nonminimum-phase dip, the most negative value before the 10 % crossing, in %
- settling time: after the step, the last time the response is outside the 2 % band (s);
  None if it is still outside at the end of the segment
- steady-state error: mean(reference - output) over the last 10 % of the segment (rad)

**Settled** (a control engineer's "settled and staying settled", judged over the *dwell* at the
end of the step, ``dwell_s = max(3 s, 1.5 / f1)`` with f1 the plant's first flexible mode [Hz],
passed in by the caller in ``VerdictBasis``):

1. the tip stays inside the 2 % band for the whole dwell;
2. its peak-to-peak over the dwell is at most 1 % of the step (no slow drift, no limit cycle
   hiding inside the band);
3. the torque has no sustained chatter: the RMS of the torque minus its centred moving average
   over ``CHATTER_WINDOW_S`` (content above about 6 Hz) over the dwell is at most
   ``CHATTER_FRACTION`` of the torque limit.

A step shorter than the dwell cannot be settled. The last segment is *incomplete* when it is
shorter than the shortest earlier segment (the run ended during it): it is listed but not judged.
A step during which the controller was not in RUN for a sample (``controller_state``: FAULT, a
disable) is *not scored*: the controller did not drive it, so its step-response figures are None
and it is not settled.

Absent figures: a figure that is None comes with a reason, ``<figure>_reason`` in the JSON of
``RunMetrics.as_dict`` and of each step (``absent_reasons``).

**Converged** = no sample non-finite or beyond 5 step amplitudes, and the last
``CONVERGED_STEPS`` complete steps settled. A run with fewer complete steps is *too short*:
``converged is None`` (verdict "too short"), never a pass; a divergent run is "diverged"
(``converged is False``) whatever its length. ``RunMetrics.horizon`` states which steps and
times the verdict covers.

Whole-run figures: RMS tracking error (rad), peak |torque| (N*m). The reported step metrics are
those of the last complete segment (the learned behaviour).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from firmware_model.interface import ControllerState

SETTLING_BAND = 0.02
"""Settling band: |tip - reference| <= 2 % of the step."""
DWELL_MIN_S = 3.0
"""Shortest dwell [s] over which a step must stay settled."""
DWELL_MODE_PERIODS = 1.5
"""The dwell also covers at least this many periods of the plant's first flexible mode."""
DWELL_PEAK_TO_PEAK = 0.01
"""Largest tip peak-to-peak over the dwell, as a fraction of the step."""
CHATTER_WINDOW_S = 0.1
"""Moving-average window [s] of the torque trend; the residual (content above ~6 Hz) is chatter."""
CHATTER_FRACTION = 0.05
"""Largest high-frequency torque RMS over the dwell, as a fraction of the torque limit (see docs/verdict.md)."""
CONVERGED_STEPS = 3
"""Converged = this many last complete steps settled."""
DIVERGENCE_FACTOR = 5.0
"""|output| beyond this many step amplitudes: diverged."""
NOT_SCORED = "not scored"
"""How the reason of a step the controller did not drive (not in RUN) begins."""
STEP_FIGURES = ("rise_time_s", "overshoot_pct", "undershoot_pct", "settling_time_s", "steady_state_error_rad")
"""A step's step-response figures (None when absent, with a reason: ``absent_reasons``)."""
ABSENT_WHY = {"rise_time_s": "the tip never reached 90 % of the step",
              "settling_time_s": "the tip is outside the 2 % band at the end of the step"}
"""Why a figure of a scored step is None."""


@dataclass(frozen=True)
class VerdictBasis:
    """What the verdict needs of the plant: first flexible mode [Hz] and actuator torque limit [N*m]."""

    first_mode_hz: float
    torque_limit_nm: float

    def __post_init__(self) -> None:
        for name in ("first_mode_hz", "torque_limit_nm"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"VerdictBasis.{name} = {value!r} is out of range; allowed {name} > 0 (finite)")

    @property
    def dwell_s(self) -> float:
        """Dwell at the end of each step [s]: max(3 s, 1.5 first-mode periods)."""
        return max(DWELL_MIN_S, DWELL_MODE_PERIODS / self.first_mode_hz)

    @property
    def chatter_limit_nm(self) -> float:
        """Largest allowed high-frequency torque RMS over the dwell [N*m]."""
        return CHATTER_FRACTION * self.torque_limit_nm


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one reference step (see module docstring for definitions).

    end_s: time of the segment's last sample [s]. complete: False for a last segment cut short
    by the end of the run (not judged). dwell_peak_to_peak_rad: tip max - min over the dwell.
    dwell_torque_hf_rms_nm: high-frequency torque RMS over the dwell. settled: the verdict of
    this step; reason: why not ("settled" when it is; "not scored: ..." when the controller did
    not drive it, every step-response figure None).
    """

    start_s: float
    end_s: float
    step_rad: float
    rise_time_s: float | None
    overshoot_pct: float | None
    undershoot_pct: float | None
    settling_time_s: float | None
    steady_state_error_rad: float | None
    dwell_peak_to_peak_rad: float | None
    dwell_torque_hf_rms_nm: float | None
    complete: bool
    settled: bool
    reason: str


@dataclass(frozen=True)
class RunMetrics:
    """Whole-run metrics: the last complete step's figures, run-wide errors, the verdict, all steps.

    converged: True / False / None (too short to judge). verdict: "converged", "not converged",
    "too short" or "diverged". verdict_steps: 1-based first and last step the verdict covers
    (None when too short); verdict_window_s: their start and end time [s].
    """

    rise_time_s: float | None
    overshoot_pct: float | None
    undershoot_pct: float | None
    settling_time_s: float | None
    steady_state_error_rad: float | None
    rms_error_rad: float
    peak_torque_nm: float
    converged: bool | None
    verdict: str
    verdict_steps: tuple[int, int] | None
    verdict_window_s: tuple[float, float] | None
    dwell_s: float
    first_mode_hz: float
    torque_limit_nm: float
    chatter_limit_nm: float
    steps: tuple[StepMetrics, ...]

    @property
    def horizon(self) -> str:
        """One line: what the verdict is and which steps and times it covers."""
        return horizon_line(self.as_dict())

    def as_dict(self) -> dict:
        """Plain dict for JSON (steps as a list of dicts, horizon line and ``<figure>_reason`` of absent figures
        included)."""
        data = (asdict(self) | absent_reasons(reported_step(self.steps))
                | {"steps": [asdict(s) | absent_reasons(s) for s in self.steps]})
        return data | {"horizon": horizon_line(data)}


def reported_step(steps: tuple[StepMetrics, ...]) -> StepMetrics:
    """The step whose figures a run reports: the last complete one (the last one when none is complete)."""
    return next((s for s in reversed(steps) if s.complete), steps[-1])


def absent_reasons(step: StepMetrics) -> dict[str, str]:
    """``{"<figure>_reason": why}`` for each step-response figure of ``step`` that is None."""
    return {f"{key}_reason": step.reason if step.reason.startswith(NOT_SCORED) else ABSENT_WHY[key]
            for key in STEP_FIGURES if getattr(step, key) is None}


def horizon_line(metrics: dict) -> str:
    """``verdict over steps 8..10 of 10, t = 70..100 s (dwell 3 s): converged`` from a metrics dict."""
    n = len(metrics["steps"])
    if metrics["verdict_steps"] is None:
        complete = sum(1 for s in metrics["steps"] if s["complete"])
        return (f"verdict: {metrics['verdict']} — {complete} complete step(s) of {n}, "
                f"{CONVERGED_STEPS} needed (dwell {metrics['dwell_s']:g} s)")
    (k, last), (a, b) = metrics["verdict_steps"], metrics["verdict_window_s"]
    return f"verdict over steps {k}..{last} of {n}, t = {a:g}..{b:g} s (dwell {metrics['dwell_s']:g} s): {metrics['verdict']}"


def verdict_reason(metrics: RunMetrics) -> str:
    """Why a run has its verdict, in a few words: the first judged step not settled, or what the run lacks."""
    steps = metrics.steps
    complete = [(i, s) for i, s in enumerate(steps, 1) if s.complete]
    if metrics.verdict == "diverged":
        return f"a non-finite sample or |tip| beyond {DIVERGENCE_FACTOR:g} step amplitudes"
    if metrics.verdict_steps is None:
        last = f"; step {complete[-1][0]}: {complete[-1][1].reason}" if complete else ""
        return f"{len(complete)} complete step(s), {CONVERGED_STEPS} needed{last}"
    first, last_step = metrics.verdict_steps
    unsettled = [(i, s) for i, s in complete if first <= i <= last_step and not s.settled]
    if not unsettled:
        return f"steps {first}..{last_step} settled"
    return f"step {unsettled[0][0]}: {unsettled[0][1].reason}"


def step_metrics(time_s: np.ndarray, output: np.ndarray, torque_nm: np.ndarray, before: float, after: float,
                 basis: VerdictBasis, complete: bool = True, controller_state: np.ndarray | None = None) -> StepMetrics:
    """Metrics and verdict of one step segment: ``output`` and ``torque_nm`` sampled at ``time_s``.

    The reference goes ``before`` -> ``after`` at ``time_s[0]``; ``complete=False`` marks a segment
    the run cut short (listed, not judged). controller_state: the ``ControllerState`` of each
    sample (negative: unknown), None when not known; a step with a sample not in RUN is not scored.
    """
    step = after - before
    if step == 0.0:
        raise ValueError("step_metrics: the step size (after - before) must be non-zero")
    undriven = undriven_reason(time_s, controller_state)
    if undriven is not None:
        return StepMetrics(float(time_s[0]), float(time_s[-1]), float(step), None, None, None, None, None, None, None,
                           complete, False, undriven)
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
    p2p, hf_rms, settled, reason = _dwell_verdict(time_s, z, torque_high_pass(time_s, torque_nm), step, basis,
                                                  complete)
    return StepMetrics(
        start_s=t0,
        end_s=float(time_s[-1]),
        step_rad=float(step),
        rise_time_s=rise,
        overshoot_pct=float(max(0.0, np.max(z) - 1.0) * 100.0),
        undershoot_pct=float(max(0.0, -np.min(dip_window)) * 100.0),
        settling_time_s=settling,
        steady_state_error_rad=float(after - np.mean(tail)),
        dwell_peak_to_peak_rad=p2p,
        dwell_torque_hf_rms_nm=hf_rms,
        complete=complete,
        settled=settled,
        reason=reason,
    )


def undriven_reason(time_s: np.ndarray, controller_state: np.ndarray | None) -> str | None:
    """``not scored: ...`` when a sample of a step (``time_s`` [s]) has a known ``controller_state`` other than RUN."""
    if controller_state is None:
        return None
    state = np.asarray(controller_state)
    off = (state >= 0) & (state != ControllerState.RUN)
    if not np.any(off):
        return None
    period = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.0
    names = "/".join(_state_name(v) for v in np.unique(state[off]))
    return (f"{NOT_SCORED}: the controller was in {names}, not RUN, for {np.count_nonzero(off) * period:.3g} s "
            "of this step")


def _state_name(value: int) -> str:
    try:
        return ControllerState(int(value)).name
    except ValueError:
        return f"UNKNOWN({int(value)})"


def _dwell_verdict(time_s: np.ndarray, z: np.ndarray, torque_hf_nm: np.ndarray, step: float, basis: VerdictBasis,
                   complete: bool) -> tuple[float | None, float | None, bool, str]:
    """(tip peak-to-peak [rad], HF torque RMS [N*m], settled, reason) over the dwell at the segment's end."""
    first, reason = dwell_start(time_s, basis, complete)
    if first is None:
        return None, None, False, reason
    return dwell_figures(z[first:], torque_hf_nm[first:], step, basis)


def dwell_start(time_s: np.ndarray, basis: VerdictBasis, complete: bool) -> tuple[int | None, str]:
    """Index of a segment's first dwell sample (``time_s`` [s]: its sample times), or None and why it is not judged."""
    if not complete:
        return None, "incomplete: the run ended during this step"
    period = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.0
    if time_s[-1] - time_s[0] + period < basis.dwell_s - 1e-9:
        return None, f"step shorter than the {basis.dwell_s:g} s dwell"
    return int(np.argmax(time_s >= time_s[-1] + period - basis.dwell_s - 1e-9)), ""


def dwell_figures(tip: np.ndarray, torque_hf_nm: np.ndarray, step: float,
                  basis: VerdictBasis) -> tuple[float, float, bool, str]:
    """(tip peak-to-peak [rad], HF torque RMS [N*m], settled, reason) of one dwell.

    tip: the normalised response (0 -> 1) over the dwell; torque_hf_nm: ``torque_high_pass`` over it.
    """
    p2p = float((np.max(tip) - np.min(tip)) * abs(step))
    hf_rms = float(np.sqrt(np.mean(torque_hf_nm ** 2)))
    if not np.all(np.isfinite(tip)) or not np.isfinite(hf_rms):
        return p2p, hf_rms, False, "non-finite samples in the dwell"
    worst = float(np.max(np.abs(tip - 1.0)))
    if worst > SETTLING_BAND:
        return p2p, hf_rms, False, f"left the 2 % band in the dwell (by up to {worst * 100:.1f} % of the step)"
    if p2p > DWELL_PEAK_TO_PEAK * abs(step):
        return p2p, hf_rms, False, (f"peak-to-peak {p2p:.4g} rad > {DWELL_PEAK_TO_PEAK * 100:g} % of the step "
                                    "in the dwell")
    if hf_rms > basis.chatter_limit_nm:
        return p2p, hf_rms, False, f"torque chatter {hf_rms:.3g} N*m RMS > {basis.chatter_limit_nm:.3g} N*m"
    return p2p, hf_rms, True, "settled"


def torque_high_pass(time_s: np.ndarray, torque_nm: np.ndarray) -> np.ndarray:
    """Torque minus its centred moving average over ``CHATTER_WINDOW_S`` [N*m].

    O(n) by cumulative sums; the window shrinks at the ends, so a segment's high-pass never sees
    the torque jump of the neighbouring step.
    """
    period = float(np.median(np.diff(time_s))) if len(time_s) > 1 else CHATTER_WINDOW_S
    half = max(1, int(round(CHATTER_WINDOW_S / period / 2)))
    cumulative = np.concatenate(([0.0], np.cumsum(torque_nm)))
    index = np.arange(len(torque_nm))
    low, high = np.maximum(index - half, 0), np.minimum(index + half + 1, len(torque_nm))
    return torque_nm - (cumulative[high] - cumulative[low]) / (high - low)


def run_metrics(time_s: np.ndarray, output: np.ndarray, reference: np.ndarray, torque_nm: np.ndarray,
                basis: VerdictBasis, controller_state: np.ndarray | None = None) -> RunMetrics:
    """Score a whole run (arrays of equal length, one sample per control period) and give the verdict.

    controller_state: the ``ControllerState`` of each sample (negative: unknown), when known; a step
    with a sample not in RUN is not scored (``step_metrics``).
    """
    time_s, output, reference, torque_nm = (np.asarray(a, dtype=float) for a in (time_s, output, reference, torque_nm))
    if not len(time_s) == len(output) == len(reference) == len(torque_nm) >= 2:
        raise ValueError("run_metrics: time_s, output, reference and torque_nm need equal lengths >= 2")
    if controller_state is not None and len(controller_state) != len(time_s):
        raise ValueError("run_metrics: controller_state needs one value per sample")
    steps = tuple(_segments(time_s, output, reference, torque_nm, basis, controller_state))
    if not steps:
        raise ValueError("run_metrics: the reference has no step")
    finite = bool(np.all(np.isfinite(output)) and np.all(np.isfinite(torque_nm)))
    peak_output = float(np.max(np.abs(output))) if finite else float("nan")
    return run_verdict(steps, float(np.sqrt(np.mean((reference - output) ** 2))), float(np.max(np.abs(torque_nm))),
                       peak_output, finite, basis)


def run_verdict(steps: tuple[StepMetrics, ...], rms_error_rad: float, peak_torque_nm: float, peak_output_rad: float,
                finite: bool, basis: VerdictBasis) -> RunMetrics:
    """The whole-run verdict from the steps' metrics and run-wide figures (``run_metrics`` without the samples).

    peak_output_rad: max |output| over the run [rad]; finite: no output or torque sample was non-finite.
    """
    amplitude = max(abs(s.step_rad) for s in steps)
    bounded = finite and peak_output_rad <= DIVERGENCE_FACTOR * amplitude
    complete = [i for i, s in enumerate(steps) if s.complete]
    judged = complete[-CONVERGED_STEPS:] if len(complete) >= CONVERGED_STEPS else []
    if not bounded:
        converged, verdict = False, "diverged"
    elif not judged:
        converged, verdict = None, "too short"
    else:
        converged = all(steps[i].settled for i in judged)
        verdict = "converged" if converged else "not converged"
    last = reported_step(steps)
    return RunMetrics(
        rise_time_s=last.rise_time_s,
        overshoot_pct=last.overshoot_pct,
        undershoot_pct=last.undershoot_pct,
        settling_time_s=last.settling_time_s,
        steady_state_error_rad=last.steady_state_error_rad,
        rms_error_rad=rms_error_rad,
        peak_torque_nm=peak_torque_nm,
        converged=converged,
        verdict=verdict,
        verdict_steps=(judged[0] + 1, judged[-1] + 1) if judged else None,
        verdict_window_s=(steps[judged[0]].start_s, steps[judged[-1]].end_s) if judged else None,
        dwell_s=basis.dwell_s,
        first_mode_hz=float(basis.first_mode_hz),
        torque_limit_nm=float(basis.torque_limit_nm),
        chatter_limit_nm=basis.chatter_limit_nm,
        steps=steps,
    )


@dataclass(frozen=True)
class Segment:
    """One reference step as sample indices: samples ``start`` .. ``end - 1``, the reference ``before``
    and ``after`` the step [rad], and whether the step is ``complete`` (see the module docstring)."""

    start: int
    end: int
    before: float
    after: float
    complete: bool


def reference_segments(reference: np.ndarray) -> list[Segment]:
    """The steps of a sampled reference [rad]: jumps beyond 1 % of the largest (a step at sample 0 is from 0 rad)."""
    jumps = np.abs(np.diff(reference, prepend=0.0))
    largest = float(np.max(jumps))
    if largest == 0.0:
        return []
    starts = np.flatnonzero(jumps > 0.01 * largest)
    ends = np.append(starts[1:], len(reference))
    lengths = ends - starts
    return [
        Segment(int(start), int(end), 0.0 if start == 0 else float(reference[start - 1]), float(reference[start]),
                bool(i == 0 or i < len(starts) - 1 or lengths[i] >= np.min(lengths[:i]) - 1))
        for i, (start, end) in enumerate(zip(starts, ends))
    ]


def _segments(time_s: np.ndarray, output: np.ndarray, reference: np.ndarray, torque_nm: np.ndarray,
              basis: VerdictBasis, controller_state: np.ndarray | None):
    """Yield the StepMetrics of each reference step."""
    for g in reference_segments(reference):
        state = None if controller_state is None else np.asarray(controller_state)[g.start:g.end]
        yield step_metrics(time_s[g.start:g.end], output[g.start:g.end], torque_nm[g.start:g.end], g.before, g.after,
                           basis, g.complete, state)


def _first_index(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None
