"""The structs at the edge of the MCU: what the control task receives and what it returns.

Both controllers (float reference and fixed-point firmware) consume the same integer
``Measurement`` — exactly what arrives from the drive's peripherals or over CAN — and
return the same integer ``Command``. That makes float and fixed comparable on identical
inputs and lets the HIL carry them over CAN without conversion.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol


class ControllerState(IntEnum):
    """Firmware state machine. Torque is forced to zero in every state but RUN."""

    INIT = 0   # constructed, weights loaded, not yet armed
    READY = 1  # armed, estimators running, torque zero, waiting for enable
    RUN = 2    # closed-loop control (and learning, unless frozen)
    FAULT = 3  # latched fault (sensor timeout, checksum mismatch, ...); needs reset


class FaultCode(IntEnum):
    """Why the controller is in FAULT (0 when it is not)."""

    NONE = 0
    SENSOR_TIMEOUT = 1
    WEIGHT_CHECKSUM = 2
    NUMERIC = 3  # non-finite value (float twin) or persistent saturation
    ENVELOPE = 4  # hub angle, estimated hub velocity or a strain outside the configured motion envelope


@dataclass(slots=True)
class Measurement:
    """One sample of the drive's sensors, in raw integer units.

    encoder_counts: hub encoder position, signed, accumulated counts (int32 on the wire);
        the controller turns it into radians with ``ControllerConfig.encoder_counts_per_rev``.
    strain_adc: one signed ADC reading per strain gauge (int16, two's complement, counts).
    setpoint_counts: desired tip angle expressed in encoder counts (int32); the host sends it.
    tip_truth_counts: true tip angle in encoder counts — simulation only, read solely when
        ``ControllerConfig.tip_source == "truth"``; a drive never has it.
    """

    encoder_counts: int
    strain_adc: tuple[int, ...]
    setpoint_counts: int
    tip_truth_counts: int | None = None


@dataclass(slots=True)
class Command:
    """The control task's output for one sample.

    torque_q15: torque command as a Q15 fraction of ``ControllerConfig.torque_limit_nm``
        (int16 range, -32768..32767); zero outside RUN.
    state: controller state after this step.
    """

    torque_q15: int
    state: ControllerState


class Controller(Protocol):
    """What the closed loop, the HIL controller node and the reports need from a controller."""

    def step(self, measurement: Measurement) -> Command:
        """Run one sample period: estimate, learn (if enabled), compute the torque command."""

    def enable(self) -> None:
        """READY -> RUN (arms READY first when still in INIT)."""

    def disable(self) -> None:
        """RUN -> READY, torque zero."""

    def reset(self) -> None:
        """Clear a FAULT and the estimator state; back to READY. Weights are kept."""

    def on_sensor_timeout(self) -> None:
        """The sensor frame did not arrive within the timeout: latch FAULT, torque zero."""

    def set_learning(self, enabled: bool) -> None:
        """Freeze (False) or resume (True) online learning."""

    def telemetry(self) -> dict[str, float | int]:
        """Controller internals for logging: cost terms, weight norm/checksum, counters, state."""

    def set_parameter(self, name: str, value: float) -> bool:
        """Set a run-time parameter (``config.RUNTIME_PARAMETERS``) in INIT/READY; False (unchanged)
        in RUN/FAULT; ``ValueError`` naming the field and range for a bad name or value."""

    def reset_weights(self) -> bool:
        """Restore the weights of construction (checksum re-stored) in every state but RUN; else False."""
