"""The identification experiment: a bounded excitation shaped by the beam's first modes.

The hub has a rigid mode (a double integrator), so an open-loop torque makes the hub angle drift
without bound and any model error grows the same way in a simulation of it. The experiment is
therefore run under a weak, collocated hub PD loop (hub angle and its backward difference; a
collocated PD is passive, so it is stable whatever the beam is) whose bandwidth is a fraction of
the guessed first mode, and the excitation is added to that loop's torque. The law is known, so the
fit simulates the same closed loop (``flexsim.identification``). Timeline (fractions of the
duration D):

- ``[0, 0.25 D)``   slow hub moves at two constant rates (the reference ramps ``+-A``): the torque
  that keeps the hub moving at rate w is ``b w + Tc sign(w)``, so two rates separate viscous from
  Coulomb friction, and the stops between them show the breakaway;
- ``[0.25 D, 0.75 D)`` a Schroeder-phased multisine from half the PD bandwidth to 2 f2 of the guess (3 f1
  with one mode; at most 0.4 of the sample rate), 4x the amplitude from f2/2 up;
- ``[0.75 D, D)``   held out for validation: a shorter pair of moves, then a multisine over the same
  band with other (seeded random) phases.

The amplitude is chosen on the guessed linear model (``design_excitation``) so that the hub angle,
its rate and the gauge strain stay within half their envelopes and the torque within the limit.
``EnvelopeGuard`` latches the first crossing of the hub angle or rate envelope: from then on the
commander sends zero torque (the stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm

from flexsim.model import FlexibleLinkModel, build_model
from flexsim.params import BeamParams
from flexsim.validate import check_range

FRICTION_FRACTION = 0.25
"""Share of the duration given to the slow friction moves at the start [-]."""
VALIDATION_FRACTION = 0.25
"""Share of the duration held out for validation at the end [-]."""
PD_BANDWIDTH_OF_F1 = 0.35
"""Hub PD bandwidth as a fraction of the guessed first flexible mode [-]."""
PD_DAMPING = 0.7
"""Damping ratio of the hub PD loop on the rigid inertia [-]."""
MULTISINE_PERIOD_S = 10.0
"""Period of the multisine [s]: its frequencies lie on a 0.1 Hz grid (the fit reads its FRF there)."""
MULTISINE_LINES = 40
"""Frequency lines of the multisine (log-spaced, fewer where the grid merges them)."""
BAND_TOP_OF_F2 = 2.0
"""Top of the multisine band over the guessed f2 (at most 0.4 of the sample rate): a lighter tip than guessed
raises f2 well above the guess (no tip: +50 % on the built-in beam)."""
SECOND_MODE_WEIGHT = 4.0
"""Amplitude of the lines from half the guessed f2 to 1.4 f2 (half that above), relative to the lower ones: the second mode's strain is
small, and its frequency (with the first) is what fixes the hub-inertia and tip-mass ratios [-]."""
DESIGN_DAMPING_FLOOR = 0.02
"""The amplitude is sized on the guess with at least this modal damping: the lines are 12 % apart, so a lightly
damped guess's resonance (which the real beam does not share) would otherwise set a needlessly small amplitude."""
ENVELOPE_USE = 0.5
"""The designed excitation reaches at most this fraction of each envelope on the guessed model [-]."""
MOVE_AMPLITUDE_OF_ENVELOPE = 0.35
"""Amplitude A of the friction moves as a fraction of the hub angle envelope [-]."""
HOLD_S = 0.5
"""Hold between two friction moves [s]."""
MIN_DURATION_S = 30.0
MAX_DURATION_S = 600.0


