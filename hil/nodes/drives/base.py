"""The drive link: how the controller node talks to the drive in the drive's own protocol.

The ``flexlink`` profile needs no link (the controller's own TorqueCommand/SensorFrame, built into
``hil.nodes.controller_node``). The ``odrive`` profile's link (``hil.nodes.drives.odrive``) turns
the drive's feedback frames into ``DriveSample`` s and the controller's torque into the drive's
frames; the strain comes from the separate gauge node (GaugeFrame), paired by ``GaugePairing``.

Pairing rule: every feedback frame of the drive is a *trigger* with a counter (the link counts
the ODrive's Get_Encoder_Estimates frames; CiA 402 uses the master SYNC's counter byte); the gauge node
samples at the same trigger and sends GaugeFrame with ``sync_counter`` = that counter mod 256.
A control step runs when a drive sample and a gauge frame with equal counters are both there.
When the counters disagree, the older of the two is discarded and counted ``unpaired``; no step
runs for that trigger (the torque is held), and a gauge node that stays silent or out of step
trips the controller's sensor timeout (FAULT, zero torque, the drive disabled).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import can

PROFILES = ("flexlink", "odrive", "cia402")
COUNTER_MODULUS = 256


@dataclass(frozen=True)
class DriveSample:
    """One feedback sample of the drive: hub encoder counts and the trigger count (mod 65536)."""

    encoder_counts: int
    trigger_count: int


@dataclass(frozen=True)
class GaugeSample:
    """One GaugeFrame: strain ADC codes of gauges 0 and 1 and the trigger counter (mod 256)."""

    strain_adc: tuple[int, int]
    sync_counter: int


class DriveLink(ABC):
    """The controller's side of a drive protocol (frames in, frames out, no I/O)."""

    profile: str

    @abstractmethod
    def owns(self, frame: can.Message) -> bool:
        """True when ``frame`` belongs to this drive's protocol (it then goes to ``on_frame``)."""

    @abstractmethod
    def receive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` passing the ids ``owns`` accepts."""

    @abstractmethod
    def on_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """Handle a drive frame; a feedback frame gives a ``DriveSample``."""

    @abstractmethod
    def enable_frames(self, now_s: float) -> list[can.Message]:
        """The frames that put the drive into torque control."""

    @abstractmethod
    def disable_frames(self, now_s: float) -> list[can.Message]:
        """Zero torque and the drive's idle state."""

    @abstractmethod
    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """The frames commanding ``torque_nm`` [N*m]."""

    @abstractmethod
    def poll(self, now_s: float) -> list[can.Message]:
        """Frames due at ``now_s``: periodic ones (a master's SYNC; none for a drive that streams on its own)
        and the next request of an exchange answered since (CiA 402's SDO configuration)."""

    def poll_due_s(self) -> float | None:
        """When ``poll`` next has periodic frames due [s, the ``now_s`` clock] (None: only after frames arrive)."""
        return None

    @property
    @abstractmethod
    def heard(self) -> bool:
        """True once the drive's status (heartbeat) was received."""

    @property
    @abstractmethod
    def fault(self) -> str | None:
        """The drive-reported fault since the last enable (None: none)."""


class GaugePairing:
    """Pairs drive samples with gauge frames by their trigger counter (see the module docstring)."""

    def __init__(self) -> None:
        self.drive: DriveSample | None = None
        self.gauge: GaugeSample | None = None
        self.unpaired = 0

    def add_drive(self, sample: DriveSample) -> tuple[DriveSample, GaugeSample] | None:
        """Store a drive sample; the pair when its gauge frame is already there."""
        if self.drive is not None:
            self.unpaired += 1
        self.drive = sample
        return self._pair()

    def add_gauge(self, sample: GaugeSample) -> tuple[DriveSample, GaugeSample] | None:
        """Store a gauge frame; the pair when its drive sample is already there."""
        if self.gauge is not None:
            self.unpaired += 1
        self.gauge = sample
        return self._pair()

    def _pair(self) -> tuple[DriveSample, GaugeSample] | None:
        drive, gauge = self.drive, self.gauge
        if drive is None or gauge is None:
            return None
        drive_counter = drive.trigger_count % COUNTER_MODULUS
        if drive_counter == gauge.sync_counter:
            self.drive = self.gauge = None
            return drive, gauge
        self.unpaired += 1
        if (drive_counter - gauge.sync_counter) % COUNTER_MODULUS < COUNTER_MODULUS // 2:
            self.gauge = None  # the gauge frame is older
        else:
            self.drive = None
        return None
