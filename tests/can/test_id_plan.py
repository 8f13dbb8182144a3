"""The shared-bus id plan: no two roles share an id at the default node ids, checked against the
CANopen and ODrive ranges written out here from CiA 301 / ODrive's CANSimple description."""

from __future__ import annotations

import pytest

from hil.can.id_plan import (
    canopen_reserved_ids,
    cia402_drive_ids,
    collisions,
    default_roles,
    flexlink_ids,
    gauge_ids,
    odrive_ids,
    odrive_shared_bus_node_ids,
)
from hil.can.protocol import NODE_ID_MAX

# The list of CANopen ranges (NMT, SYNC, EMCY, TIME, PDOs, SDO, heartbeat) and LSS.
CANOPEN_RANGES = [(0x000, 0x000), (0x080, 0x080), (0x081, 0x0FF), (0x100, 0x100), (0x180, 0x57F),
                  (0x580, 0x67F), (0x701, 0x77F), (0x7E4, 0x7E5)]


def in_canopen_range(can_id: int) -> bool:
    return any(low <= can_id <= high for low, high in CANOPEN_RANGES)


def test_default_roles_share_no_id() -> None:
    roles = default_roles()
    assert collisions(roles) == {}
    every = [i for ids in roles.values() for i in ids]
    assert len(every) == len(set(every))


@pytest.mark.parametrize("node_id", range(NODE_ID_MAX + 1))
def test_flexlink_and_gauge_ids_avoid_every_canopen_range(node_id: int) -> None:
    ids = flexlink_ids(node_id) | gauge_ids(node_id)
    assert not any(in_canopen_range(i) for i in ids)
    assert all(0x680 <= i <= 0x6FF for i in ids)


def test_arms_with_different_node_ids_do_not_collide() -> None:
    roles = {f"arm{n}": flexlink_ids(n) | gauge_ids(n) for n in range(NODE_ID_MAX + 1)}
    assert collisions(roles) == {}


def test_reserved_set_equals_the_written_ranges_restricted_to_used_ids() -> None:
    reserved = canopen_reserved_ids()
    assert all(in_canopen_range(i) for i in reserved)
    assert {0x000, 0x080, 0x100, 0x181, 0x5FF, 0x67F, 0x701, 0x77F} <= reserved


def test_shared_bus_odrive_node_ids_avoid_canopen_and_flexlink() -> None:
    allowed = odrive_shared_bus_node_ids()
    for node in allowed:
        ids = odrive_ids(node)
        assert not any(in_canopen_range(i) or 0x680 <= i <= 0x6FF for i in ids)
    # every other ODrive node id hits one of the ranges: checked from the ranges, not the module
    for node in set(range(64)) - set(allowed):
        assert any(in_canopen_range(i) or 0x680 <= i <= 0x6FF for i in odrive_ids(node))


def test_collisions_are_found() -> None:
    # the pre-version-2 ids: ODrive node 8 owns 0x100..0x11F = TIME and the old TorqueCommand
    found = collisions({"odrive8": odrive_ids(8), "old_torque": frozenset({0x100}),
                        "flexlink": flexlink_ids(0), "odrive52": odrive_ids(52), "drive": cia402_drive_ids(1)})
    assert found[("odrive8", "old_torque")] == [0x100]
    assert ("flexlink", "odrive52") in found
    assert ("drive", "odrive8") not in found


@pytest.mark.parametrize("call, field", [(lambda: odrive_ids(64), "odrive node_id"),
                                         (lambda: cia402_drive_ids(0), "cia402 node_id"),
                                         (lambda: cia402_drive_ids(128), "cia402 node_id")])
def test_bad_node_ids_are_refused(call, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        call()