@dataclass(frozen=True)
class ExcitationPlan:
    """Everything the commander and the fit need to replay the experiment (SI units).

    period_s: sample period [s]. duration_s: length [s]. torque_limit_nm: drive limit [N*m].
    kp_nm_rad [N*m/rad], kd_nms_rad [N*m*s/rad]: the hub PD. angle_limit_rad, rate_limit_rad_s: the
    envelope. move_amplitude_rad, move_rates_rad_s: the friction moves. frequencies_hz,
    amplitude_nm, line_weights, phases_fit_rad, phases_validation_rad: the multisine (line i has the
    amplitude ``amplitude_nm * line_weights[i]``).
    """

    period_s: float
    duration_s: float
    torque_limit_nm: float
    kp_nm_rad: float
    kd_nms_rad: float
    angle_limit_rad: float
    rate_limit_rad_s: float
    move_amplitude_rad: float
    move_rates_rad_s: tuple[float, float]
    frequencies_hz: tuple[float, ...]
    amplitude_nm: float
    line_weights: tuple[float, ...]
    phases_fit_rad: tuple[float, ...]
    phases_validation_rad: tuple[float, ...]

    @property
    def samples(self) -> int:
        """Number of samples of the experiment."""
        return int(round(self.duration_s / self.period_s))

    @property
    def validation_start(self) -> int:
        """First sample of the held-out validation part."""
        return int(round((1.0 - VALIDATION_FRACTION) * self.samples))

    @property
    def multisine_fit_span(self) -> tuple[int, int]:
        """First and last + 1 sample of the fit part's multisine."""
        return (int(round(FRICTION_FRACTION * self.samples)), self.validation_start)

    def schedule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per sample: hub reference [rad], its rate [rad/s] and the excitation torque [N*m]."""
        n = self.samples
        t = np.arange(n) * self.period_s
        reference = np.zeros(n)
        rate = np.zeros(n)
        excitation = np.zeros(n)
        d = self.duration_s
        segments = (
            (0.0, FRICTION_FRACTION * d, "moves", 1.0),
            (FRICTION_FRACTION * d, (1.0 - VALIDATION_FRACTION) * d, "fit", 0.0),
            ((1.0 - VALIDATION_FRACTION) * d, (1.0 - 0.6 * VALIDATION_FRACTION) * d, "moves", 2.0),
            ((1.0 - 0.6 * VALIDATION_FRACTION) * d, d, "validation", 0.0),
        )
        for start_s, end_s, kind, speed in segments:
            inside = (t >= start_s) & (t < end_s)
            local = t[inside] - start_s
            if kind == "moves":
                reference[inside], rate[inside] = self._moves(local, end_s - start_s, speed)
            else:
                phases = self.phases_fit_rad if kind == "fit" else self.phases_validation_rad
                excitation[inside] = self._multisine(local, end_s - start_s, phases)
        return reference, rate, excitation

    def feedforward_nm(self) -> np.ndarray:
        """Per sample, the law's part known in advance: ``kp r + kd r' + excitation`` [N*m] (``commanded_torque_nm``)."""
        reference, rate, excitation = self.schedule()
        return self.kp_nm_rad * reference + self.kd_nms_rad * rate + excitation

    def _moves(self, t: np.ndarray, length_s: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference of the friction moves 0 -> +A -> -A (slow rate), -A -> +A -> 0 (fast rate), holds between."""
        a = self.move_amplitude_rad
        slow, fast = (r * speed for r in self.move_rates_rad_s)
        legs = [(a, slow), (-2 * a, slow), (2 * a, fast), (-a, fast)]
        knots_t, knots_r = [0.0], [0.0]
        for distance, leg_rate in legs:
            knots_t += [knots_t[-1] + HOLD_S, knots_t[-1] + HOLD_S + abs(distance) / leg_rate]
            knots_r += [knots_r[-1], knots_r[-1] + distance]
        knots = np.array(knots_t)
        if knots[-1] > length_s:
            knots *= length_s / knots[-1]
        reference = np.interp(t, knots, knots_r)
        slopes = np.diff(knots_r) / np.maximum(np.diff(knots), 1e-12)
        leg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(slopes) - 1)
        return reference, np.where(t < knots[-1], slopes[leg], 0.0)

    def _multisine(self, t: np.ndarray, length_s: float, phases: tuple[float, ...]) -> np.ndarray:
        """The multisine with ``phases``, faded in and out over 1 s (no torque step)."""
        f = np.array(self.frequencies_hz)[:, None]
        lines = np.array(self.line_weights)[:, None] * np.cos(2 * np.pi * f * t[None, :] + np.array(phases)[:, None])
        wave = self.amplitude_nm * np.sum(lines, axis=0)
        fade = np.clip(np.minimum(t, length_s - t) / 1.0, 0.0, 1.0)
        return wave * fade


