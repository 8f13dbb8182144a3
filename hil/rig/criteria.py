"""Pass criteria of a HIL run: node exits, time budget, parameter answers, faults, metrics, deadlines.

``evaluate`` returns every criterion the run is judged by, each as ``{name, limit, measured,
passed}`` (the summary's ``criteria``), and the failure messages of those that did not hold. A
run PASSES only if every criterion held. Two criteria apply by default:

- ``converged``: the ``hil.core.metrics`` verdict (the last 3 complete steps settled). A run too
  short for 3 steps is not a pass. A scenario opts out with ``require_converged = false``; the
  criterion is then listed with limit "not required".
- ``deadline misses``: real time, at most ``DEADLINE_MISSES_PER_MINUTE`` per started minute of
  simulated running; lock-step, 0 samples left unanswered (the lock-step plant waits for every
  answer, so an unanswered sample is a lost or late torque frame). ``max_deadline_misses`` sets
  another allowance.
- ``bus attacks``: no SecOcAuth that authenticated nothing, no second sender (``conflicting``), no
  torque frame outside RUN, no parameter change the host did not make, and no E2E-refused frame on a
  control id (not judged when the scenario injects link faults, which cause exactly those); the
  summary's ``security`` lists the counts (``docs/security.md``).
- ``mode commands answered``: every ModeCommand of the host was answered (after retries), and no
  disable left the controller in RUN.
"""

from __future__ import annotations

import math
from typing import Any

from hil.can.contract import AckResult
from hil.core.display import figure
from hil.rig.host import ACK_RESULTS
from hil.rig.scenario import PassCriteria, Scenario

DEADLINE_MISSES_PER_MINUTE = 1
"""Default real-time allowance: deadline misses per started minute of running."""


