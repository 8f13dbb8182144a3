"""The emulated drives' stop reactions per fault, judged from the plant's truth (lock-step, in-process cores).

    python benchmarks/bench_drive_stops.py [--speed-rad-s 2.0] [--json]

``--json`` keeps the result in ``benchmarks/results/bench_drive_stops.json`` (``docs/measurements.md``).

Each case spins the default beam's hub up to about ``--speed-rad-s`` through the drive's own
interface, then injects the fault and follows the plant for ``FOLLOW_S`` of plant time:

* cia402 (SYNC every period from a master stand-in, RPDO1 controlword + target torque 0 after the
  spin-up): consumer heartbeat loss (the master's heartbeat stops, SYNC and RPDOs go on: the fault
  comes after the 0.3 s consumer time, the hub coasting meanwhile), RPDO watchdog (RPDOs stop, SYNC
  goes on), quick stop (controlword 0x02, 0x605A = 2) and host disable (controlword 0x00, disable
  voltage). The drive's reactions are judged from where they start (the fault detected);
* odrive (estimates every period, Set_Input_Torque answers): watchdog (the client silent), the
  graceful stop an ODrive offers (VELOCITY_CONTROL, Set_Input_Vel 0; here under "quick stop": CANSimple
  has no quick stop, its Estop is an IDLE like the watchdog's) and host disable (Set_Axis_State IDLE).

Judged by ``hil.nodes.safe_stop.StopRecord`` from the plant's state: hub rate at the fault, the time
after which |hub rate| stayed below 0.01 rad/s (``standstill_s``; "-" if it never did within
``FOLLOW_S``), the time after which the 0.1 s mean rate did (``settled_s``), the hub angle travelled
from the fault to that settled standstill and the drift after it. Consumer heartbeat loss does not
exist for an ODrive (CANSimple has no heartbeat consumer; its watchdog covers a silent master).
"""

from __future__ import annotations

import argparse
import struct

from hil.can.secoc import Key
from hil.core.settings import prepare
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import EmulatedCiA402Plant
from hil.nodes.drives.emulated_odrive import EmulatedODrivePlant
from hil.nodes.safe_stop import StopRecord
from hil.rig.scenario import scenario_from_dict, with_overrides

FOLLOW_S = 4.0
NODE = 1
MASTER = 127
KEY = Key(bytes(16))
SPIN_TORQUE_NM = 0.3


def _parts(profile: str):
    scenario = scenario_from_dict(with_overrides({"name": "stops", "controller": "fixed", "duration_s": 10.0},
                                                 drive=profile))
    return prepare(scenario.settings)


def _record(node, cause: str, function: str) -> StopRecord:
    sample = node.plant.sample()
    return StopRecord(cause, function, sample.time_s, node.safe_stop.hub_rate_rad_s(sample), sample.hub_angle_rad,
                      node.plant.config.period_s)


def _observe(node, record: StopRecord) -> None:
    sample = node.plant.sample()
    record.observe(sample.time_s, sample.hub_angle_rad, node.safe_stop.hub_rate_rad_s(sample))


def _spin_periods(node, speed_rad_s: float) -> int:
    """Periods of ``SPIN_TORQUE_NM`` that bring the rigid arm to ``speed_rad_s``."""
    inertia = node.plant.config.beam.rigid_inertia_kgm2
    return max(1, round(speed_rad_s * inertia / SPIN_TORQUE_NM / node.plant.config.period_s))


# -- cia402 ---------------------------------------------------------------------------------------------------
def _cia402(fault: str, speed_rad_s: float) -> dict[str, object]:
    parts = _parts("cia402")
    node = EmulatedCiA402Plant(parts.plant, parts.reference, 0, NODE, key=KEY)
    period_s = node.plant.config.period_s
    now = {"s": 0.0}

    def sdo(index: int, subindex: int, data: bytes) -> None:
        node.on_frame(cia301.sdo_download(NODE, index, subindex, data), now["s"])

    def period(rpdo: bytes | None, heartbeat: bool = True) -> None:
        now["s"] += period_s
        if heartbeat and round(now["s"] / period_s) % 12 == 0:
            node.on_frame(cia301.heartbeat(MASTER, cia301.STATE_OPERATIONAL), now["s"])
        node.on_frame(cia301.sync(None), now["s"])
        if rpdo is not None:
            node.on_frame(cia301.frame(cia301.RPDO1_BASE + NODE, rpdo), now["s"])
        for tick in range(1, 9):  # the I/O loop polls every millisecond
            node.poll(now["s"] + tick * 0.001)

    sdo(0x6060, 0, struct.pack("<b", states.MODE_CYCLIC_SYNCHRONOUS_TORQUE))
    for controlword in (states.CW_SHUTDOWN, states.CW_SWITCH_ON, states.CW_ENABLE_OPERATION):
        sdo(0x6040, 0, struct.pack("<H", controlword))
    node.on_frame(cia301.nmt(cia301.NMT_START, NODE), now["s"])
    spin = struct.pack("<Hh", states.CW_ENABLE_OPERATION, round(SPIN_TORQUE_NM * 1000))
    hold = struct.pack("<Hh", states.CW_ENABLE_OPERATION, 0)
    for _ in range(_spin_periods(node, speed_rad_s)):
        period(spin)
    period(hold)
    record = _record(node, fault, "")  # the coasting cases are judged from here
    if fault == "quick stop":
        sdo(0x6040, 0, struct.pack("<H", states.CW_QUICK_STOP))
    elif fault == "host disable":
        sdo(0x6040, 0, struct.pack("<H", states.CW_DISABLE_VOLTAGE))
    for _ in range(round(FOLLOW_S / period_s)):
        if fault == "consumer heartbeat loss":
            period(hold, heartbeat=False)
        elif fault == "watchdog":
            period(None)
        else:
            period(struct.pack("<Hh", states.CW_QUICK_STOP if fault == "quick stop" else 0, 0))
        _observe(node, record)
    travelled = _travelled_rad(node, record)
    ours = node.safe_stop.records[-1] if node.safe_stop.records else None
    if ours is not None and ours.function != "STO":
        record = ours  # the drive's own record: from the reaction's start
    else:
        record.function = "STO (coast)"
    return {"profile": "cia402", "case": fault, "reaction": _cia402_reaction(fault, node), **_figures(record),
            "travelled_rad": travelled}


