"""The ``odrive`` pre-flight check (``listen_odrive`` + ``odrive_checklist``): it sends nothing but
one Get_Version RTR and listens. ``ROWS``, one per line, name the CANSimple command each line
judges; the listening records the frames of those commands and sends the requests they need:

1. *drive found*: an ODrive Heartbeat of ``node_id`` within the listening window;
2. *no axis error* and *axis idle*: Axis_Error 0 and Axis_State IDLE (a deploy run enables it itself);
3. *firmware 0.6.x*: the Get_Version answer (the CANSimple layout this profile speaks);
4. *feedback at the period*: median interval of Get_Encoder_Estimates within 10 % of the control period;
5. *heartbeat <= 200 ms*: median Heartbeat interval (the controller's drive-fault latency);
6. *gauge node present*: GaugeFrame of the arm with a valid E2E CRC/counter, and its ``sync_counter``
   advancing one per estimates frame (the pairing rule of ``hil.nodes.drives.gauge_node``);
7. *torque limit*: the drive's torque limit, which CANSimple cannot read back, as stated with
   ``--drive-torque-limit-nm`` [N*m, motor side], times the gear ratio (at the hub) must be at least the
   controller's limit at the hub (a deploy run never asks for more than the drive gives); not stated = fail;
8. *watchdog*: the drive's watchdog timeout as stated with ``--drive-watchdog-s`` must lie in
   (2 periods, 0.5 s]; not stated = fail;
9. *flexlink ids free*: no frame on the ids the arm's controller sends (another controller on this arm).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from hil.nodes.drives import cansimple
from hil.can.contract import SYNC_COUNTER_MODULUS
from hil.rig.preflight.checklist import (
    GAUGE_LINE,
    HEARTBEAT_MAX_S,
    IDS_LINE,
    Bystanders,
    CheckItem,
    Heard,
    gauge_item,
    ids_item,
)

FEEDBACK_TOLERANCE = 0.10
"""Allowed deviation of the median Get_Encoder_Estimates interval from the control period (fraction)."""
WATCHDOG_MAX_S = 0.5
SUPPORTED_FIRMWARE = (0, 6)


@dataclass
class ODriveHeard(Heard):
    """What the odrive check heard: per CANSimple command of ``ROWS``, the (receive time [s], values)
    of each frame of the drive, besides the gauge node and foreign frames of ``Heard``."""

    frames: dict[int, list[tuple[float, tuple[int | float, ...]]]] = field(default_factory=dict)


@dataclass(frozen=True)
class Reading:
    """What one line is judged on: the receive times [s] of its command's frames and the values of the
    last one (None: none heard), everything heard, and what the controller and the user state."""

    times: list[float]
    last: tuple[int | float, ...] | None
    heard: ODriveHeard
    period_s: float
    controller_torque_limit_nm: float
    drive_torque_limit_nm: float | None
    drive_watchdog_s: float | None
    gear_ratio: float = 1.0


@dataclass(frozen=True)
class Row:
    """One checklist line: its name, the CANSimple command it judges (None: none), its check and detail,
    and the request that makes the drive send that command (None: the drive sends it unasked)."""

    name: str
    cmd: int | None
    check: Callable[[Reading], bool]
    detail: Callable[[Reading], str]
    request: Callable[[int], can.Message] | None = None


def _median_interval_s(times: list[float]) -> float | None:
    """The median interval [s] between consecutive receive times (None: fewer than 2)."""
    return float(np.median(np.diff(times))) if len(times) > 1 else None


def _firmware(r: Reading) -> tuple[int | float, ...] | None:
    """(major, minor, revision) of the Get_Version answer."""
    return None if r.last is None else r.last[4:7]


def _on_period(r: Reading) -> bool:
    return len(r.times) >= 3 and abs(_median_interval_s(r.times) - r.period_s) <= FEEDBACK_TOLERANCE * r.period_s


def _period_detail(r: Reading) -> str:
    if len(r.times) < 3:
        return f"{len(r.times)} frames"
    return f"median {_median_interval_s(r.times) * 1e3:.2f} ms, period {r.period_s * 1e3:g} ms"


def _gauge(r: Reading) -> CheckItem:
    """The gauge line: one GaugeFrame per estimates frame (the ``times`` of this row)."""
    return gauge_item(r.heard.gauges, len(r.times), "estimates frames", lambda c: (c + 1) % SYNC_COUNTER_MODULUS)


def _ids(r: Reading) -> CheckItem:
    """The ids line: no other node on the ids of this arm's controller."""
    return ids_item(r.heard.foreign_flexlink, "this arm's controller ids")


def _torque_limit_ok(r: Reading) -> bool:
    stated = r.drive_torque_limit_nm
    return stated is not None and 0 < r.controller_torque_limit_nm <= stated * r.gear_ratio * (1 + 1e-9)