def evaluate(scenario: Scenario, summary: dict[str, Any], plant: dict | None, controller: dict | None,
             tap: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """(criteria, failure messages) of a finished run; see the module docstring."""
    rows: list[tuple[dict[str, Any], str]] = []

    def check(name: str, limit: Any, measured: Any, passed: bool, failure: str) -> None:
        rows.append(({"name": name, "limit": limit, "measured": measured, "passed": bool(passed)}, failure))

    harness = summary["harness"]
    check("harness overruns (run valid)", 0, harness["overruns"], not summary["invalid"],
          f"INVALID run: {harness['overruns']} harness overrun(s) (plant {harness['plant_overruns']}: "
          f"worst sample start {_ms(harness['worst_lateness_s'])} late; controller process "
          f"{harness['controller_overruns']}: worst loop gap {_ms(harness['worst_controller_gap_s'])}), "
          f"beyond the {_ms(harness['horizon_s'])} horizon — a host stall, says nothing about the controller")
    codes = summary["exit_codes"]
    check("plant node exit code", 0, codes["plant"], plant is not None and codes["plant"] == 0,
          f"plant node failed (exit {codes['plant']})")
    check("controller node exit code", 0, codes["controller"],
          controller is not None and codes["controller"] in (0, None),
          f"controller node failed (exit {codes['controller']})")
    check("finished in time", True, not tap["timed_out"], not tap["timed_out"], "the run did not finish in time")
    interrupted = bool(tap.get("interrupted"))
    check("not interrupted", False, interrupted, not interrupted, "interrupted (Ctrl-C) before the end of the run")
    commands = summary["parameters"]
    failed_commands = parameter_failures(commands)
    check("parameter commands accepted", "all", f"{commands['accepted']} of {len(commands['commands'])} sent, "
          f"{commands['not_sent']} not sent", not failed_commands, "; ".join(failed_commands))
    _mode_criterion(scenario, summary, check)
    if plant is not None and controller is not None:
        _attack_criterion(scenario, summary, check)
        _fault_criterion(scenario.passes, summary, check)
        _metric_criteria(scenario.passes, summary, check)
        _deadline_criterion(scenario, summary, check)
    criteria = [row for row, _ in rows]
    return criteria, [failure for row, failure in rows if not row["passed"]]


def _ms(seconds: float | None) -> str:
    return figure(None if seconds is None else seconds * 1e3, ".1f", "ms", "not reported")


def parameter_failures(parameters: dict[str, Any]) -> list[str]:
    """One failure per host command not answered *accepted*, and one for commands never sent."""
    failures = [f"parameter command {c['command']} was {c['result']}" for c in parameters["commands"]
                if c["result"] != ACK_RESULTS[AckResult.ACCEPTED]]
    if parameters["not_sent"]:
        failures.append(f"{parameters['not_sent']} parameter command(s) were never sent (the run ended first)")
    return failures


def _mode_criterion(scenario: Scenario, summary: dict[str, Any], check) -> None:
    """Unanswered commands are not judged when link faults may silence the controller's answers."""
    modes = summary.get("mode_commands") or {"sent": 0, "retries": 0, "failures": []}
    silenced = bool(scenario.faults_of("controller"))
    failures = [f for f in modes["failures"] if not (silenced and "unanswered" in f)]
    limit = "all, state following" + (" (unanswered: not judged, link faults on the controller)" if silenced else "")
    check("mode commands answered", limit, f"{modes['sent']} sent, {modes['retries']} retries, "
          f"{len(modes['failures'])} failed", not failures, "; ".join(failures))


def _attack_criterion(scenario: Scenario, summary: dict[str, Any], check) -> None:
    found = summary["security"]
    judged = ["unauthenticated", "conflicting", "torque_outside_run", "unexpected_parameter_changes"]
    if not scenario.link_faults:
        judged += ["refused", "torque_unauthenticated"]  # a link fault can drop a torque authenticator too
    seen = {k: found.get(k, 0) for k in judged if found.get(k, 0)}  # a summary of version 4 has no torque count
    measured = ", ".join(f"{k} {found.get(k, 0)}" for k in judged)
    limit = "0 each" + ("" if "refused" in judged else " (refused, torque unauthenticated: not judged, link faults injected)")
    check("bus attacks", limit, measured, not seen,
          "bus attack seen: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in seen.items()))


def _fault_criterion(passes: PassCriteria, summary: dict[str, Any], check) -> None:
    detected = summary["faults_detected"]
    controller_trips = detected["plant_watchdog_trips"] - summary["harness"]["watchdog_trips"]  # not the harness's own
    watchdog, timeout = controller_trips > 0, detected["controller_sensor_timeouts"] > 0
    faulted = watchdog or timeout or summary["controller_state"] == "FAULT"
    measured = (f"watchdog trips {detected['plant_watchdog_trips']}, sensor timeouts "
                f"{detected['controller_sensor_timeouts']}, controller {summary['controller_state']}")
    expected = {"none": (not faulted, f"unexpected FAULT ({measured})"),
                "plant_watchdog": (watchdog, "expected the plant watchdog to trip; it did not"),
                "controller_sensor_timeout": (timeout, "expected a controller sensor timeout; there was none"),
                "any": (faulted, "expected a FAULT; there was none")}
    passed, failure = expected[passes.expect_fault]
    check("fault", f"expect {passes.expect_fault}", measured, passed, failure)


def _metric_criteria(passes: PassCriteria, summary: dict[str, Any], check) -> None:
    metrics = summary["metrics"]
    if metrics is None:
        needed = passes.require_converged or passes.max_settling_time_s is not None or passes.max_overshoot_pct is not None
        check("metrics", "a reference step", None, not needed, "no metrics (the run has no reference step)")
        return
    if passes.max_settling_time_s is not None:
        settling = metrics["settling_time_s"]
        check("settling time [s]", passes.max_settling_time_s, settling,
              settling is not None and settling <= passes.max_settling_time_s,
              f"settling time {figure(settling, '.4g', 's', metrics.get('settling_time_s_reason'))} "
              f"> {passes.max_settling_time_s} s")
    if passes.max_overshoot_pct is not None:
        overshoot = metrics["overshoot_pct"]
        check("overshoot [%]", passes.max_overshoot_pct, overshoot,
              overshoot is not None and overshoot <= passes.max_overshoot_pct,
              f"overshoot {figure(overshoot, '.3g', '%', metrics.get('overshoot_pct_reason'))} "
              f"> {passes.max_overshoot_pct} %")
    horizon = metrics["horizon"]
    if passes.require_converged:
        check("converged", "last 3 steps settled", horizon, metrics["converged"] is True,
              f"the run did not converge ({horizon})")
    else:
        check("converged", "not required", horizon, True, "")


def deadline_allowance(scenario: Scenario) -> int:
    """Largest number of deadline misses (real time) or unanswered samples (lock-step) the run may have."""
    if scenario.passes.max_deadline_misses is not None:
        return scenario.passes.max_deadline_misses
    if scenario.timing == "lockstep":
        return 0
    return DEADLINE_MISSES_PER_MINUTE * max(1, math.ceil(scenario.settings.duration_s / 60.0 - 1e-9))


def _deadline_criterion(scenario: Scenario, summary: dict[str, Any], check) -> None:
    allowance = deadline_allowance(scenario)
    if scenario.timing == "lockstep":
        name, measured = "unanswered samples (lock-step)", summary["unanswered_samples"]
    else:
        name, measured = "deadline misses", summary["deadline_misses"]
    source = "scenario" if scenario.passes.max_deadline_misses is not None else "default"
    check(name, f"<= {allowance} ({source})", measured, measured is not None and measured <= allowance,
          f"{measured} {name} > {allowance}")
