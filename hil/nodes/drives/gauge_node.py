"""A drive beside a gauge node: the hub position from the drive's feedback, the strain from GaugeFrame.

The ``odrive`` and ``cia402`` links are ``GaugedDriveLink`` s: the drive's own frames (``owns_drive``,
``on_drive_frame``) give ``DriveSample`` s, the gauge node's GaugeFrame (flexlink, E2E-checked by the
node's decoder) gives ``GaugeSample`` s, and ``GaugePairing`` joins the two into a ``Sample``.

Pairing rule: every feedback frame of the drive is a *trigger* with a counter (the link counts
the ODrive's Get_Encoder_Estimates frames; CiA 402 uses the master SYNC's counter byte); the gauge node
samples at the same trigger and sends GaugeFrame with ``sync_counter`` = that counter mod
``SYNC_COUNTER_MODULUS``. A control step runs when a drive sample and a gauge frame with equal
counters are both there. When the counters disagree, the older of the two is discarded and counted
``unpaired_samples``; no step runs for that trigger (the torque is held), and a gauge node that
stays silent or out of step trips the controller's sensor timeout (FAULT, zero torque, the drive
disabled). The drive's frames carry no authenticator: every paired sample is fresh.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import can

from hil.can.contract import SYNC_COUNTER_MODULUS
from hil.can.protocol import Decoder, frame_id, messages_between, receive_filters
from hil.nodes.drives.base import NOTHING, DriveLink, LinkEvent, LinkStats, NodeContext, Sample

GAUGES_MAX = 2
"""Strain gauges one GaugeFrame carries."""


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


class GaugePairing:
    """Pairs drive samples with gauge frames by their trigger counter (see the module docstring)."""

    def __init__(self, stats: LinkStats) -> None:
        self.drive: DriveSample | None = None
        self.gauge: GaugeSample | None = None
        self.stats = stats

    def add_drive(self, sample: DriveSample) -> tuple[DriveSample, GaugeSample] | None:
        """Store a drive sample; the pair when its gauge frame is already there."""
        if self.drive is not None:
            self.stats.unpaired_samples += 1
        self.drive = sample
        return self._pair()

    def add_gauge(self, sample: GaugeSample) -> tuple[DriveSample, GaugeSample] | None:
        """Store a gauge frame; the pair when its drive sample is already there."""
        if self.gauge is not None:
            self.stats.unpaired_samples += 1
        self.gauge = sample
        return self._pair()

    def _pair(self) -> tuple[DriveSample, GaugeSample] | None:
        drive, gauge = self.drive, self.gauge
        if drive is None or gauge is None:
            return None
        drive_counter = drive.trigger_count % SYNC_COUNTER_MODULUS
        if drive_counter == gauge.sync_counter:
            self.drive = self.gauge = None
            return drive, gauge
        self.stats.unpaired_samples += 1
        if (drive_counter - gauge.sync_counter) % SYNC_COUNTER_MODULUS < SYNC_COUNTER_MODULUS // 2:
            self.gauge = None  # the gauge frame is older
        else:
            self.drive = None
        return None


class GaugedDriveLink(DriveLink):
    """A drive profile whose strain comes from the gauge node (see the module docstring).

    A subclass speaks the drive's protocol: ``owns_drive``, ``drive_filters``, ``on_drive_frame``.
    """

    messages = messages_between("Gauge", "Controller")

    def __init__(self) -> None:
        self.stats = LinkStats()
        self.pairing = GaugePairing(self.stats)
        self._decoder: Decoder | None = None
        self._gauge_id: int | None = None
        self._gauge_filters: list[dict[str, int | bool]] = []
        self._gauge_count = GAUGES_MAX

    def attach(self, context: NodeContext) -> None:
        """Read the GaugeFrame of the arm's node id; ``ValueError`` for a controller of more than 2 gauges."""
        if context.gauge_count > GAUGES_MAX:
            raise ValueError(f"gauge_count = {context.gauge_count} is not allowed with a drive profile; "
                             f"the GaugeFrame carries 1 <= gauge_count <= {GAUGES_MAX}")
        self._decoder, self._gauge_count = context.decoder, context.gauge_count
        self._gauge_id = frame_id(self.messages[0], context.node_id)
        self._gauge_filters = receive_filters(self.messages, context.node_id)

    @abstractmethod
    def owns_drive(self, frame: can.Message) -> bool:
        """True when ``frame`` belongs to the drive's protocol."""

    @abstractmethod
    def drive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` passing the ids ``owns_drive`` accepts."""

    @abstractmethod
    def on_drive_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """Handle a drive frame; a feedback frame gives a ``DriveSample``."""

    def owns(self, frame: can.Message) -> bool:
        """The drive's frames and the gauge node's GaugeFrame."""
        return self.owns_drive(frame) or (frame.arbitration_id == self._gauge_id and not frame.is_extended_id)

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """GaugeFrame of the arm's node id (once attached) and the drive's ids."""
        return [*self._gauge_filters, *self.drive_filters()]

    def on_frame(self, frame: can.Message, now_s: float) -> LinkEvent:
        """A drive frame or a GaugeFrame; a paired sample when both halves of one trigger are there."""
        if self.owns_drive(frame):
            sample = self.on_drive_frame(frame, now_s)
            return NOTHING if sample is None else self._event(self.pairing.add_drive(sample))
        decoded = self._decoder.decode(frame, now_s)
        if decoded is None:
            return NOTHING
        signals = decoded.signals
        gauge = GaugeSample((int(signals["strain_adc_0"]), int(signals["strain_adc_1"])), int(signals["sync_counter"]))
        return self._event(self.pairing.add_gauge(gauge))

    def _event(self, pair: tuple[DriveSample, GaugeSample] | None) -> LinkEvent:
        if pair is None:
            return NOTHING
        drive, gauge = pair
        return LinkEvent(Sample(drive.encoder_counts, gauge.strain_adc[:self._gauge_count], drive.trigger_count),
                         fresh=True)
