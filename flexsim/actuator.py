"""Actuator emulation: the motor drive between the torque command and the torque on the hub.

Per control period the command goes through, in order: quantisation to ``resolution_nm``
(round to nearest), the torque limit (``torque_limit_nm``, lowered while a "saturation" fault is
active), a transport delay of ``delay_periods`` whole periods, and the current loop modelled as a
first-order lag with time constant ``lag_s``, and the torque constant: the delivered torque is
``torque_constant_scale`` times the commanded one (the motor's real torque constant over the one
the drive assumes; the limit acts on the command, as a drive limits its current).

``apply`` returns one number per period: the *average* of the lagged torque over the period, which
the plant then holds (zero-order hold). The average carries the period's exact torque impulse, so
the rigid-body velocity at every period boundary is exact; only the shape of the torque inside a
period is lost (an error in the angles of order ``lag_s * period_s * torque step / inertia``,
none when ``lag_s = 0``). The default actuator is ideal: no lag, no quantisation, no delay, just
the limit, with the exact torque constant (``torque_constant_scale = 1.0``).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Sequence

from flexsim.faults import ActuatorFaults, Fault
from flexsim.validate import check_range

TORQUE_CONSTANT_SCALE_RANGE = (0.5, 2.0)
"""Allowed ``|torque_constant_scale|`` (delivered / commanded torque) [-]; negative: a reversed torque sign (motor
phases or the drive's direction swapped)."""


class Actuator:
    """Torque limit, command quantisation, transport delay and first-order current-loop lag.

    torque_limit_nm: |torque| limit [N*m]. lag_s: current-loop time constant [s] (0: none).
    resolution_nm: command step [N*m] (0: continuous). delay_periods: whole periods of
    transport delay. period_s: control period [s]. faults: "saturation" faults.
    torque_constant_scale: delivered / commanded torque [-] (1.0: the exact torque constant; negative: the
    torque sign reversed).
    """

    def __init__(
        self,
        torque_limit_nm: float = 0.5,
        lag_s: float = 0.0,
        resolution_nm: float = 0.0,
        delay_periods: int = 0,
        period_s: float = 0.008,
        faults: Sequence[Fault] = (),
        torque_constant_scale: float = 1.0,
    ) -> None:
        check_range("Actuator", "torque_limit_nm", torque_limit_nm, 1e-6, 1e4)
        check_range("Actuator", "period_s", period_s, 1e-5, 1.0)
        check_range("Actuator", "lag_s", lag_s, 0.0, 10.0)
        check_range("Actuator", "resolution_nm", resolution_nm, 0.0, torque_limit_nm)
        if isinstance(delay_periods, bool) or not isinstance(delay_periods, int) or not 0 <= delay_periods <= 1000:
            raise ValueError(f"Actuator.delay_periods = {delay_periods!r} is not allowed; allowed an integer 0 <= delay_periods <= 1000")
        low, high = TORQUE_CONSTANT_SCALE_RANGE
        check_range("Actuator", "torque_constant_scale", torque_constant_scale, -high, high)
        if abs(torque_constant_scale) < low:
            raise ValueError(f"Actuator.torque_constant_scale = {torque_constant_scale!r} is out of range; allowed "
                             f"{low} <= |torque_constant_scale| <= {high} (negative: a reversed torque sign)")
        self.torque_limit_nm = float(torque_limit_nm)
        self.torque_constant_scale = float(torque_constant_scale)
        self.lag_s = float(lag_s)
        self.resolution_nm = float(resolution_nm)
        self.delay_periods = delay_periods
        self.period_s = float(period_s)
        self._faults = ActuatorFaults(faults)
        self._decay = math.exp(-period_s / lag_s) if lag_s > 0.0 else 0.0
        self.reset()

    def reset(self) -> None:
        """Zero torque, an empty (zero-filled) delay line and the period counter back to 0."""
        self._pipeline: deque[float] = deque([0.0] * self.delay_periods)
        self._torque_nm = 0.0
        self._periods = 0

    def apply(self, command_nm: float, time_s: float | None = None) -> float:
        """The torque [N*m] held on the hub over the next period for ``command_nm`` [N*m].

        ``time_s`` [s] selects active faults; by default it is ``periods applied * period_s``.
        """
        if isinstance(command_nm, bool) or not isinstance(command_nm, (int, float)) or not math.isfinite(command_nm):
            raise ValueError(f"Actuator.apply: command_nm = {command_nm!r} is not a finite number")
        now_s = self._periods * self.period_s if time_s is None else time_s
        self._periods += 1
        target_nm = command_nm
        if self.resolution_nm > 0.0:
            target_nm = round(target_nm / self.resolution_nm) * self.resolution_nm
        limit_nm = self._faults.torque_limit_nm(now_s, self.torque_limit_nm)
        target_nm = min(max(target_nm, -limit_nm), limit_nm)
        self._pipeline.append(target_nm)
        target_nm = self._pipeline.popleft()
        target_nm *= self.torque_constant_scale
        if self.lag_s == 0.0:
            self._torque_nm = target_nm
            return target_nm
        start_nm = self._torque_nm
        self._torque_nm = target_nm + (start_nm - target_nm) * self._decay
        return target_nm + (start_nm - target_nm) * self.lag_s / self.period_s * (1.0 - self._decay)
