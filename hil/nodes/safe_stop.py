"""The plant's (drive's) stop reactions: ``flexsim.stop_functions.DriveStop`` on the plant's own encoder, with
a truth record of every stop for the summary.

``SafeStop`` serves ``PlantNode`` and the emulated drives built on it. Per period the node calls
``torque_nm(sample)``: None while no stop is active (the encoder angle is recorded, so a stop knows the
speed it starts from), else the stop's torque [N*m] for the period, computed from the encoder counts of
``sample`` only. ``start(cause, function, sample)`` begins a stop (an STO overrides a running SS1/SS2;
any other start while a stop runs is counted under its cause and changes nothing); ``end()`` ends it
(the drive re-enabled). An encoder dropout during a stop is an STO: without its encoder the drive
cannot brake (cause ``encoder_lost``).

Each stop's ``StopRecord`` is judged from the plant's truth (``SensorSample.state``, never seen by the
drive): the hub speed at the fault, the time after which |hub rate| stayed below ``STANDSTILL_RAD_S``
(below one encoder count per period, so it cannot be judged from the encoder; ``standstill_s``), the same
for the hub rate averaged over ``MEAN_WINDOW_S`` (``settled_s``), the hub angle travelled from the fault to
that settled standstill, how far the hub moved after it (``drift_rad``) over how long (``held_s``), and the
hub angle travelled from the fault to the last sample watched (``travel_rad``, ``watched_s``: a coast's distance).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from flexsim.stop_functions import DriveStop, StopFunction, StopSettings
from hil.core.plant import Plant, SensorSample

STANDSTILL_RAD_S = 0.01
"""|hub rate| [rad/s] (plant truth) below which the hub is at standstill."""
MEAN_WINDOW_S = 0.1
"""Window [s] of the mean hub rate of ``StopRecord.settled_s``: the undamped beam's second mode (23 Hz on the default
beam) rings the hub at a fraction of an encoder count, which the instantaneous rate shows and this mean does not."""
CAUSES = ("watchdog", "conflict", "unauthenticated", "controller_fault", "host_disable", "controller_request", "end_of_run",
          "encoder_lost", "drive")
"""Why a stop started: the plant's torque watchdog, a second sender on TorqueCommand, a TorqueCommand whose
authenticator is missing or bad (protocol version 5), the controller's
stop request in FAULT / in INIT or READY (the host's disable) / in RUN, the end of the run, the encoder lost
during a stop, a drive profile's own reaction (an emulated drive's quick stop)."""


@dataclass
class StopRecord:
    """One stop judged from the plant's truth (see the module docstring; angles [rad], rates [rad/s], times [s])."""

    cause: str
    function: str
    started_at_s: float
    hub_rate_at_fault_rad_s: float
    hub_angle_at_fault_rad: float
    period_s: float
    ended_at_s: float | None = None
    drive_standstill_s: float | None = None
    _last_moving_s: float | None = None
    _last_unsettled_s: float | None = None
    _last_s: float = 0.0
    _last_angle_rad: float = 0.0
    _still: bool = False
    _window: deque[float] = field(default_factory=deque)
    _settled: tuple[float, float, float] | None = None
    """(first, lowest, highest) hub angle [rad] since the mean rate last exceeded the threshold."""

    def observe(self, time_s: float, hub_angle_rad: float, hub_rate_rad_s: float) -> None:
        """The truth at one sample of the stop."""
        self._last_s, self._last_angle_rad = time_s, hub_angle_rad
        self._window.append(hub_angle_rad)
        periods = max(1, round(MEAN_WINDOW_S / self.period_s))
        if len(self._window) > periods + 1:
            self._window.popleft()
        if len(self._window) <= periods or abs(self._window[-1] - self._window[0]) >= STANDSTILL_RAD_S * periods * self.period_s:
            self._last_unsettled_s, self._settled = time_s, None
        elif self._settled is None:
            self._settled = (hub_angle_rad, hub_angle_rad, hub_angle_rad)
        else:
            first, low, high = self._settled
            self._settled = (first, min(low, hub_angle_rad), max(high, hub_angle_rad))
        self._still = abs(hub_rate_rad_s) < STANDSTILL_RAD_S
        if not self._still:
            self._last_moving_s = time_s

    @property
    def standstill_s(self) -> float | None:
        """Time from the fault after which |hub rate| stayed below ``STANDSTILL_RAD_S`` (None: moving at the last sample)."""
        if not self._still:
            return None
        if self._last_moving_s is None:
            return 0.0
        return self._last_moving_s + self.period_s - self.started_at_s

    @property
    def settled_s(self) -> float | None:
        """Time from the fault after which the ``MEAN_WINDOW_S`` mean |hub rate| stayed below ``STANDSTILL_RAD_S``
        (the window's end; None: not settled at the last sample)."""
        if self._last_unsettled_s is None or self._last_unsettled_s >= self._last_s:
            return None
        return self._last_unsettled_s + self.period_s - self.started_at_s

    def as_dict(self) -> dict[str, object]:
        """The record for the plant summary."""
        settled = self._settled
        return {
            "cause": self.cause, "function": self.function, "started_at_s": self.started_at_s,
            "hub_rate_at_fault_rad_s": self.hub_rate_at_fault_rad_s, "standstill_s": self.standstill_s,
            "settled_s": self.settled_s,
            "stopping_angle_rad": None if not settled else settled[0] - self.hub_angle_at_fault_rad,
            "held_s": None if not settled else self._last_s - self.started_at_s - self.settled_s,
            "drift_rad": None if not settled else settled[2] - settled[1],
            "travel_rad": self._last_angle_rad - self.hub_angle_at_fault_rad, "watched_s": self._last_s - self.started_at_s,
            "drive_standstill_s": self.drive_standstill_s, "ended_at_s": self.ended_at_s,
        }