def commanded_torque_nm(plan: ExcitationPlan, feedforward_nm: float, hub_angle_rad: np.ndarray,
                        hub_rate_rad_s: np.ndarray) -> np.ndarray:
    """The commander's law at one sample (arrays broadcast: one value per simulated model).

    ``kp (r - angle) + kd (r' - rate) + excitation`` as ``feedforward - kp angle - kd rate`` (the sample's
    ``ExcitationPlan.feedforward_nm``), clipped to the torque limit [N*m].
    """
    torque = feedforward_nm - plan.kp_nm_rad * hub_angle_rad - plan.kd_nms_rad * hub_rate_rad_s
    return np.minimum(np.maximum(torque, -plan.torque_limit_nm), plan.torque_limit_nm)


@dataclass
class EnvelopeGuard:
    """Latches the first sample whose hub angle or rate leaves the envelope (then the torque is zero)."""

    angle_limit_rad: float
    rate_limit_rad_s: float
    tripped_at: int | None = None
    reason: str = ""

    def check(self, k: int, hub_angle_rad: float, hub_rate_rad_s: float) -> bool:
        """True while inside the envelope (False from the first crossing on)."""
        if self.tripped_at is not None:
            return False
        if abs(hub_angle_rad) > self.angle_limit_rad:
            self.reason = f"hub angle {hub_angle_rad:+.3f} rad beyond +-{self.angle_limit_rad:g} rad"
        elif abs(hub_rate_rad_s) > self.rate_limit_rad_s:
            self.reason = f"hub rate {hub_rate_rad_s:+.3f} rad/s beyond +-{self.rate_limit_rad_s:g} rad/s"
        else:
            return True
        self.tripped_at = k
        return False


class ExcitationCommander:
    """The torque commander of the experiment: one call per sample with the measured hub angle."""

    def __init__(self, plan: ExcitationPlan) -> None:
        self.plan = plan
        self.feedforward_nm = plan.feedforward_nm()
        self.guard = EnvelopeGuard(plan.angle_limit_rad, plan.rate_limit_rad_s)
        self._previous_rad: float | None = None
        self.k = 0

    def step(self, hub_angle_rad: float) -> float:
        """The torque [N*m] for the sample whose hub angle is ``hub_angle_rad`` [rad] (0 after a trip or the end)."""
        k = self.k
        self.k += 1
        rate = 0.0 if self._previous_rad is None else (hub_angle_rad - self._previous_rad) / self.plan.period_s
        self._previous_rad = hub_angle_rad
        if k >= self.plan.samples or not self.guard.check(k, hub_angle_rad, rate):
            return 0.0
        return float(commanded_torque_nm(self.plan, float(self.feedforward_nm[k]), np.array(hub_angle_rad), np.array(rate)))


def _schroeder(count: int) -> tuple[float, ...]:
    return tuple(float(-math.pi * k * (k - 1) / count) for k in range(1, count + 1))