def _cia402_reaction(fault: str, node: EmulatedCiA402Plant) -> str:
    return {"consumer heartbeat loss": "EMCY 0x8130, 0x605E = 2: FAULT REACTION ACTIVE, quick stop ramp, FAULT",
            "watchdog": "EMCY 0x8250, 0x605E = 2: FAULT REACTION ACTIVE, quick stop ramp, FAULT",
            "quick stop": "QUICK STOP ACTIVE, 0x605A = 2: quick stop ramp, SWITCH ON DISABLED",
            "host disable": "disable voltage: SWITCH ON DISABLED, torque off"}[fault] + f" (ends in {node.state})"


# -- odrive ---------------------------------------------------------------------------------------------------
def _odrive(fault: str, speed_rad_s: float) -> dict[str, object]:
    parts = _parts("odrive")
    node = EmulatedODrivePlant(parts.plant, parts.reference, 0, NODE, key=KEY)
    node.on_frame(cansimple.set_axis_state(NODE, cansimple.AXIS_STATE_CLOSED_LOOP), 0.0)
    node.on_frame(cansimple.set_controller_mode(NODE), 0.0)

    def period(*frames) -> None:
        node.begin_sample(0.0)
        for frame in frames:
            node.on_frame(frame, 0.0)
        node.end_sample()

    for _ in range(_spin_periods(node, speed_rad_s)):
        period(cansimple.set_input_torque(NODE, SPIN_TORQUE_NM))
    period(cansimple.set_input_torque(NODE, 0.0))
    record = _record(node, fault, "")
    if fault == "quick stop":
        node.on_frame(cansimple.set_controller_mode(NODE, cansimple.CONTROL_MODE_VELOCITY), 0.0)
    elif fault == "host disable":
        node.on_frame(cansimple.set_axis_state(NODE, cansimple.AXIS_STATE_IDLE), 0.0)
    for _ in range(round(FOLLOW_S / node.plant.config.period_s)):
        period(*([cansimple.set_input_vel(NODE, 0.0)] if fault == "quick stop" else []))
        _observe(node, record)
    record.function = "velocity 0 (drive loop)" if fault == "quick stop" else "STO (coast)"
    reaction = {"watchdog": "WATCHDOG_TIMER_EXPIRED, IDLE", "quick stop": "VELOCITY_CONTROL, Set_Input_Vel 0",
                "host disable": "Set_Axis_State IDLE"}[fault]
    return {"profile": "odrive", "case": fault, "reaction": reaction, **_figures(record),
            "travelled_rad": _travelled_rad(node, record)}


def _travelled_rad(node, record: StopRecord) -> float:
    """The hub angle [rad] travelled from the fault to the end of ``FOLLOW_S`` (truth)."""
    return node.plant.sample().hub_angle_rad - record.hub_angle_at_fault_rad


def _figures(record: StopRecord) -> dict[str, object]:
    figures = record.as_dict()
    return {key: figures[key] for key in ("function", "hub_rate_at_fault_rad_s", "standstill_s", "settled_s",
                                          "stopping_angle_rad", "drift_rad")}


CASES = [("cia402", f) for f in ("consumer heartbeat loss", "watchdog", "quick stop", "host disable")] + [
    ("odrive", f) for f in ("watchdog", "quick stop", "host disable")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--speed-rad-s", type=float, default=2.0, help="hub speed at the fault (about) [rad/s]")
    parser.add_argument("--json", action="store_true", help="print the result as JSON (and keep it in results/)")
    args = parser.parse_args()
    rows = [(_cia402 if profile == "cia402" else _odrive)(fault, args.speed_rad_s) for profile, fault in CASES]
    if args.json:
        from _results import publish

        publish("bench_drive_stops", {"speed_rad_s": args.speed_rad_s, "follow_s": FOLLOW_S, "rows": rows})
        return

    def fmt(value: object, unit: str = "") -> str:
        return "-" if value is None else f"{value:.3f}{unit}" if isinstance(value, float) else str(value)

    print("| profile | fault | reaction | stop | hub rate at fault | standstill (|rate| < 0.01) | settled (0.1 s mean) "
          "| stopping angle | drift after | travelled in 4 s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['profile']} | {r['case']} | {r['reaction']} | {r['function']} | "
              f"{fmt(r['hub_rate_at_fault_rad_s'], ' rad/s')} | {fmt(r['standstill_s'], ' s')} | "
              f"{fmt(r['settled_s'], ' s')} | {fmt(r['stopping_angle_rad'], ' rad')} | {fmt(r['drift_rad'], ' rad')} | "
              f"{fmt(r['travelled_rad'], ' rad')} |")


if __name__ == "__main__":
    main()
