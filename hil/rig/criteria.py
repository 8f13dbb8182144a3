"""Pass criteria of a HIL run: node exits, time budget, parameter answers, faults, metrics."""

from __future__ import annotations

from typing import Any

from hil.can.contract import AckResult
from hil.rig.host import ACK_RESULTS
from hil.rig.scenario import PassCriteria, Scenario


def failures(scenario: Scenario, summary: dict[str, Any], plant: dict | None, controller: dict | None,
              tap: dict[str, Any]) -> list[str]:
    failures = []
    harness = summary["harness"]
    if summary["invalid"]:
        failures.append(f"INVALID run: {harness['overruns']} harness overrun(s) (plant {harness['plant_overruns']}: "
                        f"worst sample start {_ms(harness['worst_lateness_s'])} late; controller process "
                        f"{harness['controller_overruns']}: worst loop gap {_ms(harness['worst_controller_gap_s'])}), "
                        f"beyond the {_ms(harness['horizon_s'])} horizon — a host stall, says nothing about the controller")
    codes = summary["exit_codes"]
    if plant is None or codes["plant"] != 0:
        failures.append(f"plant node failed (exit {codes['plant']})")
    if controller is None or codes["controller"] not in (0, None):
        failures.append(f"controller node failed (exit {codes['controller']})")
    if tap.get("interrupted"):
        failures.append("interrupted (Ctrl-C) before the end of the run")
    if tap["timed_out"]:
        failures.append("the run did not finish in time")
    failures.extend(parameter_failures(summary["parameters"]))
    if plant is None or controller is None:
        return failures
    passes = scenario.passes
    detected = summary["faults_detected"]
    controller_trips = detected["plant_watchdog_trips"] - harness["watchdog_trips"]  # the harness's own are not the controller's
    watchdog, timeout = controller_trips > 0, detected["controller_sensor_timeouts"] > 0
    faulted = watchdog or timeout or summary["controller_state"] == "FAULT"
    if passes.expect_fault == "none" and faulted:
        failures.append(f"unexpected FAULT (watchdog trips {detected['plant_watchdog_trips']}, sensor timeouts "
                        f"{detected['controller_sensor_timeouts']}, controller {summary['controller_state']})")
    elif passes.expect_fault == "plant_watchdog" and not watchdog:
        failures.append("expected the plant watchdog to trip; it did not")
    elif passes.expect_fault == "controller_sensor_timeout" and not timeout:
        failures.append("expected a controller sensor timeout; there was none")
    elif passes.expect_fault == "any" and not faulted:
        failures.append("expected a FAULT; there was none")
    failures.extend(_metric_failures(passes, summary))
    return failures


def _ms(seconds: float | None) -> str:
    return "n/a" if seconds is None else f"{seconds * 1e3:.1f} ms"


def parameter_failures(parameters: dict[str, Any]) -> list[str]:
    """One failure per host command not answered *accepted*, and one for commands never sent."""
    failures = [f"parameter command {c['command']} was {c['result']}" for c in parameters["commands"]
                if c["result"] != ACK_RESULTS[AckResult.ACCEPTED]]
    if parameters["not_sent"]:
        failures.append(f"{parameters['not_sent']} parameter command(s) were never sent (the run ended first)")
    return failures


def _metric_failures(passes: PassCriteria, summary: dict[str, Any]) -> list[str]:
    metrics = summary["metrics"]
    failures = []
    needs_metrics = passes.max_settling_time_s is not None or passes.max_overshoot_pct is not None \
        or passes.require_converged
    if needs_metrics and metrics is None:
        return ["no metrics (the run has no reference step)"]
    if passes.max_settling_time_s is not None:
        settling = metrics["settling_time_s"]
        if settling is None or settling > passes.max_settling_time_s:
            failures.append(f"settling time {settling} s > {passes.max_settling_time_s} s")
    if passes.max_overshoot_pct is not None and metrics["overshoot_pct"] > passes.max_overshoot_pct:
        failures.append(f"overshoot {metrics['overshoot_pct']:.3g} % > {passes.max_overshoot_pct} %")
    if passes.require_converged and not metrics["converged"]:
        failures.append("the run did not converge")
    misses = summary["deadline_misses"]
    if passes.max_deadline_misses is not None and misses is not None and misses > passes.max_deadline_misses:
        failures.append(f"{misses} deadline misses > {passes.max_deadline_misses}")
    return failures
