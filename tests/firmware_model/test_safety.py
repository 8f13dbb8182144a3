"""SafetyMonitor: transitions, latched faults, saturating counters."""

from __future__ import annotations

from firmware_model.interface import ControllerState, FaultCode
from firmware_model.safety import SafetyMonitor


def test_normal_transitions() -> None:
    s = SafetyMonitor()
    assert s.state == ControllerState.INIT and not s.torque_allowed
    s.disable()
    assert s.state == ControllerState.INIT
    s.arm()
    assert s.state == ControllerState.READY
    s.enable()
    assert s.state == ControllerState.RUN and s.torque_allowed
    s.arm()  # no effect outside INIT
    assert s.state == ControllerState.RUN
    s.disable()
    assert s.state == ControllerState.READY and not s.torque_allowed
    fresh = SafetyMonitor()
    fresh.enable()  # first enable arms and runs
    assert fresh.state == ControllerState.RUN


def test_fault_latches_keeps_first_code_and_reset_clears() -> None:
    s = SafetyMonitor()
    s.enable()
    s.sensor_timeout()
    s.fault(FaultCode.WEIGHT_CHECKSUM)
    s.enable()
    s.disable()
    assert (s.state, s.fault_code, s.faults, s.sensor_timeouts) == (ControllerState.FAULT, FaultCode.SENSOR_TIMEOUT, 1, 1)
    s.reset()
    assert (s.state, s.fault_code) == (ControllerState.READY, FaultCode.NONE)
    assert s.counters() == {"state": 1, "fault_code": 0, "torque_clamps": 0, "saturations": 0, "sensor_timeouts": 1, "faults": 1}


def test_counters_saturate_at_uint32_max() -> None:
    s = SafetyMonitor()
    s.count_saturations(SafetyMonitor.COUNTER_MAX - 1)
    s.count_saturations(5)
    assert s.saturations == 2**32 - 1
    s.torque_clamps = SafetyMonitor.COUNTER_MAX
    s.count_clamp()
    assert s.torque_clamps == 2**32 - 1
    s.count_clamp()
    s.sensor_timeout()
    assert s.sensor_timeouts == 1
