"""Choosing a drive profile: the scenario's ``[drive]`` table and the nodes it builds.

``[drive]`` keys: ``profile`` (``flexlink`` | ``odrive`` | ``cia402``; default flexlink), ``node_id``
(the drive's own node id: ODrive 0..63, default ``hil.can.id_plan.DEFAULT_ODRIVE_NODE_ID``; CiA 402
1..127, default ``DEFAULT_CIA402_NODE_ID``; not used by flexlink, whose arm is the scenario's
top-level ``node_id``), ``fault_at_s`` (plant time [s] at
which the emulated drive reports a fault of its own; default none), ``encoder_zero_counts`` (the encoder count
the controller takes as zero hub angle, a rig's calibration: ``hil.core.settings_file``'s ``[calibration]``;
default 0, the drive's own zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hil.can.id_plan import DEFAULT_CIA402_NODE_ID, DEFAULT_ODRIVE_NODE_ID
from hil.can.secoc import Key
from hil.core.plant import Plant
from hil.core.reference import Reference
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives.base import PROFILES, DriveLink, Gear
from hil.nodes.drives.cia402 import HEARTBEAT_TIMEOUT_S, LOCKSTEP_SYNC_TIMEOUT_S, CiA402Link
from hil.nodes.drives.emulated_cia402 import EmulatedCiA402Plant
from hil.nodes.drives.emulated_odrive import EmulatedODrivePlant
from hil.nodes.drives.flexlink import FlexlinkLink
from hil.nodes.drives.odrive import ODriveLink
from hil.nodes.plant_node import PlantNode
from hil.nodes.step_log import StepLog

DRIVE_KEYS = {"profile", "node_id", "fault_at_s", "encoder_zero_counts"}
LOCKSTEP_HEARTBEAT_TIMEOUT_S = 2.0
"""cia402 heartbeat consumer time [s] in lock-step runs, of the master and of the emulated drive (0x1016)
(the heartbeat is on the wall clock there too)."""


@dataclass(frozen=True)
class DriveSettings:
    """Profile, the drive's node id (None for flexlink), an injected drive fault time [s] and the encoder count the
    controller takes as zero hub angle."""

    profile: str = "flexlink"
    node_id: int | None = None
    fault_at_s: float | None = None
    encoder_zero_counts: int = 0


def drive_settings(table: dict[str, Any]) -> DriveSettings:
    """The checked ``[drive]`` table (``ValueError`` naming ``drive.<key>`` and what is allowed)."""
    unknown = set(table) - DRIVE_KEYS
    if unknown:
        raise ValueError(f"scenario drive: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(DRIVE_KEYS))}")
    profile = table.get("profile", "flexlink")
    if profile not in PROFILES:
        raise ValueError(f"scenario drive.profile = {profile!r} is not allowed; choose one of {', '.join(PROFILES)}")
    node_id = table.get("node_id")
    if profile in ("odrive", "cia402"):
        default, check = ((DEFAULT_ODRIVE_NODE_ID, cansimple.check_node_id) if profile == "odrive"
                          else (DEFAULT_CIA402_NODE_ID, cia301.check_node_id))
        node_id = default if node_id is None else node_id
        try:
            check(node_id)
        except ValueError as err:
            raise ValueError(f"scenario drive.node_id: {err}") from None
    elif node_id is not None:
        raise ValueError("scenario drive.node_id is not used by the flexlink profile (the arm's node_id is)")
    fault_at_s = table.get("fault_at_s")
    if fault_at_s is not None and (profile == "flexlink" or not isinstance(fault_at_s, int | float)
                                   or not math.isfinite(fault_at_s) or fault_at_s <= 0):
        raise ValueError(f"scenario drive.fault_at_s = {fault_at_s!r} is not allowed; allowed a plant time > 0 [s] "
                         "in a drive profile (odrive, cia402)")
    zero = table.get("encoder_zero_counts", 0)
    if isinstance(zero, bool) or not isinstance(zero, int) or not -(2**31) <= zero < 2**31:
        raise ValueError(f"scenario drive.encoder_zero_counts = {zero!r} is not allowed; allowed an integer "
                         f"{-(2**31)} <= encoder_zero_counts <= {2**31 - 1}")
    return DriveSettings(profile, node_id, None if fault_at_s is None else float(fault_at_s), zero)


def controller_link(settings: DriveSettings, counts_per_rev: int, period_s: float, torque_limit_nm: float,
                    lockstep: bool = False, *, gear: Gear = Gear(), keep_drive_limits: bool = False) -> DriveLink:
    """The controller's link to the drive of the profile (``FlexlinkLink``: the plant's own frames); ``period_s`` [s],
    ``torque_limit_nm`` [N*m], ``lockstep`` (SYNC pacing, a heartbeat timeout on the lock-step
    scale) and ``keep_drive_limits`` (read the drive's 0x6072, never write it: a real drive) are used by cia402
    only; ``gear`` converts the drive's motor-side angles and torques (odrive, cia402)."""
    link: DriveLink
    if settings.profile == "odrive":
        link = ODriveLink(settings.node_id, counts_per_rev, gear)
    elif settings.profile == "cia402":
        heartbeat_timeout_s = LOCKSTEP_HEARTBEAT_TIMEOUT_S if lockstep else HEARTBEAT_TIMEOUT_S
        link = CiA402Link(settings.node_id, counts_per_rev, period_s, torque_limit_nm, lockstep=lockstep,
                          heartbeat_timeout_s=heartbeat_timeout_s, gear=gear, keep_drive_limits=keep_drive_limits)
    else:
        link = FlexlinkLink()
    link.encoder_zero_counts = settings.encoder_zero_counts
    return link


def plant_node(settings: DriveSettings, plant: Plant, reference: Reference, node_id: int,
               watchdog_timeout_s: float, stream_idle: bool = False, log: StepLog | None = None,
               lockstep: bool = False, *, key: Key) -> PlantNode:
    """The plant node that emulates the profile's drive (and gauge node); ``stream_idle``: odrive only;
    ``log``: where its per-sample records go (None: RAM); ``lockstep``: cia402's SYNC-loss watchdog
    waits ``LOCKSTEP_SYNC_TIMEOUT_S`` * 4 of wall time (real time: ``watchdog_timeout_s``) and its
    consumer heartbeat 0x1016 ``LOCKSTEP_HEARTBEAT_TIMEOUT_S`` (real time: the EDS's); ``key``
    authenticates the Setpoint frames (and the flexlink profile's sensor samples)."""
    if settings.profile == "cia402":
        sync_timeout_s = 4 * LOCKSTEP_SYNC_TIMEOUT_S if lockstep else watchdog_timeout_s
        return EmulatedCiA402Plant(plant, reference, node_id, settings.node_id, watchdog_timeout_s,
                                   settings.fault_at_s, sync_timeout_s, log, key=key,
                                   consumer_heartbeat_s=LOCKSTEP_HEARTBEAT_TIMEOUT_S if lockstep else None)
    if settings.profile == "odrive":
        return EmulatedODrivePlant(plant, reference, node_id, settings.node_id, watchdog_timeout_s,
                                   settings.fault_at_s, stream_idle, log, key=key)
    return PlantNode(plant, reference, node_id, watchdog_timeout_s, log, key=key)
