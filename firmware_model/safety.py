"""The controller's safety state machine and event counters (integers only, no allocation).

INIT -> READY -> RUN, any -> FAULT (latched until ``reset``). Torque is permitted only in
RUN; the controllers ask ``torque_allowed`` before they command anything but zero.
"""

from __future__ import annotations

from firmware_model.interface import ControllerState, FaultCode


class SafetyMonitor:
    """State machine plus the counters a drive reports over telemetry.

    Counters (all saturate at 2**32 - 1 like the C uint32 ones):
      torque_clamps: steps whose torque command was clamped to the limit.
      saturations: narrowing stores that saturated (fixed-point) or inputs clipped to +-1.
      sensor_timeouts: sensor timeouts seen.
      faults: transitions into FAULT.
    """

    COUNTER_MAX = 2**32 - 1

    __slots__ = ("state", "fault_code", "torque_clamps", "saturations", "sensor_timeouts", "faults")

    def __init__(self) -> None:
        self.state = ControllerState.INIT
        self.fault_code = FaultCode.NONE
        self.torque_clamps = 0
        self.saturations = 0
        self.sensor_timeouts = 0
        self.faults = 0

    @property
    def torque_allowed(self) -> bool:
        """True only in RUN."""
        return self.state == ControllerState.RUN

    @property
    def parameters_writable(self) -> bool:
        """Run-time parameters may change only in INIT and READY (never under torque, never in FAULT)."""
        return self.state in (ControllerState.INIT, ControllerState.READY)

    @property
    def weights_resettable(self) -> bool:
        """The initial weights may be restored in every state but RUN (FAULT included: the repair path)."""
        return self.state != ControllerState.RUN

    def arm(self) -> None:
        """INIT -> READY; no effect in other states."""
        if self.state == ControllerState.INIT:
            self.state = ControllerState.READY

    def enable(self) -> None:
        """INIT/READY -> RUN; a latched FAULT stays until ``reset``."""
        if self.state in (ControllerState.INIT, ControllerState.READY):
            self.state = ControllerState.RUN

    def disable(self) -> None:
        """RUN -> READY."""
        if self.state == ControllerState.RUN:
            self.state = ControllerState.READY

    def reset(self) -> None:
        """Clear a fault: back to READY with ``FaultCode.NONE``; counters are kept."""
        self.state = ControllerState.READY
        self.fault_code = FaultCode.NONE

    def fault(self, code: FaultCode) -> None:
        """Latch FAULT with ``code`` (the first fault's code is kept)."""
        if self.state != ControllerState.FAULT:
            self.state = ControllerState.FAULT
            self.fault_code = code
            self.faults = self._bump(self.faults)

    def sensor_timeout(self) -> None:
        """Count a sensor timeout and latch FAULT."""
        self.sensor_timeouts = self._bump(self.sensor_timeouts)
        self.fault(FaultCode.SENSOR_TIMEOUT)

    def count_clamp(self) -> None:
        """Count one torque clamp."""
        self.torque_clamps = self._bump(self.torque_clamps)

    def count_saturations(self, n: int) -> None:
        """Count ``n`` saturating stores."""
        self.saturations = min(self.saturations + n, self.COUNTER_MAX)

    def counters(self) -> dict[str, int]:
        """The state, fault code and counters as plain ints, for telemetry."""
        return {
            "state": int(self.state),
            "fault_code": int(self.fault_code),
            "torque_clamps": self.torque_clamps,
            "saturations": self.saturations,
            "sensor_timeouts": self.sensor_timeouts,
            "faults": self.faults,
        }

    def _bump(self, counter: int) -> int:
        return min(counter + 1, self.COUNTER_MAX)


class SafetyCommands:
    """The ``Controller`` protocol's mode commands, delegated to ``self.safety`` (a SafetyMonitor).

    Mixed into every controller so that enable/arm/disable/timeout behave identically.
    """

    safety: SafetyMonitor

    def enable(self) -> None:
        """READY -> RUN (arms READY first when still in INIT); a FAULT stays latched."""
        self.safety.enable()

    def arm(self) -> None:
        """INIT -> READY."""
        self.safety.arm()

    def disable(self) -> None:
        """RUN -> READY; the next step commands zero torque."""
        self.safety.disable()

    def on_sensor_timeout(self) -> None:
        """Latch FAULT(SENSOR_TIMEOUT); the next step commands zero torque."""
        self.safety.sensor_timeout()