def _torque_limit_detail(r: Reading) -> str:
    if r.drive_torque_limit_nm is None:
        return "not stated (--drive-torque-limit-nm; CANSimple cannot read it back)"
    hub_nm = r.drive_torque_limit_nm * r.gear_ratio
    return (f"drive {r.drive_torque_limit_nm:g} N*m x gear ratio {r.gear_ratio:g} = {hub_nm:g} N*m at the hub; "
            f"allowed >= the controller's {r.controller_torque_limit_nm:g} N*m")


def _watchdog_ok(r: Reading) -> bool:
    return r.drive_watchdog_s is not None and 2 * r.period_s < r.drive_watchdog_s <= WATCHDOG_MAX_S


ROWS = (
    Row("drive found", cansimple.CMD_HEARTBEAT, lambda r: bool(r.times), lambda r: f"{len(r.times)} heartbeats"),
    Row("no axis error", cansimple.CMD_HEARTBEAT,
        lambda r: r.last is not None and r.last[0] == cansimple.AXIS_ERROR_NONE,
        lambda r: "no heartbeat" if r.last is None else f"Axis_Error 0x{r.last[0]:08X}"),
    Row("axis idle (torque off)", cansimple.CMD_HEARTBEAT,
        lambda r: r.last is not None and r.last[1] == cansimple.AXIS_STATE_IDLE,
        lambda r: "no heartbeat" if r.last is None else f"Axis_State {r.last[1]}"),
    Row("firmware 0.6.x", cansimple.CMD_GET_VERSION,
        lambda r: r.last is not None and _firmware(r)[:2] == SUPPORTED_FIRMWARE,
        lambda r: "no Get_Version answer" if r.last is None else "firmware {}.{}.{}".format(*_firmware(r)),
        request=cansimple.version_request),
    Row("feedback at the period", cansimple.CMD_GET_ENCODER_ESTIMATES, _on_period, _period_detail),
    Row(f"heartbeat <= {HEARTBEAT_MAX_S * 1e3:.0f} ms", cansimple.CMD_HEARTBEAT,
        lambda r: len(r.times) > 1 and _median_interval_s(r.times) <= HEARTBEAT_MAX_S,
        lambda r: "fewer than 2 heartbeats" if len(r.times) < 2
        else f"median {_median_interval_s(r.times) * 1e3:.1f} ms"),
    Row(GAUGE_LINE, cansimple.CMD_GET_ENCODER_ESTIMATES, lambda r: _gauge(r).passed, lambda r: _gauge(r).detail),
    Row("torque limit", None, _torque_limit_ok, _torque_limit_detail),
    Row("watchdog", None, _watchdog_ok,
        lambda r: "not stated (--drive-watchdog-s)" if r.drive_watchdog_s is None
        else f"{r.drive_watchdog_s:g} s; allowed {2 * r.period_s:g} < watchdog <= {WATCHDOG_MAX_S:g} s"),
    Row(IDS_LINE, None, lambda r: _ids(r).passed, lambda r: _ids(r).detail),
)
LISTENED = frozenset(row.cmd for row in ROWS if row.cmd is not None)
"""The CANSimple commands of the drive the check records."""


def listen_odrive(bus: can.BusABC, odrive_node_id: int, arm_node_id: int, listen_s: float) -> ODriveHeard:
    """Receive for ``listen_s`` [s] (the requests of ``ROWS`` sent at the start); what the drive and gauge said."""
    heard = ODriveHeard()
    bystanders = Bystanders(arm_node_id)
    for row in ROWS:
        if row.request is not None:
            bus.send(row.request(odrive_node_id))
    deadline = time.monotonic() + listen_s
    while (left := deadline - time.monotonic()) > 0:
        frame = bus.recv(timeout=left)
        if frame is None:
            continue
        decoded = cansimple.decode(odrive_node_id, frame)
        if decoded is None:
            bystanders.note(heard, frame)
        elif decoded.cmd in LISTENED:  # the bus's receive time stamp, not this loop's
            heard.frames.setdefault(decoded.cmd, []).append((frame.timestamp, decoded.values))
    return heard


def odrive_checklist(heard: ODriveHeard, period_s: float, controller_torque_limit_nm: float,
                     drive_torque_limit_nm: float | None, drive_watchdog_s: float | None,
                     gear_ratio: float = 1.0) -> list[CheckItem]:
    """One line per row of ``ROWS`` from what was heard and what the user stated (see the module docstring):
    ``period_s`` [s] and ``controller_torque_limit_nm`` [N*m, at the hub] are the controller's, the drive's torque
    limit [N*m, motor side] and watchdog timeout [s] as stated (None: not stated), ``gear_ratio`` the arm's."""
    items = []
    for row in ROWS:
        frames = heard.frames.get(row.cmd, []) if row.cmd is not None else []
        reading = Reading([t for t, _ in frames], frames[-1][1] if frames else None, heard, period_s,
                          controller_torque_limit_nm, drive_torque_limit_nm, drive_watchdog_s, gear_ratio)
        items.append(CheckItem(row.name, row.check(reading), row.detail(reading)))
    return items
