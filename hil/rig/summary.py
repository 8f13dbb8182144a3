"""A HIL run's summary: the nodes' reports, the tap's counters and the metrics in one dict.

``summarise`` scores the plant's per-step records (its step log; the tap has logged them on
``/plant/truth`` and ``/timing``) and asks ``hil.rig.criteria.evaluate`` for every criterion (``summary["criteria"]``:
name, limit, measured, passed) and the failures; ``passed`` means every criterion held. The
controller state of each record comes from the TorqueCommand answering it (the tap's
``answered_states``): a step the controller did not drive is not scored (``hil.core.metrics``).
An absent figure is ``null`` beside a ``<key>_reason`` (``metrics_reason``, ``deadline_misses_reason``; only
when it is absent).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hil.core.jsonvalue import to_json_value
from hil.core.metrics import VerdictBasis, run_metrics
from hil.core.plant import Plant
from hil.core.settings import verdict_basis
from hil.nodes.step_log import STEP_DTYPE, read_step_log
from hil.nodes.timing import percentiles
from hil.rig.criteria import evaluate
from hil.rig.scenario import Scenario

REJECTION_KEYS = ("wrong_length", "bad_crc", "repeated", "conflicting", "out_of_order", "stale", "undecodable",
                  "foreign")
REFUSED_KEYS = ("wrong_length", "bad_crc", "repeated", "out_of_order")
"""E2E rejections the nodes count on the ids they consume (their receive filters pass nothing else)."""


class NodeReports(Protocol):
    """What the summary needs of the node processes: their exit codes and JSON reports."""

    def exit_codes(self) -> dict[str, int | None]: ...

    def report(self, name: str) -> dict[str, Any] | None: ...


def plant_steps(plant: dict[str, Any] | None) -> np.ndarray:
    """The plant process's per-sample records (``hil.nodes.step_log``), empty when it left none."""
    path = (plant or {}).get("step_log")
    if path is None or not Path(path).is_file():
        return np.zeros(0, STEP_DTYPE)
    return read_step_log(path)


def summarise(scenario: Scenario, transport: str, nodes: NodeReports, tap: dict[str, Any]) -> dict[str, Any]:
    plant, controller = nodes.report("plant"), nodes.report("controller")
    exit_codes = nodes.exit_codes()
    metrics, metrics_reason = None, "the plant node left no report"
    steps = plant_steps(plant)
    if plant is not None:
        states = states_per_sample(tap.get("answered_states", []), steps["sample"])
        metrics, metrics_reason = _metrics(steps, verdict_basis(Plant(scenario.settings.plant)), states)
    lateness = (plant or {}).get("lateness") or {}
    detected = _faults_detected(plant, controller)
    detected["bad_crc_frames"] = tap["counters"]["bad_crc"]
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "transport": transport,
        "timing": scenario.timing,
        "controller": scenario.settings.controller,
        "duration_s": len(steps) * scenario.settings.plant.period_s,
        "period_s": scenario.settings.plant.period_s,
        "unanswered_samples": int(np.count_nonzero(~steps["answered"])),
        "wall_s": (plant or {}).get("loop_wall_s"),
        "metrics": metrics,
        "lateness_s": {k: lateness.get(k) for k in ("p50", "p99", "max")},
        "roundtrip_s": (plant or {}).get("roundtrip_s", percentiles([])),
        "deadline_misses": lateness.get("deadline_misses"),
        "frames": _frames(plant, controller),
        "faults_injected": _faults_injected(scenario, plant, controller),
        "faults_detected": detected,
        "controller_state": (controller or {}).get("state"),
        "controller_fault": (controller or {}).get("fault_code"),
        "exit_codes": exit_codes,
        "tap_frames": tap["counters"]["received"],
        "foreign_frames": tap["counters"]["foreign"],
        "parameters": tap["parameters"],
        "interrupted": tap.get("interrupted", False),
        "harness": _harness(plant, controller),
        "recoveries": tap.get("recoveries", 0),
        "mode_commands": tap.get("mode_commands"),
        "security": security(plant, controller, tap),
        "resyncs": (controller or {}).get("resyncs", 0),
        "watchdog_rearms": (plant or {}).get("rearms", 0),
        "stops": (plant or {}).get("stop_records", []),  # the plant's stop reactions, judged from truth (docs/safety.md)
    }
    if controller is not None and "pil" in controller:
        summary["pil"] = controller["pil"]  # the firmware image's budgets (hil.nodes.pil_node)
    reasons = {"metrics_reason": metrics_reason, "deadline_misses_reason": _no_deadlines(scenario, plant, lateness)}
    summary |= {key: reason for key, reason in reasons.items() if reason is not None}
    summary["invalid"] = summary["harness"]["overruns"] > 0
    summary["criteria"], found = evaluate(scenario, summary, plant, controller, tap)
    summary["failures"] = found
    summary["passed"] = not found
    return summary


