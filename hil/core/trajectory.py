"""What a loop records and the unit conversions both loop sides share.

``Trajectory`` is one row per control period (the in-process loop and the HIL report fill it);
``setpoint_counts`` turns a tip angle into the encoder counts the host sends; ``torque_nm_of``
turns a Q15 ``Command`` into N*m. The plant node and the in-process loop use the same two
conversions, so a lock-step HIL run reproduces the in-process loop bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.fixed import Q15_ONE
from firmware_model.interface import Command


def setpoint_counts(angle_rad: float, counts_per_rev: int) -> int:
    """Desired tip angle [rad] as the nearest encoder count (what the host sends)."""
    return math.floor(angle_rad * counts_per_rev / (2.0 * math.pi) + 0.5)


def torque_nm_of(command: Command, torque_limit_nm: float) -> float:
    """The torque [N*m] a Q15 command asks for."""
    return command.torque_q15 / Q15_ONE * torque_limit_nm


@dataclass
class Trajectory:
    """One row per control period: what the plant did, what the controller saw and said.

    Angles in rad, torques in N*m, codes as integers; ``telemetry`` holds one dict per period
    (``Controller.telemetry()``) when recorded.
    """

    time_s: list[float] = field(default_factory=list)
    reference_rad: list[float] = field(default_factory=list)
    hub_rad: list[float] = field(default_factory=list)
    tip_rad: list[float] = field(default_factory=list)
    torque_q15: list[int] = field(default_factory=list)
    applied_torque_nm: list[float] = field(default_factory=list)
    encoder_counts: list[int | None] = field(default_factory=list)
    strain_adc: list[tuple[int | None, ...]] = field(default_factory=list)
    state: list[int] = field(default_factory=list)
    telemetry: list[dict] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        """A recorded column as a float array."""
        return np.asarray(getattr(self, name), dtype=float)
