"""CAN bus load of a HIL run: bits on the wire per frame, the load a scenario will put on its bus.

``frame_bits`` counts a classic base-format data frame exactly (SOF through EOF, the stuff bits
of this payload incl. its CRC-15, and the 3-bit interframe space); ``WORST_FRAME_BITS`` is the
most an 8-byte frame can take (every stuffable bit stuffed: 24 stuff bits). ``planned_load``
adds up the frames a scenario's nodes send per second (at worst-case length, so the estimate
is an upper bound) against the bus bitrate; ``check_bus_load`` refuses a scenario above
``MAX_BUS_LOAD`` before anything runs.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.can.contract import HEARTBEAT_PERIOD_S
from hil.can.secoc import sensor_auth_every, torque_auth_every
from hil.core.settings import SimSettings
from hil.nodes.controller_node import SYNC_EVERY_HEARTBEATS, telemetry_decimation
from hil.nodes.plant_node import SETPOINT_PERIOD_S, truth_decimation

CAN_CRC15_POLY = 0x4599
INTERFRAME_BITS = 3
TAIL_BITS = 1 + 1 + 1 + 7  # CRC delimiter, ACK slot, ACK delimiter, EOF (never stuffed)
STUFFABLE_BITS_8_BYTES = 1 + 11 + 3 + 4 + 64 + 15  # SOF, id, RTR/IDE/r0, DLC, data, CRC
WORST_FRAME_BITS = STUFFABLE_BITS_8_BYTES + (STUFFABLE_BITS_8_BYTES - 1) // 4 + TAIL_BITS + INTERFRAME_BITS
DEFAULT_BITRATE_BPS = 500_000
BITRATE_RANGE_BPS = (10_000, 1_000_000)
MAX_BUS_LOAD = 0.6
TELEMETRY_FRAMES = 3
SETPOINT_CHANGES_PER_S = 10.0
"""Setpoint frames per second beyond the periodic ones that the check allows for (reference changes)."""


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def crc15(bits: list[int]) -> int:
    """The CAN CRC-15 of a bit sequence (SOF through data)."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CAN_CRC15_POLY
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of a classic base-format data frame, stuff bits and interframe space included."""
    payload = [0, *_bits(arbitration_id, 11), 0, 0, 0, *_bits(len(data), 4)]  # SOF, id, RTR, IDE, r0, DLC
    for byte in data:
        payload += _bits(byte, 8)
    stuffed = payload + _bits(crc15(payload), 15)
    stuff, run, last = 0, 0, None
    for bit in stuffed:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuff += 1
            last, run = 1 - bit, 1  # the stuff bit starts a new run
    return len(stuffed) + stuff + TAIL_BITS + INTERFRAME_BITS


def check_bitrate(bitrate_bps: int) -> int:
    """``bitrate_bps`` or ``ValueError`` naming the allowed range (classic CAN: 10 kbit/s .. 1 Mbit/s)."""
    low, high = BITRATE_RANGE_BPS
    if isinstance(bitrate_bps, bool) or not isinstance(bitrate_bps, int) or not low <= bitrate_bps <= high:
        raise ValueError(f"scenario bitrate_bps = {bitrate_bps!r} is out of range; allowed an integer "
                         f"{low} <= bitrate_bps <= {high}")
    return bitrate_bps


@dataclass(frozen=True)
class PlannedLoad:
    """Frames per second a scenario's nodes send, their worst-case bits per second and the load."""

    frames_per_s: float
    bits_per_s: float
    bitrate_bps: int

    @property
    def load(self) -> float:
        """Fraction of the bitrate (an upper bound: every frame at ``WORST_FRAME_BITS``)."""
        return self.bits_per_s / self.bitrate_bps


def planned_load(settings: SimSettings, bitrate_bps: int) -> PlannedLoad:
    """The bus load ``settings`` put on a ``bitrate_bps`` bus (module docstring)."""
    period_s = settings.plant.period_s
    per_sample = (1 + (len(settings.plant.gauge_xi) > 1)  # SensorFrame (+ SensorStrain)
                  + 1  # TorqueCommand
                  + 1  # PlantTruthAngles
                  + 1 / sensor_auth_every(period_s)  # SecOcAuth of the authenticated samples
                  + 1 / torque_auth_every(period_s)  # SecOcAuth of the authenticated TorqueCommands (version 5)
                  + settings.plant.beam.n_modes / truth_decimation(period_s)
                  + TELEMETRY_FRAMES / telemetry_decimation(period_s))
    setpoints = 1 / SETPOINT_PERIOD_S + SETPOINT_CHANGES_PER_S
    events = (2 / HEARTBEAT_PERIOD_S + 2 * setpoints  # both heartbeats; each Setpoint with its SecOcAuth
              + 1 / (SYNC_EVERY_HEARTBEATS * HEARTBEAT_PERIOD_S))  # the trip sync's SecOcAuth (version 5)
    frames_per_s = per_sample / period_s + events
    return PlannedLoad(frames_per_s, frames_per_s * WORST_FRAME_BITS, bitrate_bps)


def check_bus_load(settings: SimSettings, bitrate_bps: int) -> PlannedLoad:
    """``planned_load``, or ``ValueError`` when it is above ``MAX_BUS_LOAD`` of ``bitrate_bps``."""
    planned = planned_load(settings, check_bitrate(bitrate_bps))
    if planned.load > MAX_BUS_LOAD:
        raise ValueError(
            f"scenario bus load: period_s = {settings.plant.period_s:g} needs {planned.frames_per_s:.0f} frames/s, "
            f"up to {planned.bits_per_s / 1e3:.0f} kbit/s = {planned.load:.0%} of bitrate_bps = {bitrate_bps}; "
            f"allowed <= {MAX_BUS_LOAD:.0%} (raise bitrate_bps, up to {BITRATE_RANGE_BPS[1]}, or the period)")
    return planned