def security(plant: dict | None, controller: dict | None, tap: dict[str, Any]) -> dict[str, Any]:
    """What the nodes saw of other senders (``docs/security.md``): the counts the ``bus attacks`` criterion judges.

    unauthenticated: SecOcAuth frames that authenticated nothing (by secured message); conflicting:
    second senders (E2E ``conflicting`` at either node, a second answer to a plant sample); refused:
    E2E rejections on the control ids (wrong_length, bad_crc, repeated, out_of_order); torque_outside_run:
    non-zero TorqueCommands that did not say RUN (not applied); torque_unauthenticated: RUN TorqueCommands the
    plant applied whose SecOcAuth failed or never came (protocol version 5: the plant's own stop);
    unexpected_parameter_changes: parameter
    and weight commands the controller accepted beyond those the host sent and saw accepted;
    out_of_range: frames with a value outside their DBC value table or a non-finite float (nodes and tap).
    """
    plant, controller = plant or {"counters": {}}, controller or {"counters": {}}
    counters = (plant["counters"], controller["counters"])
    host_accepted = sum(c["result"] == "accepted" for c in tap["parameters"]["commands"])
    return {
        "unauthenticated": controller["counters"].get("unauthenticated", 0),
        "unauthenticated_by_message": controller.get("unauthenticated_by_message", {}),
        "unanswered_secured": controller["counters"].get("unanswered", 0),
        "conflicting": sum(c.get("conflicting", 0) for c in counters) + plant.get("conflicts", 0),
        "refused": sum(c.get(k, 0) for c in counters for k in REFUSED_KEYS),
        "torque_outside_run": plant.get("torque_outside_run", 0),
        "torque_unauthenticated": plant.get("torque_auth_failures", 0) + plant.get("torque_auth_missing", 0),
        "unexpected_parameter_changes": max(0, controller.get("param_accepted", 0) - host_accepted),
        "sensor_auth_failures": controller.get("sensor_auth_failures", 0),
        "sensor_fault_frames": plant.get("sensor_fault_frames", 0),
        "sensor_faults_seen": controller.get("sensor_faults", 0),
        "out_of_range": sum(c.get("out_of_range", 0) for c in counters) + tap["counters"].get("out_of_range", 0),
    }


def _harness(plant: dict | None, controller: dict | None) -> dict[str, Any]:
    """Stalls of the harness: the plant's own lateness beyond the watchdog horizon (and the trips it caused),
    and gaps of the controller process's loop beyond its sensor timeout."""
    plant, controller = plant or {}, controller or {}
    plant_overruns, controller_overruns = plant.get("harness_overruns", 0), controller.get("harness_overruns", 0)
    return {"overruns": plant_overruns + controller_overruns, "plant_overruns": plant_overruns,
            "controller_overruns": controller_overruns, "watchdog_trips": plant.get("harness_trips", 0),
            "worst_lateness_s": plant.get("worst_lateness_s"), "worst_controller_gap_s": controller.get("worst_gap_s"),
            "horizon_s": plant.get("watchdog_timeout_s")}


def states_per_sample(changes: list[tuple[int, int]], samples: np.ndarray) -> np.ndarray:
    """The controller state in force at each of ``samples`` (plant sample numbers), from the tap's
    ``(sample, state)`` changes of the TorqueCommands; -1 (unknown) before the first answer."""
    if not changes:
        return np.full(len(samples), -1, dtype=np.int64)
    at, states = np.array(changes, dtype=np.int64).T
    index = np.searchsorted(at, samples, side="right") - 1
    return np.where(index >= 0, states[np.maximum(index, 0)], -1)


def _metrics(steps: np.ndarray, basis: VerdictBasis, states: np.ndarray) -> tuple[dict[str, Any] | None, str | None]:
    """(the run's metrics on the plant's records, None) or (None, why there are none); ``states``: the controller
    state of each record (a step it did not drive is not scored)."""
    if len(steps) < 2:
        return None, f"the plant recorded {len(steps)} sample(s), 2 needed"
    try:
        result = run_metrics(steps["time_s"], steps["tip_rad"], steps["reference_rad"], steps["applied_torque_nm"], basis,
                             states)
    except ValueError as error:
        return None, str(error).removeprefix("run_metrics: ")
    return to_json_value(result.as_dict()), None


def _no_deadlines(scenario: Scenario, plant: dict | None, lateness: dict[str, Any]) -> str | None:
    """Why the summary has no deadline-miss count (None when it has one)."""
    if lateness.get("deadline_misses") is not None:
        return None
    if scenario.timing == "lockstep":
        return "lock-step run: no deadlines"
    return "the plant node reported no lateness" if plant is not None else "the plant node left no report"


def _frames(plant: dict | None, controller: dict | None) -> dict[str, int]:
    """Both nodes' frame counters summed; dropped = rejected (E2E, length) plus foreign."""
    reports = [r["counters"] for r in (plant, controller) if r is not None]
    total = {k: sum(c[k] for c in reports) for k in ("sent", "received", "bad_crc", "stale", "foreign", "lost")}
    total["dropped"] = sum(c[k] for c in reports for k in REJECTION_KEYS)
    return total


def _faults_injected(scenario: Scenario, plant: dict | None, controller: dict | None) -> dict[str, Any]:
    injected: dict[str, Any] = {}
    for name, report in (("plant", plant), ("controller", controller)):
        for kind, count in ((report or {}).get("send_path", {}).get("injected", {})).items():
            injected[f"{name}_{kind}_frames"] = count
    config = scenario.settings.plant
    for target, faults in (("encoder", config.encoder_faults), ("strain", config.strain_faults),
                           ("actuator", config.actuator_faults)):
        for fault in faults:
            key = f"{target}_{fault.kind}"
            injected[key] = injected.get(key, 0) + 1
    return injected


def _faults_detected(plant: dict | None, controller: dict | None) -> dict[str, int]:
    """Detections by the nodes (the bus-wide bad-CRC count comes from the tap, which checks every frame)."""
    plant, controller = plant or {"counters": {}}, controller or {"counters": {}}
    return {
        "lost_frames": plant["counters"].get("lost", 0) + controller["counters"].get("lost", 0),
        "stale_torque_frames": plant.get("stale_torque", 0),
        "plant_watchdog_trips": plant.get("watchdog_trips", 0),
        "controller_sensor_timeouts": controller.get("sensor_timeouts", 0),
    }
