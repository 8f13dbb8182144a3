"""The id plan of a shared bus: which 11-bit ids each role (flexlink arm, gauge node, CANopen
master, CiA 402 drive, ODrive) uses, and a check that no two roles share one.

* **flexlink** (host, controller, flexlink plant; node id n = 0..7): the DBC's ids + n, all in
  0x680..0x6FF (``hil.can.protocol``); the **gauge node** of arm n sends GaugeFrame 0x6A0 + n.
* **CANopen** (CiA 301 predefined connection set): NMT 0x000 and SYNC 0x080 from the master,
  the master's own heartbeat 0x700 + its node id; a drive with node id d (1..127) uses EMCY
  0x080 + d, TPDO1..4 0x180/0x280/0x380/0x480 + d, RPDO1..4 0x200/0x300/0x400/0x500 + d,
  SDO 0x580 + d / 0x600 + d, heartbeat 0x700 + d. ``CANOPEN_RESERVED`` is the union over all
  node ids (plus TIME 0x100 and LSS 0x7E4/0x7E5): a bus that may carry any CANopen node.
* **ODrive CANSimple**: node o (0..63) owns ``o << 5 | cmd`` for cmd 0..31, i.e. 32 ids.
  On a bus that also carries a CANopen network (any node id) and flexlink, only
  ``ODRIVE_SHARED_BUS_NODE_IDS`` (1-3, 9-11, 60-62) are free; 52-55 are the flexlink block.
"""

from __future__ import annotations

from collections.abc import Mapping

from hil.can.protocol import database, frame_id

CANOPEN_NMT = 0x000
CANOPEN_SYNC = 0x080
CANOPEN_TIME = 0x100
CANOPEN_LSS = (0x7E4, 0x7E5)
CANOPEN_NODE_ID_MAX = 127
ODRIVE_NODE_ID_MAX = 63
ODRIVE_CMD_BITS = 5

DEFAULT_FLEXLINK_NODE_ID = 0
DEFAULT_CIA402_NODE_ID = 1
DEFAULT_MASTER_NODE_ID = 127
DEFAULT_ODRIVE_NODE_ID = 1

_CANOPEN_NODE_BASES = (0x080, 0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500, 0x580, 0x600, 0x700)


def _check(name: str, value: int, low: int, high: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} is not allowed; allowed {low} <= {name} <= {high}")


def flexlink_ids(node_id: int = DEFAULT_FLEXLINK_NODE_ID) -> frozenset[int]:
    """Every flexlink DBC id of arm ``node_id`` except the gauge node's GaugeFrame."""
    return frozenset(frame_id(m.name, node_id) for m in database().messages if m.name != "GaugeFrame")


def gauge_ids(node_id: int = DEFAULT_FLEXLINK_NODE_ID) -> frozenset[int]:
    """The id the gauge node of arm ``node_id`` sends (GaugeFrame)."""
    return frozenset({frame_id("GaugeFrame", node_id)})


def canopen_master_ids(master_node_id: int = DEFAULT_MASTER_NODE_ID) -> frozenset[int]:
    """NMT, SYNC and the master's heartbeat (0x700 + ``master_node_id``)."""
    _check("master_node_id", master_node_id, 1, CANOPEN_NODE_ID_MAX)
    return frozenset({CANOPEN_NMT, CANOPEN_SYNC, 0x700 + master_node_id})


def cia402_drive_ids(node_id: int = DEFAULT_CIA402_NODE_ID) -> frozenset[int]:
    """EMCY, the four TPDOs and RPDOs, both SDO channels and the heartbeat of drive ``node_id``."""
    _check("cia402 node_id", node_id, 1, CANOPEN_NODE_ID_MAX)
    return frozenset(base + node_id for base in _CANOPEN_NODE_BASES)


def odrive_ids(node_id: int = DEFAULT_ODRIVE_NODE_ID) -> frozenset[int]:
    """The 32 ids ``node_id << 5 | cmd`` of ODrive node ``node_id``."""
    _check("odrive node_id", node_id, 0, ODRIVE_NODE_ID_MAX)
    return frozenset((node_id << ODRIVE_CMD_BITS) | cmd for cmd in range(1 << ODRIVE_CMD_BITS))


def canopen_reserved_ids() -> frozenset[int]:
    """Every id a CANopen network may use with the predefined connection set (any node id)."""
    ids = {CANOPEN_NMT, CANOPEN_SYNC, CANOPEN_TIME, *CANOPEN_LSS}
    for node in range(1, CANOPEN_NODE_ID_MAX + 1):
        ids |= {base + node for base in _CANOPEN_NODE_BASES}
    return frozenset(ids)


def odrive_shared_bus_node_ids() -> tuple[int, ...]:
    """ODrive node ids whose 32 ids avoid every CANopen id and the whole flexlink block."""
    taken = canopen_reserved_ids() | frozenset(range(0x680, 0x700))
    return tuple(n for n in range(ODRIVE_NODE_ID_MAX + 1) if not odrive_ids(n) & taken)


def default_roles() -> dict[str, frozenset[int]]:
    """The roles of a bus with every kind of node at its default node id."""
    return {
        "flexlink": flexlink_ids(),
        "gauge": gauge_ids(),
        "canopen_master": canopen_master_ids(),
        "cia402_drive": cia402_drive_ids(),
        "odrive": odrive_ids(),
    }


def collisions(roles: Mapping[str, frozenset[int]]) -> dict[tuple[str, str], list[int]]:
    """For every pair of roles that share ids, the shared ids (sorted); empty when the plan is clean."""
    names = sorted(roles)
    shared = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            common = roles[a] & roles[b]
            if common:
                shared[(a, b)] = sorted(common)
    return shared
