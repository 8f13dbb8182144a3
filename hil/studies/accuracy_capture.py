"""Fixed point vs float on a real capture: both controllers on a run's recorded sensor stream.

``capture_comparison(config, weights, calls)`` builds a fresh ``FixedController`` and its float64
twin ``FloatController`` of the run's configuration from the same initial weights and makes on
both, in order, every call the run's controller node made (``calls``: ``(name, args)``, as
``hil.logs.sensor_stream`` records them from a HIL or deploy MCAP: ``step`` with each recorded
``Measurement``, and enable, disable, learning on/off, resets, parameter writes, sensor timeouts),
learning as the run learned. The difference fixed - float of each step's Q15 torque command is
reported like the accuracy report's open loop (``hil.studies.accuracy_compare``): in LSB
(1 LSB = torque limit / 32768) and in N*m, max and RMS, with the largest weight difference at the
end; and how often the two commanded different states (a safety reaction one twin took and the
other did not).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.weights import Weights
from hil.core.trajectory import Q15_ONE
from hil.studies.accuracy_compare import ErrorStats, weight_vector


@dataclass(frozen=True)
class CaptureComparison:
    """Fixed minus float on one recorded sensor stream.

    torque_diff_lsb: per step, LSB of the Q15 command. torque_lsb / torque_nm: its statistics in LSB and N*m.
    state_differences: steps whose commanded controller state differed. weight_diff_max: largest
    |fixed - float| weight at the end. learning: whether the run started with learning on.
    """

    steps: int
    learning: bool
    torque_diff_lsb: np.ndarray
    torque_lsb: ErrorStats
    torque_nm: ErrorStats
    state_differences: int
    weight_diff_max: float


def capture_comparison(config: ControllerConfig, weights: Weights, calls: Sequence[tuple[str, tuple[Any, ...]]]
                       ) -> CaptureComparison:
    """Both twins through ``calls`` (module docstring); ``ValueError`` for a stream without a step."""
    fixed, floating = FixedController(config, weights.copy()), FloatController(config, weights.copy())
    diffs, state_differences = [], 0
    for name, args in calls:
        if name == "step":
            fixed_command, float_command = fixed.step(*args), floating.step(*args)
            diffs.append(fixed_command.torque_q15 - float_command.torque_q15)
            state_differences += fixed_command.state != float_command.state
        else:
            getattr(fixed, name)(*args)
            getattr(floating, name)(*args)
    if not diffs:
        raise ValueError("the recorded sensor stream has no step: nothing to compare")
    diff = np.array(diffs, dtype=np.int64)
    lsb_nm = config.torque_limit_nm / Q15_ONE
    return CaptureComparison(
        steps=len(diff), learning=bool(config.learning_enabled), torque_diff_lsb=diff,
        torque_lsb=ErrorStats.of(diff), torque_nm=ErrorStats.of(diff * lsb_nm), state_differences=state_differences,
        weight_diff_max=float(np.max(np.abs(weight_vector(fixed.weights) - weight_vector(floating.weights)))),
    )