def design_excitation(
    guess: BeamParams,
    duration_s: float = 60.0,
    period_s: float = 0.008,
    torque_limit_nm: float = 2.0,
    angle_limit_rad: float = 1.0,
    rate_limit_rad_s: float = 4.0,
    strain_limit: float = 8e-4,
    gauge_xi: tuple[float, ...] = (0.05,),
    seed: int = 0,
) -> ExcitationPlan:
    """The experiment for a beam guessed as ``guess`` (module docstring).

    strain_limit: the gauge strain envelope [-] (the default gauge saturates at 1e-3). The multisine
    amplitude is the largest that keeps the guessed linear closed loop within ``ENVELOPE_USE`` of
    each envelope and 0.8 of the torque limit.
    """
    check_range("design_excitation", "duration_s", duration_s, MIN_DURATION_S, MAX_DURATION_S)
    check_range("design_excitation", "angle_limit_rad", angle_limit_rad, 0.05, 100.0)
    check_range("design_excitation", "rate_limit_rad_s", rate_limit_rad_s, 0.05, 1e3)
    model = build_model(guess, gauge_xi=gauge_xi)
    f_hz = model.natural_frequencies_hz
    inertia = guess.rigid_inertia_kgm2
    omega_c = 2 * math.pi * PD_BANDWIDTH_OF_F1 * float(f_hz[0])
    kp = inertia * omega_c**2 / guess.gear_ratio
    kd = 2 * PD_DAMPING * inertia * omega_c / guess.gear_ratio
    top_hz = BAND_TOP_OF_F2 * float(f_hz[1]) if len(f_hz) > 1 else 3.0 * float(f_hz[0])
    top_hz = min(top_hz, 0.4 / period_s)
    low_hz = max(0.5 * omega_c / (2 * math.pi), 2.0 / MULTISINE_PERIOD_S)
    grid = np.unique(np.round(np.geomspace(low_hz, top_hz, MULTISINE_LINES) * MULTISINE_PERIOD_S)) / MULTISINE_PERIOD_S
    frequencies = tuple(float(f) for f in grid)
    split_hz = 0.5 * float(f_hz[1]) if len(f_hz) > 1 else 1.5 * float(f_hz[0])
    guess_f2_hz = float(f_hz[1]) if len(f_hz) > 1 else top_hz
    weights = tuple(1.0 if f < split_hz else SECOND_MODE_WEIGHT if f <= 1.4 * guess_f2_hz else SECOND_MODE_WEIGHT / 2
                    for f in frequencies)
    rng = np.random.default_rng(seed)
    validation = tuple(float(p) for p in rng.uniform(0.0, 2 * math.pi, len(frequencies)))
    move = angle_limit_rad * MOVE_AMPLITUDE_OF_ENVELOPE
    move_time_s = FRICTION_FRACTION * duration_s - 4 * HOLD_S
    slow = (3 * move + 1.5 * move) / move_time_s  # 3A at the slow rate, 3A at twice it
    plan = ExcitationPlan(period_s, duration_s, torque_limit_nm, kp, kd, angle_limit_rad, rate_limit_rad_s, move,
                          (slow, 2 * slow), frequencies, 1.0, weights, _schroeder(len(frequencies)), validation)
    damped = replace(guess, modal_damping=tuple(max(z, DESIGN_DAMPING_FLOOR) for z in guess.damping_ratios))
    fastest = float(np.max(np.abs(plan.schedule()[1])))
    if fastest > ENVELOPE_USE * rate_limit_rad_s:  # every move within half the rate envelope: shorter moves
        shrink = ENVELOPE_USE * rate_limit_rad_s / fastest
        move, slow = move * shrink, slow * shrink
        plan = replace(plan, move_amplitude_rad=move, move_rates_rad_s=(slow, 2 * slow))
    peaks = _linear_peaks(plan, build_model(damped, gauge_xi=gauge_xi))
    amplitude = min(ENVELOPE_USE * angle_limit_rad / peaks[0], ENVELOPE_USE * rate_limit_rad_s / peaks[1],
                    ENVELOPE_USE * strain_limit / peaks[2], 0.8 * torque_limit_nm / peaks[3])
    return ExcitationPlan(period_s, duration_s, torque_limit_nm, kp, kd, angle_limit_rad, rate_limit_rad_s, move,
                          (slow, 2 * slow), frequencies, float(amplitude), weights, plan.phases_fit_rad, validation)


def _linear_peaks(plan: ExcitationPlan, model: FlexibleLinkModel) -> tuple[float, float, float, float]:
    """Peak |hub angle|, |hub rate|, |strain|, |torque| of the guessed linear closed loop per N*m of line amplitude
    (multisine parts only, no moves)."""
    ss = model.ss
    n = ss.n_states
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n:] = ss.a, ss.b
    m = expm(block * plan.period_s)
    phi, gamma = m[:n, :n], m[:n, n]
    hub = ss.c[ss.output_index("hub_angle_rad")]
    strain = ss.c[[i for i, name in enumerate(ss.output_names) if name.startswith("strain_")]]
    _, _, excitation = plan.schedule()
    x = np.zeros(n)
    previous = 0.0
    peaks = np.zeros(4)
    for k in range(plan.samples):
        angle = float(hub @ x)
        rate = (angle - previous) / plan.period_s
        previous = angle
        torque = -plan.kp_nm_rad * angle - plan.kd_nms_rad * rate + excitation[k]
        peaks = np.maximum(peaks, (abs(angle), abs(rate), float(np.max(np.abs(strain @ x))), abs(torque)))
        x = phi @ x + gamma * torque
    return tuple(float(max(p, 1e-12)) for p in peaks)