class SafeStop:
    """The stop executor of one plant (see the module docstring)."""

    def __init__(self, plant: Plant, settings: StopSettings | None = None) -> None:
        self.plant = plant
        self.drive = DriveStop(plant.config.period_s, settings)
        self.records: list[StopRecord] = []
        self.requests: dict[str, int] = {}
        self._hub_rate_row = plant.model.hub_row
        self._size = plant.model.ss.n_states // 2

    @property
    def active(self) -> bool:
        """True while a stop runs (until ``end``)."""
        return self.drive.active

    @property
    def cause(self) -> str | None:
        """The cause of the stop under way (None: none)."""
        return self.records[-1].cause if self.active else None

    def encoder_rad(self, sample: SensorSample) -> float | None:
        """The hub angle [rad] the drive reads from ``sample``'s encoder counts (None: dropout)."""
        counts = sample.encoder_counts
        return None if counts is None else counts * self.plant.encoder.rad_per_count

    def hub_rate_rad_s(self, sample: SensorSample) -> float:
        """The true hub rate [rad/s] at ``sample`` (for the record only)."""
        return float(self._hub_rate_row @ sample.state[self._size:])

    def start(self, cause: str, function: StopFunction, sample: SensorSample) -> bool:
        """Begin ``function`` for ``cause`` at ``sample``; True when a stop started (or an STO overrode one)."""
        if cause not in CAUSES:
            raise ValueError(f"SafeStop.start: cause = {cause!r} is not allowed; choose one of {', '.join(CAUSES)}")
        self.requests[cause] = self.requests.get(cause, 0) + 1
        function = StopFunction(function)
        overrides = self.active and function == StopFunction.STO and self.drive.function != StopFunction.STO
        if self.active and not overrides:
            return False
        angle = self.encoder_rad(sample)
        if angle is None and function != StopFunction.STO:
            cause, function = "encoder_lost", StopFunction.STO
        if overrides:
            self.records[-1].function = f"{self.records[-1].function}+STO"
        else:
            self.records.append(StopRecord(cause, function.name, sample.time_s, self.hub_rate_rad_s(sample),
                                           sample.hub_angle_rad, self.plant.config.period_s))
        self.drive.start(function, 0.0 if angle is None else angle, sample.time_s)
        return True

    def end(self, time_s: float) -> None:
        """The drive re-enabled at ``time_s`` [s]: the stop ends, its record closes."""
        if self.active:
            self.records[-1].ended_at_s = time_s
        self.drive.reset()

    def torque_nm(self, sample: SensorSample) -> float | None:
        """The stop's torque [N*m] over the period of ``sample`` (None: no stop, the caller's command applies)."""
        angle = self.encoder_rad(sample)
        if not self.active:
            if angle is not None:
                self.drive.observe(angle)
            return None
        if angle is None:
            self.start("encoder_lost", StopFunction.STO, sample)
        torque = self.drive.torque_nm(0.0 if angle is None else angle, sample.time_s)
        record = self.records[-1]
        record.observe(sample.time_s, sample.hub_angle_rad, self.hub_rate_rad_s(sample))
        if self.drive.standstill_at_s is not None and record.drive_standstill_s is None:
            record.drive_standstill_s = self.drive.standstill_at_s - record.started_at_s
        return torque

    def summary(self) -> dict[str, object]:
        """Stops started, start requests per cause and every record."""
        return {"stops": len(self.records), "stop_requests": dict(self.requests),
                "stop_records": [r.as_dict() for r in self.records]}


def q15_of(torque_nm: float, torque_limit_nm: float) -> int:
    """The Q15 fraction of ``torque_limit_nm`` closest to ``torque_nm`` (saturated), for the step log."""
    return int(np.clip(math.floor(torque_nm / torque_limit_nm * 32768 + 0.5), -32768, 32767))
