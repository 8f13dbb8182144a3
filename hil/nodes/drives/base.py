"""The drive link: how the controller node hears its sensors and talks to its drive, one link per profile.

The controller node has one sample path for every profile: each frame the link ``owns`` goes to
``DriveLink.on_frame``, which answers with a ``LinkEvent`` (a complete ``Sample`` to step on, the
sensor found fresh, or the sensor untrusted); the torque of the step goes out through
``torque_frames`` (and, as the run's record, the node's own TorqueCommand). One module per
profile: ``flexlink`` (the plant's SensorFrame/SensorStrain, E2E-checked and SecOC-authenticated),
``odrive`` and ``cia402``, the last two a drive of its own beside a gauge node (``gauge_node``).

A link is built from its profile's settings (``hil.nodes.drives.profile.controller_link``) and
``attach``-ed by the node it serves to the node's ``NodeContext``: the arm's flexlink node id, the
node's ``Decoder`` (every flexlink frame is E2E-checked and counted there, whoever reads it) and
SecOC receiver, the controller's gauge count and control period. The node's decoder accepts the
link's ``messages`` (flexlink messages of the sample path); SecOcAuth frames of the link's
``secured`` messages go to ``on_auth``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import can

from hil.can.protocol import DecodedFrame, Decoder
from hil.can.secoc import SecOcReceiver

PROFILES = ("flexlink", "odrive", "cia402")


GEAR_RATIO_RANGE = (0.01, 1000.0)
"""Allowed gear ratios [motor revolutions per hub revolution]."""


@dataclass(frozen=True)
class Gear:
    """The gear between the drive's motor and the hub.

    ratio: the real arm's motor revolutions per hub revolution N. model_ratio: the gear of the controller's
    model N_m (its beam's ``gear_ratio``): the controller commands the drive torque u of that model, whose
    hub receives N_m * u. On the real arm the drive's (motor) angles and torques convert as: hub angle =
    motor angle / N, drive torque = N_m * u / N (so the hub gets the torque the model meant), a drive's own
    torque limit D [N*m, motor side] is N * D at the hub.
    """

    ratio: float = 1.0
    model_ratio: float = 1.0

    def __post_init__(self) -> None:
        low, high = GEAR_RATIO_RANGE
        for name in ("ratio", "model_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and low <= value <= high):
                raise ValueError(f"gear_ratio = {value!r} is out of range; allowed {low:g} <= gear_ratio <= {high:g} "
                                 "(motor revolutions per hub revolution)")

    def hub_of_motor(self, motor: float) -> float:
        """A hub angle or rate [rad, rev, rad/s, ...] of the motor's, in the same unit."""
        return motor / self.ratio

    def drive_torque_nm(self, command_nm: float) -> float:
        """The drive (motor) torque [N*m] for the controller's command ``command_nm`` [N*m]."""
        return command_nm * self.model_ratio / self.ratio

    def hub_torque_nm(self, drive_nm: float) -> float:
        """The hub torque [N*m] of a drive (motor) torque ``drive_nm`` [N*m]."""
        return drive_nm * self.ratio


@dataclass(frozen=True, slots=True)
class Sample:
    """One complete sensor sample: hub encoder counts, the strain ADC codes of the gauges the controller
    reads, and the sample counter its TorqueCommand answers (mod 65536)."""

    encoder_counts: int
    strain_adc: tuple[int, ...]
    sample_counter: int


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """What one frame meant to the controller.

    sample: a complete sample to step on (None: none). fresh: the sensor is alive (the sensor timeout
    counts from here). untrusted: no trustworthy sample (a second sender, a failed authenticator): FAULT.
    """

    sample: Sample | None = None
    fresh: bool = False
    untrusted: bool = False


NOTHING = LinkEvent()
FRESH = LinkEvent(fresh=True)
UNTRUSTED = LinkEvent(untrusted=True)


@dataclass
class LinkStats:
    """What a link saw of its samples (all counts since creation).

    sensor_conflicts: second senders seen on the sensor ids (E2E ``conflicting``) -> FAULT.
    sensor_auth_failures: SecOcAuth of a sensor sample that authenticated nothing -> FAULT.
    sensor_faults: samples whose SensorFrame carried encoder_fault or strain_fault (not stepped).
    incomplete_samples: SensorFrames without their SensorStrain (or the other way round).
    unpaired_samples: drive samples and gauge frames discarded for want of a partner (``gauge_node``).
    resyncs: sample counters seeded from the plant's heartbeat after a host reset.
    """

    sensor_conflicts: int = 0
    sensor_auth_failures: int = 0
    sensor_faults: int = 0
    incomplete_samples: int = 0
    unpaired_samples: int = 0
    resyncs: int = 0


@dataclass(frozen=True)
class NodeContext:
    """What the controller node shares with its link: the arm's flexlink node id (0..7), the node's
    decoder and SecOC receiver, the controller's gauge count and control period [s]."""

    node_id: int
    decoder: Decoder
    secoc: SecOcReceiver
    gauge_count: int
    period_s: float


class DriveLink(ABC):
    """The controller's side of one drive profile (frames in, frames out, no I/O; module docstring)."""

    profile: str
    messages: tuple[str, ...]
    """The flexlink messages of the sample path (the node's decoder accepts them)."""
    secured: tuple[str, ...] = ()
    """The secured messages whose SecOcAuth frames go to ``on_auth``."""
    stops_by_torque_command: bool = False
    """True when the node's TorqueCommand is the drive's command (flexlink): a fault then sends one at once carrying
    the stop request (protocol version 4), without waiting for a sample to answer."""
    stats: LinkStats
    refusal: str | None = None
    """A configuration found on the bus that the master refuses to run with, one line (e.g. a drive limit
    below the controller's); None: none."""
    encoder_zero_counts: int = 0
    """The encoder count the controller takes as zero hub angle (a rig's calibration); the node steps on
    ``Sample.encoder_counts - encoder_zero_counts``."""

    @abstractmethod
    def attach(self, context: NodeContext) -> None:
        """Serve the node of ``context`` (``ValueError`` when the profile cannot serve its controller)."""

    @abstractmethod
    def owns(self, frame: can.Message) -> bool:
        """True when ``frame`` belongs to this link (it then goes to ``on_frame``)."""

    @abstractmethod
    def receive_filters(self) -> list[dict[str, int | bool]]:
        """python-can ``can_filters`` passing the ids ``owns`` accepts."""

    @abstractmethod
    def on_frame(self, frame: can.Message, now_s: float) -> LinkEvent:
        """Handle one frame this link owns."""

    def on_auth(self, auth: DecodedFrame, now_s: float) -> LinkEvent:
        """Handle a SecOcAuth of one of the ``secured`` messages (none by default)."""
        return NOTHING

    def reset(self) -> None:
        """The host's authenticated reset: forget the sample history, so the next sample counts afresh."""

    @abstractmethod
    def enable_frames(self, now_s: float) -> list[can.Message]:
        """The frames that put the drive into torque control."""

    @abstractmethod
    def disable_frames(self, now_s: float) -> list[can.Message]:
        """Zero torque and the drive's idle state, or the first frames of a controlled stop that ends there
        (``stopped`` turns True; the rest of the stop goes out through ``torque_frames`` and ``poll``)."""

    @property
    def stopped(self) -> bool:
        """True unless a controlled stop that ``disable_frames`` began still runs (default: no such stop)."""
        return True

    @property
    def stop_detail(self) -> str | None:
        """How the last controlled stop ended, one line (None: none ended)."""
        return None

    def release_frames(self, now_s: float) -> list[can.Message]:
        """The first frames that leave the drive ready for the next master before this one goes silent
        (``released`` turns True once the exchange is done; default: nothing to do)."""
        return []

    @property
    def released(self) -> bool:
        """True once the exchange ``release_frames`` began is done (default True)."""
        return True

    @abstractmethod
    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """The drive's frames commanding ``torque_nm`` [N*m] (besides the node's TorqueCommand)."""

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
