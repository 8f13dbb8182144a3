"""What the pre-flight checks of both drive profiles share: the line type ``CheckItem`` and its
printed form (``format_checklist``), the heartbeat bound, and the nodes besides the drive a check
listens for (``Bystanders``) with the two lines they give: *gauge node present* (``gauge_item``)
and *flexlink ids free* (``ids_item``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import can

from hil.can.protocol import Decoder, database, frame_id
from hil.can.contract import SYNC_COUNTER_MODULUS

HEARTBEAT_MAX_S = 0.2
"""The longest drive heartbeat period a deploy run accepts [s] (the controller's drive-fault latency)."""
GAUGE_LINE = "gauge node present"
IDS_LINE = "flexlink ids free"


@dataclass(frozen=True)
class CheckItem:
    """One checklist line."""

    name: str
    passed: bool
    detail: str


@dataclass
class Heard:
    """What a check heard from the nodes besides the drive: the ``sync_counter`` s of the valid
    GaugeFrames, and how many frames another node sent on the ids this check watches."""

    gauges: list[int] = field(default_factory=list)
    foreign_flexlink: int = 0


def controller_ids(arm_node_id: int) -> frozenset[int]:
    """The ids only the flexlink controller of arm ``arm_node_id`` sends (DBC sender Controller alone: SecOcAuth,
    which the host and the plant send too since protocol version 5, tells no sender apart)."""
    return frozenset(frame_id(m.name, arm_node_id) for m in database().messages if set(m.senders) == {"Controller"})


class Bystanders:
    """Notes the frames of the nodes besides the drive: the arm's gauge node, and any frame on the
    arm's controller ids or on ``also`` (standard ids another node must not send)."""

    def __init__(self, arm_node_id: int, also: frozenset[int] = frozenset()) -> None:
        self.gauges = Decoder(arm_node_id, ["GaugeFrame"])
        self.theirs = controller_ids(arm_node_id) | also

    def note(self, heard: Heard, frame: can.Message) -> None:
        """Count ``frame`` (not the drive's) in ``heard``."""
        if (gauge := self.gauges.decode(frame)) is not None:
            heard.gauges.append(int(gauge.signals["sync_counter"]))
        elif frame.arbitration_id in self.theirs and not frame.is_extended_id:
            heard.foreign_flexlink += 1


def gauge_item(counters: list[int], triggers: list[int] | int, trigger_name: str,
               next_counter: Callable[[int], int]) -> CheckItem:
    """*gauge node present*: at least 3 valid GaugeFrames whose ``sync_counter`` s follow
    ``next_counter``, one frame per trigger (their count within one of the triggers'). ``triggers``:
    the trigger counters when known (cia402: the SYNCs sent; the ``sync_counter`` s must then be a run
    of them), else only how many triggers there were (odrive: the estimates frames)."""
    count = triggers if isinstance(triggers, int) else len(triggers)
    if len(counters) < 3:
        return CheckItem(GAUGE_LINE, False, f"{len(counters)} valid GaugeFrames")
    jumps = sorted({(b - a) % SYNC_COUNTER_MODULUS for a, b in zip(counters, counters[1:]) if b != next_counter(a)})
    detail = f"{len(counters)} GaugeFrames for {count} {trigger_name}, sync_counter "
    if jumps:
        return CheckItem(GAUGE_LINE, False, detail + f"jumps {jumps}")
    if not isinstance(triggers, int) and not _is_run_of(counters, triggers):
        return CheckItem(GAUGE_LINE, False, detail + f"{counters[0]}.. is not the counter of the "
                         f"{trigger_name} ({triggers[0]}..)")
    return CheckItem(GAUGE_LINE, abs(len(counters) - count) <= 1, detail + "advances one per frame")


def _is_run_of(counters: list[int], triggers: list[int]) -> bool:
    """True when ``counters`` equal consecutive entries of ``triggers``."""
    return any(triggers[i:i + len(counters)] == counters for i, c in enumerate(triggers) if c == counters[0])


def ids_item(foreign_frames: int, whose: str) -> CheckItem:
    """*flexlink ids free*: no frame of another node on ``whose`` ids."""
    return CheckItem(IDS_LINE, foreign_frames == 0, f"{foreign_frames} frames on {whose} from another node")


def format_checklist(items: list[CheckItem]) -> list[str]:
    """One ``[PASS]``/``[FAIL]`` line per item, as ``deploy check`` prints them."""
    return [f"  [{'PASS' if item.passed else 'FAIL'}] {item.name}: {item.detail}" for item in items]
