"""The ``flexlink`` profile, controller side: the plant's own sensor frames, the project's TorqueCommand.

Per sample the plant sends SensorFrame (hub encoder counts, strain gauge 0, the fault flags) and,
when the controller reads more than one gauge, SensorStrain (gauges 1..), both with the sample's
4-bit rolling counter; one sample in ``sensor_auth_every(period)`` (sample number k with
``k % n == 0``) is followed by the SecOcAuth that authenticates both frames (``docs/security.md``).
Every frame is E2E-checked (CRC, rolling counter) by the node's decoder.

- A SensorFrame with its SensorStrain (same counter) is one ``Sample``; its sample counter is the
  plant's 16-bit one, rebuilt from the rolling counter (``SampleCounterTracker``). A SensorFrame
  whose predecessor lacks its partner counts as ``incomplete_samples``, as does a SensorStrain without
  its SensorFrame.
- A SensorFrame carrying encoder_fault or strain_fault is not stepped (``sensor_faults``): the plant
  holds the last torque, and the sample is not fresh, so a fault that lasts faults the controller on
  the sensor timeout.
- The sensor timeout counts from the last *authenticated* sample without a fault flag (``FRESH``).
  A second sender on the sensor ids (E2E ``conflicting``, ``sensor_conflicts``) or an authenticator
  of a sensor sample that authenticates nothing (``sensor_auth_failures``) is ``UNTRUSTED``: FAULT.
- The host's reset (``reset``) forgets the sample counter; the next HeartbeatPlant (its uptime is
  plant time, so ``uptime_ms / period`` is the sample it goes out with) seeds it (``resyncs``).

The torque needs no frames of the link: the node's TorqueCommand is the drive's command, and its
``stop_request`` (protocol version 4) the drive's stop: on a fault the node sends one at once
(``stops_by_torque_command``), so a controller that lost its sensor samples still asks the plant
for SS2 instead of leaving it to the watchdog.
"""

from __future__ import annotations

from collections.abc import Callable

import can

from hil.can.protocol import (
    SAMPLE_COUNTER_MODULUS,
    DecodedFrame,
    Decoder,
    SampleCounterTracker,
    frame_id,
    message,
    receive_filters,
)
from hil.can.secoc import SecOcReceiver, sensor_auth_every
from hil.nodes.drives.base import FRESH, NOTHING, UNTRUSTED, DriveLink, LinkEvent, LinkStats, NodeContext, Sample

SENSOR_MESSAGE, STRAIN_MESSAGE, HEARTBEAT_MESSAGE = "SensorFrame", "SensorStrain", "HeartbeatPlant"
FAULT_FLAGS = ("encoder_fault", "strain_fault")
SENSOR_FAULT_MASK = sum(1 << message(SENSOR_MESSAGE).get_signal_by_name(flag).start for flag in FAULT_FLAGS)
"""The SensorFrame fault flags in its 64-bit little-endian payload word (the DBC's start bits)."""


def _flagged(data: bytes) -> bool:
    """True when the SensorFrame payload ``data`` carries a fault flag."""
    return bool(int.from_bytes(data, "little") & SENSOR_FAULT_MASK)


