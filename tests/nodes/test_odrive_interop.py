"""odrive-can's own ODriveCAN client (third-party code, PyPI ``odrive-can``, CANSimple 0.6.10 DBC)
drives the standalone emulated ODrive (over python-can's ``virtual`` bus, the UDS broker and vcan0) in the order of ODrive's own CAN
example (closed loop first, then the control mode): torque control, then velocity to zero, reads its
encoder estimates, and sees its watchdog trip when it stops sending."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from hil.can.fault_injection import SendPath
from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cansimple
from hil.nodes.drives.emulated_odrive import EmulatedODrivePlant
from hil.nodes.plant_node import run_realtime, wait_for_controller
from hil.rig.scenario import scenario_from_dict

odrive = pytest.importorskip("odrive_can.odrive")
NODE = 5
WATCHDOG_S = 0.3  # longer than the 0.1 s heartbeat the client waits for before it sends a torque


def _serve(node, bus, stop):
    path = SendPath(bus, (), seed=1)
    try:
        if wait_for_controller(node, bus, path, 20.0):
            run_realtime(node, bus, path, 10_000, stop.is_set)
    finally:
        bus.shutdown()


async def _client(results, bus, node):
    client = odrive.ODriveCAN(axis_id=NODE, can_bus=bus)
    positions = []
    client.feedback_callback = lambda msg, _: positions.append(msg.data["Pos_Estimate"])
    await client.start()
    results["state_before"] = client.axis_state
    await client.set_axis_state("CLOSED_LOOP_CONTROL")  # the ODrive CAN example's order: closed loop, then mode
    client.set_controller_mode("TORQUE_CONTROL", "PASSTHROUGH")
    results["state_running"] = client.axis_state
    for _ in range(20):  # 0.2 s of +0.1 N*m, fed faster than the watchdog
        client.set_input_torque(0.1)
        await asyncio.sleep(0.01)
    results["positions"] = list(positions)
    results["requested"] = await client.get_encoder_estimates()  # an RTR request, answered as the firmware does
    client.set_controller_mode("VELOCITY_CONTROL", "VEL_RAMP")  # the graceful stop: velocity to zero
    stop_from = node.plant.periods
    while node.plant.periods < stop_from + 250:  # 2 s of plant time (a loaded machine runs it slower)
        client.set_input_vel(0.0)
        await asyncio.sleep(0.01)
    results["stopping"] = node.log.column("hub_rad")[-30:].tolist()  # the plant's truth, the last 0.24 s
    results["axis_after_stop"] = (node.axis_state, node.axis_error, node.control_mode, node.tripped)
    deadline = time.monotonic() + 10.0  # silence: the drive's watchdog must trip (in plant time)
    while not node.tripped and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
    await client.wait_for_heartbeat()  # the next one after the trip
    results["heartbeat"] = dict(client._last_heartbeat.data)
    try:
        client.check_errors()
        results["error"] = None
    except odrive.DriveError as err:
        results["error"] = str(err)
    client._running = False


def test_odrive_can_client_drives_the_emulated_odrive(bus_factory) -> None:
    parts = prepare(scenario_from_dict({"name": "interop", "drive": {"profile": "odrive", "node_id": NODE}}).settings)
    node = EmulatedODrivePlant(parts.plant, parts.reference, 0, NODE, watchdog_timeout_s=WATCHDOG_S, key=Key(bytes(16)))
    stop = threading.Event()
    server = threading.Thread(target=_serve, args=(node, bus_factory(), stop), daemon=True)
    server.start()
    results = {}
    client_bus = bus_factory()
    try:
        asyncio.run(asyncio.wait_for(_client(results, client_bus, node), 20.0))
    finally:
        stop.set()
        server.join(5.0)
        client_bus.shutdown()
    assert results["state_before"] == "IDLE" and results["state_running"] == "CLOSED_LOOP_CONTROL"
    positions = results["positions"]
    assert len(positions) >= 10
    assert positions[-1] > positions[0]  # +0.1 N*m turns the hub the positive way
    assert results["requested"]["Pos_Estimate"] >= positions[0]
    assert results["axis_after_stop"] == (cansimple.AXIS_STATE_CLOSED_LOOP, 0, cansimple.CONTROL_MODE_VELOCITY, False)
    stopping = results["stopping"]  # 2 s after velocity 0 (standstill after 1.65 s from 2.9 rad/s): the hub still
    assert max(stopping) - min(stopping) < 0.002
    assert results["heartbeat"]["Axis_State"] == "IDLE"
    assert "WATCHDOG_TIMER_EXPIRED" in str(results["heartbeat"]["Axis_Error"]) and results["error"]
    assert node.tripped and node.axis_error & cansimple.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
