"""``flexlink deploy check``: the pre-flight checklist of a drive before a deploy run. It listens,
asks the drive for its version, and never enables torque (it sends nothing but one Get_Version RTR).

For the ``odrive`` profile, each line passes or fails:

1. *drive found*: an ODrive Heartbeat of ``node_id`` within the listening window;
2. *no axis error* and *axis idle*: Axis_Error 0 and Axis_State IDLE (a deploy run enables it itself);
3. *firmware 0.6.x*: the Get_Version answer (the CANSimple layout this profile speaks);
4. *feedback at the period*: median interval of Get_Encoder_Estimates within 10 % of the control period;
5. *heartbeat <= 200 ms*: median Heartbeat interval (the controller's drive-fault latency);
6. *gauge node present*: GaugeFrame of the arm with a valid E2E CRC/counter, and its ``sync_counter``
   advancing one per estimates frame (the pairing rule of ``hil.nodes.drives.base``);
7. *torque limit*: the drive's torque limit, which CANSimple cannot read back, as stated with
   ``--drive-torque-limit-nm``, must not exceed the controller's; not stated = fail;
8. *watchdog*: the drive's watchdog timeout as stated with ``--drive-watchdog-s`` must lie in
   (2 periods, 0.5 s]; not stated = fail;
9. *flexlink ids free*: no frame on the ids the arm's controller sends (another controller on this arm).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import can
import numpy as np

from hil.can.protocol import Decoder, database, frame_id
from hil.nodes.drives import cansimple

FEEDBACK_TOLERANCE = 0.10
HEARTBEAT_MAX_S = 0.2
WATCHDOG_MAX_S = 0.5
SUPPORTED_FIRMWARE = (0, 6)


@dataclass(frozen=True)
class CheckItem:
    """One checklist line."""

    name: str
    passed: bool
    detail: str


@dataclass
class _Heard:
    heartbeats: list[tuple[float, int, int]]
    estimates: list[float]
    gauges: list[int]
    version: tuple[int, ...] | None
    foreign_flexlink: int


def controller_ids(arm_node_id: int) -> frozenset[int]:
    """The ids the flexlink controller of arm ``arm_node_id`` sends (DBC sender Controller)."""
    return frozenset(frame_id(m.name, arm_node_id) for m in database().messages if "Controller" in m.senders)


def listen_odrive(bus: can.BusABC, odrive_node_id: int, arm_node_id: int, listen_s: float) -> _Heard:
    """Receive for ``listen_s`` (one Get_Version RTR sent at the start); what the drive and gauge said."""
    heard = _Heard([], [], [], None, 0)
    gauges = Decoder(arm_node_id, ["GaugeFrame"])
    ours = controller_ids(arm_node_id)
    bus.send(cansimple.version_request(odrive_node_id))
    deadline = time.monotonic() + listen_s
    while (left := deadline - time.monotonic()) > 0:
        frame = bus.recv(timeout=left)
        if frame is None:
            continue
        decoded = cansimple.decode(odrive_node_id, frame)
        if decoded is not None:
            _note(heard, decoded, frame.timestamp)  # the bus's receive time stamp, not this loop's
        elif (gauge := gauges.decode(frame)) is not None:
            heard.gauges.append(int(gauge.signals["sync_counter"]))
        elif frame.arbitration_id in ours and not frame.is_extended_id:
            heard.foreign_flexlink += 1
    return heard


def _note(heard: _Heard, decoded: cansimple.Decoded, now_s: float) -> None:
    if decoded.cmd == cansimple.CMD_HEARTBEAT:
        heard.heartbeats.append((now_s, int(decoded.values[0]), int(decoded.values[1])))
    elif decoded.cmd == cansimple.CMD_GET_ENCODER_ESTIMATES:
        heard.estimates.append(now_s)
    elif decoded.cmd == cansimple.CMD_GET_VERSION:
        heard.version = tuple(int(v) for v in decoded.values)


def odrive_checklist(heard: _Heard, period_s: float, controller_torque_limit_nm: float,
                     drive_torque_limit_nm: float | None, drive_watchdog_s: float | None) -> list[CheckItem]:
    """The checklist lines from what was heard and what the user stated (see the module docstring)."""
    items = [CheckItem("drive found", bool(heard.heartbeats), f"{len(heard.heartbeats)} heartbeats")]
    last = heard.heartbeats[-1] if heard.heartbeats else None
    items.append(CheckItem("no axis error", last is not None and last[1] == cansimple.AXIS_ERROR_NONE,
                           "no heartbeat" if last is None else f"Axis_Error 0x{last[1]:08X}"))
    items.append(CheckItem("axis idle (torque off)", last is not None and last[2] == cansimple.AXIS_STATE_IDLE,
                           "no heartbeat" if last is None else f"Axis_State {last[2]}"))
    fw = None if heard.version is None else heard.version[4:7]
    items.append(CheckItem("firmware 0.6.x", fw is not None and fw[:2] == SUPPORTED_FIRMWARE,
                           "no Get_Version answer" if fw is None else "firmware {}.{}.{}".format(*fw)))
    items.append(_rate_item("feedback at the period", heard.estimates, period_s, FEEDBACK_TOLERANCE))
    beats = [t for t, _, _ in heard.heartbeats]
    median = float(np.median(np.diff(beats))) if len(beats) > 1 else None
    items.append(CheckItem(f"heartbeat <= {HEARTBEAT_MAX_S * 1e3:.0f} ms", median is not None and median <= HEARTBEAT_MAX_S,
                           "fewer than 2 heartbeats" if median is None else f"median {median * 1e3:.1f} ms"))
    items.append(_gauge_item(heard))
    items.append(CheckItem("torque limit", drive_torque_limit_nm is not None
                           and 0 < drive_torque_limit_nm <= controller_torque_limit_nm,
                           "not stated (--drive-torque-limit-nm; CANSimple cannot read it back)"
                           if drive_torque_limit_nm is None else
                           f"drive {drive_torque_limit_nm:g} N*m, controller {controller_torque_limit_nm:g} N*m"))
    items.append(CheckItem("watchdog", drive_watchdog_s is not None and 2 * period_s < drive_watchdog_s <= WATCHDOG_MAX_S,
                           "not stated (--drive-watchdog-s)" if drive_watchdog_s is None else
                           f"{drive_watchdog_s:g} s; allowed {2 * period_s:g} < watchdog <= {WATCHDOG_MAX_S:g} s"))
    items.append(CheckItem("flexlink ids free", heard.foreign_flexlink == 0,
                           f"{heard.foreign_flexlink} frames on this arm's controller ids from another node"))
    return items


def _rate_item(name: str, times: list[float], period_s: float, tolerance: float) -> CheckItem:
    if len(times) < 3:
        return CheckItem(name, False, f"{len(times)} frames")
    median = float(np.median(np.diff(times)))
    ok = abs(median - period_s) <= tolerance * period_s
    return CheckItem(name, ok, f"median {median * 1e3:.2f} ms, period {period_s * 1e3:g} ms")


def _gauge_item(heard: _Heard) -> CheckItem:
    if len(heard.gauges) < 3:
        return CheckItem("gauge node present", False, f"{len(heard.gauges)} valid GaugeFrames")
    steps = np.diff(heard.gauges) % 256
    in_step = bool(np.all(steps == 1)) and abs(len(heard.gauges) - len(heard.estimates)) <= 1
    return CheckItem("gauge node present", in_step, f"{len(heard.gauges)} GaugeFrames for {len(heard.estimates)} "
                     "estimates frames, sync_counter " + ("advances one per frame" if bool(np.all(steps == 1))
                                                          else f"jumps {sorted(set(steps.tolist()))}"))