class FlexlinkLink(DriveLink):
    """Controller side of the flexlink profile (see the module docstring)."""

    profile = "flexlink"
    messages = (SENSOR_MESSAGE, STRAIN_MESSAGE, HEARTBEAT_MESSAGE)
    secured = (SENSOR_MESSAGE,)
    stops_by_torque_command = True

    def __init__(self) -> None:
        self.stats = LinkStats()
        self.node_id, self.gauge_count, self.auth_every = 0, 1, 1
        self.resync_pending = False
        self._decoder: Decoder | None = None
        self._secoc: SecOcReceiver | None = None
        self._period_ms = 0.0
        self._samples = SampleCounterTracker()
        self._sensor: DecodedFrame | None = None
        self._heard = False
        self._handlers: dict[int, Callable[[DecodedFrame], LinkEvent]] = {}
        self._sensor_ids: set[int] = set()

    def attach(self, context: NodeContext) -> None:
        """Read the sensor frames of the arm's node id through the node's decoder and SecOC receiver."""
        self._decoder, self._secoc = context.decoder, context.secoc
        self.node_id, self.gauge_count = context.node_id, context.gauge_count
        self.auth_every = sensor_auth_every(context.period_s)
        self._period_ms = context.period_s * 1e3
        handlers = {SENSOR_MESSAGE: self._on_sensor, STRAIN_MESSAGE: self._on_strain,
                    HEARTBEAT_MESSAGE: self._on_heartbeat}
        self._handlers = {frame_id(name, context.node_id): handler for name, handler in handlers.items()}
        self._sensor_ids = {frame_id(name, context.node_id) for name in (SENSOR_MESSAGE, STRAIN_MESSAGE)}

    def owns(self, frame: can.Message) -> bool:
        """SensorFrame, SensorStrain and HeartbeatPlant of the arm's node id."""
        return frame.arbitration_id in self._handlers and not frame.is_extended_id

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """The ids ``owns`` accepts; SensorStrain only when the controller reads more than one gauge."""
        names = [name for name in self.messages if name != STRAIN_MESSAGE or self.gauge_count > 1]
        return receive_filters(names, self.node_id)

    def on_frame(self, frame: can.Message, now_s: float) -> LinkEvent:
        """E2E-check ``frame``; a second sender on the sensor ids is ``UNTRUSTED``."""
        conflicting = self._decoder.counters.conflicting
        decoded = self._decoder.decode(frame, now_s)
        if decoded is not None:
            return self._handlers[decoded.arbitration_id](decoded)
        if self._decoder.counters.conflicting != conflicting and frame.arbitration_id in self._sensor_ids:
            self.stats.sensor_conflicts += 1
            self._sensor = None
            return UNTRUSTED
        return NOTHING

    def _on_sensor(self, frame: DecodedFrame) -> LinkEvent:
        if self._sensor is not None:
            self.stats.incomplete_samples += 1
        self._sensor = frame
        if frame.signals["encoder_fault"] or frame.signals["strain_fault"]:
            return self._flagged_sample(frame)
        return self._sample((), (frame,)) if self.gauge_count == 1 else NOTHING

    def _flagged_sample(self, frame: DecodedFrame) -> LinkEvent:
        """The plant's sensor reported a fault: the sample is not stepped (its authenticator is still checked)."""
        self.stats.sensor_faults += 1
        self._sensor = None
        if self._samples.update(int(frame.signals["counter"])) % self.auth_every == 0:
            self._secoc.offer(SENSOR_MESSAGE, [frame.raw()])
        return NOTHING

    def _on_strain(self, frame: DecodedFrame) -> LinkEvent:
        if self._sensor is None or self._sensor.signals["counter"] != frame.signals["counter"]:
            self.stats.incomplete_samples += 1
            return NOTHING
        strain = tuple(int(frame.signals[f"strain_adc_{i}"]) for i in range(1, self.gauge_count))
        return self._sample(strain, (self._sensor, frame))

    def _sample(self, extra_strain: tuple[int, ...], frames: tuple[DecodedFrame, ...]) -> LinkEvent:
        """The complete sample; it waits for its authenticator when it is due one (one in ``auth_every``),
        which comes after the torque answer (``docs/security.md``): its decoded frames wait, as received."""
        sensor, self._sensor = self._sensor, None
        signals = sensor.signals
        sample_counter = self._samples.update(int(signals["counter"]))
        if sample_counter % self.auth_every == 0:
            self._secoc.offer(SENSOR_MESSAGE, frames)  # id and bytes, what the MAC covers: no can.Message built
        return LinkEvent(Sample(int(signals["encoder_counts"]), (int(signals["strain_adc_0"]), *extra_strain),
                                sample_counter))

    def _on_heartbeat(self, frame: DecodedFrame) -> LinkEvent:
        """After a host reset, take the plant's sample number from its uptime (plant time, ms)."""
        self._heard = True
        if self.resync_pending:
            self._samples.value = round(int(frame.signals["uptime_ms"]) / self._period_ms) % SAMPLE_COUNTER_MODULUS
            self.resync_pending = False
            self.stats.resyncs += 1
        return NOTHING

    def on_auth(self, auth: DecodedFrame, now_s: float) -> LinkEvent:
        """The authenticator of a sensor sample: ``FRESH`` unless the sample carried a fault flag,
        ``UNTRUSTED`` when it authenticates none of the samples waiting for one."""
        verified = self._secoc.verify(auth)
        if verified is not None:
            return NOTHING if _flagged(verified[1][0].data) else FRESH
        if self._secoc.rejected:
            self.stats.sensor_auth_failures += 1
            self._sensor = None
            return UNTRUSTED
        return NOTHING

    def reset(self) -> None:
        """Forget the sample counter and the samples waiting for their authenticator; resync on the next
        HeartbeatPlant."""
        self._samples = SampleCounterTracker()
        self._sensor = None
        self._secoc.forget(SENSOR_MESSAGE)
        self.resync_pending = True

    def enable_frames(self, now_s: float) -> list[can.Message]:
        """None: the controller's state in its TorqueCommand is the enable."""
        return []

    def disable_frames(self, now_s: float) -> list[can.Message]:
        """None: the controller's state in its TorqueCommand is the disable."""
        return []

    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """None: the node's TorqueCommand is the drive's command."""
        return []

    def poll(self, now_s: float) -> list[can.Message]:
        """Nothing: the plant streams its samples on its own."""
        return []

    @property
    def heard(self) -> bool:
        """True once a HeartbeatPlant arrived."""
        return self._heard

    @property
    def fault(self) -> str | None:
        """None: the plant reports its faults in its heartbeat and its sensor flags."""
        return None
