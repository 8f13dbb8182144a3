"""Drive-side stop functions in the IEC 61800-5-2 sense, executed on the drive's own hub encoder.

A drive stops the hub with what it measures itself: the hub encoder angle (quantised as the
plant's encoder, ``flexsim.sensors.HubEncoder``) and a velocity estimated from it. It never sees
the simulator's truth. ``DriveStop`` runs once per drive period, pure and deterministic:

- ``StopFunction.STO`` (safe torque off): zero torque from the call on. The hub coasts.
- ``StopFunction.SS1`` (safe stop 1): the hub velocity reference ramps from the velocity measured at
  the start to 0 at ``deceleration_rad_s2``; a PI velocity loop on the encoder follows it with
  ``|torque| <= torque_limit_nm``; once the hub is at standstill, STO.
- ``StopFunction.SS2`` (safe stop 2): the same ramp, then a standstill hold (IEC's safe operating
  stop: torque stays on, the same loop holds the encoder angle where standstill was reached).

The velocity loop: ``torque = Kv * (v_ref - v_est) + Kp * (theta_ref - theta_enc)``, clamped to
the limit, where ``theta_ref`` is the integral of ``v_ref`` from the encoder angle at the start
(so the position term is the integral part of a PI velocity loop; at standstill ``v_ref = 0`` and
the same loop is a position hold) and ``v_est`` the encoder difference over one period. The
velocity at the start (the ramp's first value) is the encoder difference over the last
``START_WINDOW_PERIODS`` periods: call ``observe`` every period while no stop is active.

Standstill: the ramp has ended and over the last ``standstill_window_s`` the encoder angle stayed
within ``standstill_rad_s * standstill_window_s`` (max - min). With a 16384-count encoder at 8 ms
one count per period is 0.048 rad/s, so a single-period difference cannot resolve 0.01 rad/s; over
0.25 s the band of 0.0025 rad is 6 counts, and a hub still swinging with the beam's first mode
(0.45-0.7 s period) leaves it.

Defaults (``StopSettings()``), chosen for the default beam (``flexsim.params.BeamParams()``: hub
0.01 kg m^2, arm 0.0192 kg m^2 rigid, undamped flexible modes at 2.20 and 23.3 Hz; 2 N*m actuator,
8 ms period). Hub feedback is collocated, so it damps the first mode too, but only so much: the
root locus of the sampled loop (encoder difference, zero-order hold) gives the slowest low-frequency
closed-loop pair its fastest decay, 4.4 1/s, at Kv = 0.16-0.18 N*m s/rad and Kp = 0.6-0.8 N*m/rad
(larger gains clamp the hub and leave the first mode undamped; the 23 Hz mode then rings the hub
through the loop's delay). The stop time from full speed is set by that decay, not by the ramp.

- ``deceleration_rad_s2 = 8``: from 2 rad/s (about the fastest the default loop turns the hub) the
  ramp lasts 0.25 s and needs 0.15 N*m on the rigid arm.
- ``shaper_hz = 2.2``: the ramp is shaped by a zero-vibration shaper (two half steps, half a
  period of the beam's free first mode apart), as a drive's vibration-suppression filter does.
  Measured (|hub rate| < 0.01 rad/s from truth): from a rigid 2 rad/s motion it costs time (1.49 s
  against 1.23 s unshaped), but from the default closed loop's full speed, the beam deflected by the
  2 N*m step (``benchmarks/bench_stops.py``), the worst stop is 1.61 s shaped against 1.89 s unshaped.
- ``velocity_gain_nm_s_per_rad = 0.16``, ``position_gain_nm_per_rad = 0.6``: the root-locus optimum
  above; one count of velocity quantisation is 0.008 N*m of torque dither at standstill.
- ``torque_limit_nm = 1.0``: half the actuator limit; a stop from 2 rad/s peaks at 0.14 N*m.
- ``standstill_rad_s = 0.01``, ``standstill_window_s = 0.25`` (see above).

SS1 on the undamped, frictionless default beam does not keep the hub still: at STO the momentum of
the still-ringing beam carries the whole arm away (measured: 0.01-0.02 rad in the 2 s after the
stop, |hub rate| up to 0.014 rad/s). The flexlink plant therefore stops with SS2 (``docs/safety.md``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

from flexsim.validate import check_range

START_WINDOW_PERIODS = 4
"""Periods over which the velocity at the start of a stop is estimated from the encoder."""


class StopFunction(IntEnum):
    """The stop functions of IEC 61800-5-2 a drive executes (values as the flexlink DBC's StopRequest)."""

    NONE = 0
    STO = 1
    SS1 = 2
    SS2 = 3


@dataclass(frozen=True)
class StopSettings:
    """How a drive executes SS1/SS2 (SI units; see the module docstring for the default values' reasons).

    deceleration_rad_s2: the velocity reference's ramp to zero [rad/s^2].
    torque_limit_nm: |torque| the stop may command [N*m].
    velocity_gain_nm_s_per_rad: Kv of the velocity loop [N*m s/rad].
    position_gain_nm_per_rad: Kp, the integral part of the velocity loop and the hold's stiffness [N*m/rad].
    standstill_rad_s: the hub is at standstill when the encoder stays within this times the window [rad/s].
    standstill_window_s: that window [s].
    shaper_hz: frequency of the zero-vibration shaper on the ramp [Hz] (0: an unshaped ramp).
    """

    deceleration_rad_s2: float = 8.0
    torque_limit_nm: float = 1.0
    velocity_gain_nm_s_per_rad: float = 0.16
    position_gain_nm_per_rad: float = 0.6
    standstill_rad_s: float = 0.01
    standstill_window_s: float = 0.25
    shaper_hz: float = 2.2

    def __post_init__(self) -> None:
        check_range("StopSettings", "deceleration_rad_s2", self.deceleration_rad_s2, 1e-3, 1e5)
        check_range("StopSettings", "torque_limit_nm", self.torque_limit_nm, 1e-6, 1e4)
        check_range("StopSettings", "velocity_gain_nm_s_per_rad", self.velocity_gain_nm_s_per_rad, 0.0, 1e3)
        check_range("StopSettings", "position_gain_nm_per_rad", self.position_gain_nm_per_rad, 0.0, 1e5)
        check_range("StopSettings", "standstill_rad_s", self.standstill_rad_s, 1e-6, 1e3)
        check_range("StopSettings", "standstill_window_s", self.standstill_window_s, 1e-4, 10.0)
        check_range("StopSettings", "shaper_hz", self.shaper_hz, 0.0, 1e3)


class DriveStop:
    """Executes one stop function per period on the drive's encoder angle (see the module docstring).

    period_s: the drive's period [s]; every ``observe``/``torque_nm`` call is one period.
    Stats: ``function`` (the stop under way, NONE before a start), ``started_at_s`` [s],
    ``start_velocity_rad_s`` (encoder estimate at the start) [rad/s], ``standstill_at_s`` [s] (None
    until standstill), ``standstill_angle_rad`` (encoder angle there) [rad].
    """

    def __init__(self, period_s: float, settings: StopSettings | None = None) -> None:
        check_range("DriveStop", "period_s", period_s, 1e-5, 1.0)
        self.period_s = float(period_s)
        self.settings = StopSettings() if settings is None else settings
        self._window = max(START_WINDOW_PERIODS, math.ceil(self.settings.standstill_window_s / period_s - 1e-9))
        self._angles: deque[float] = deque(maxlen=self._window + 1)
        self.function = StopFunction.NONE
        self.started_at_s: float | None = None
        self.start_velocity_rad_s = 0.0
        self.standstill_at_s: float | None = None
        self.standstill_angle_rad: float | None = None
        self._start_angle_rad = 0.0
        self._hold_rad: float | None = None

    @property
    def active(self) -> bool:
        """True from ``start`` until ``reset`` (an STO is active too: it commands zero)."""
        return self.function != StopFunction.NONE

    @property
    def at_standstill(self) -> bool:
        """True once the stop reached standstill (an STO: never judged, always False)."""
        return self.standstill_at_s is not None

    @property
    def torque_off(self) -> bool:
        """True when the stop commands zero torque: STO, or SS1 after standstill."""
        return self.function == StopFunction.STO or (self.function == StopFunction.SS1 and self.at_standstill)

    def observe(self, hub_angle_rad: float) -> None:
        """Record the encoder angle [rad] of a period without a stop (the start's velocity comes from these)."""
        self._angles.append(float(hub_angle_rad))

    def reset(self) -> None:
        """End the stop (the drive re-enabled): NONE again, the encoder history kept, the stats cleared."""
        self.function = StopFunction.NONE
        self.started_at_s = self.standstill_at_s = self.standstill_angle_rad = None
        self.start_velocity_rad_s = 0.0
        self._hold_rad = None

    def start(self, function: StopFunction, hub_angle_rad: float, time_s: float) -> None:
        """Begin ``function`` at ``time_s`` [s] with the encoder at ``hub_angle_rad`` [rad] (no effect while a stop
        is active, except that an STO overrides a running SS1/SS2)."""
        function = StopFunction(function)
        if function == StopFunction.NONE:
            raise ValueError("DriveStop.start: function = NONE is not a stop; allowed STO, SS1, SS2")
        if self.active and not (function == StopFunction.STO and self.function != StopFunction.STO):
            return
        if not self.active:
            self.started_at_s = float(time_s)
            self.start_velocity_rad_s = self._mean_velocity_rad_s(hub_angle_rad, START_WINDOW_PERIODS)
            self._start_angle_rad = float(hub_angle_rad)
        self.function = function

    def torque_nm(self, hub_angle_rad: float, time_s: float) -> float:
        """The torque [N*m] to hold over the period starting at ``time_s`` [s] with the encoder at ``hub_angle_rad``."""
        velocity_rad_s = self._mean_velocity_rad_s(hub_angle_rad, 1)
        self._angles.append(float(hub_angle_rad))
        if self.function in (StopFunction.NONE, StopFunction.STO):
            return 0.0
        reference_rad, reference_rad_s = self._reference(time_s - self.started_at_s)
        if not self.at_standstill and reference_rad_s == 0.0:
            if self._still():
                self.standstill_at_s = float(time_s)
                self.standstill_angle_rad = self._hold_rad = float(hub_angle_rad)
        if self.torque_off:
            return 0.0
        if self._hold_rad is not None:
            reference_rad = self._hold_rad
        s = self.settings
        torque = s.velocity_gain_nm_s_per_rad * (reference_rad_s - velocity_rad_s) + s.position_gain_nm_per_rad * (
            reference_rad - hub_angle_rad)
        return min(max(torque, -s.torque_limit_nm), s.torque_limit_nm)

    def _reference(self, elapsed_s: float) -> tuple[float, float]:
        """(angle [rad], velocity [rad/s]) of the shaped ramp ``elapsed_s`` [s] after the start."""
        if self.settings.shaper_hz == 0.0:
            return self._ramp(elapsed_s)
        delay_s = 0.5 / self.settings.shaper_hz
        (a0, v0), (a1, v1) = self._ramp(elapsed_s), self._ramp(elapsed_s - delay_s)
        return 0.5 * (a0 + a1), 0.5 * (v0 + v1)

    def _ramp(self, elapsed_s: float) -> tuple[float, float]:
        """(angle [rad], velocity [rad/s]) of the ramp ``elapsed_s`` [s] after the start (before it: constant velocity)."""
        v0, a = self.start_velocity_rad_s, self.settings.deceleration_rad_s2
        ramp_s = abs(v0) / a
        if elapsed_s < 0.0:
            return self._start_angle_rad + v0 * elapsed_s, v0
        tau = min(elapsed_s, ramp_s)
        direction = math.copysign(1.0, v0)
        angle = self._start_angle_rad + v0 * tau - direction * a * tau * tau / 2.0
        return angle, (v0 - direction * a * tau) if elapsed_s < ramp_s else 0.0

    def _still(self) -> bool:
        """True when the encoder history spans the whole window and stayed within the standstill band."""
        if len(self._angles) < self._window + 1:
            return False
        band_rad = self.settings.standstill_rad_s * self._window * self.period_s
        return max(self._angles) - min(self._angles) <= band_rad

    def _mean_velocity_rad_s(self, hub_angle_rad: float, periods: int) -> float:
        """Mean encoder velocity [rad/s] over the last ``periods`` (fewer when the history is shorter; 0 without one)."""
        history = self._angles
        if not history:
            return 0.0
        back = min(periods, len(history))
        return (float(hub_angle_rad) - history[-back]) / (back * self.period_s)
