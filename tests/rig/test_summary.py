"""hil.rig.summary: the controller state of each sample (from its TorqueCommand) reaches the verdict; absent
figures are null beside a reason, and ``flexlink hil run`` prints them as "—" with it."""

import numpy as np

from firmware_model.interface import ControllerState
from hil.cli.hil import _text
from hil.nodes.step_log import STEP_DTYPE
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.rig.summary import summarise

PERIOD_S = 0.008
COUNTERS = dict.fromkeys(("sent", "received", "bad_crc", "stale", "foreign", "lost", "wrong_length", "repeated",
                          "conflicting", "out_of_order", "undecodable"), 0)


class Reports:
    """Node reports of a finished run: the plant's step log at ``step_log``, no other counts."""

    def __init__(self, step_log, lateness=None):
        self.plant = {"step_log": str(step_log), "counters": COUNTERS, "lateness": lateness or {}}

    def exit_codes(self):
        return {"plant": 0, "controller": 0}

    def report(self, name):
        return self.plant if name == "plant" else {"counters": COUNTERS, "state": "FAULT", "fault_code": "SENSOR_TIMEOUT"}


def _tap(answered_states):
    return {"counters": {"bad_crc": 0, "received": 0, "foreign": 0}, "timed_out": False,
            "parameters": {"commands": [], "accepted": 0, "not_sent": 0}, "answered_states": answered_states}


def _step_log(path, seconds=40.0):
    """A 40-s run of 10-s steps (0.5 rad, 0 rad, ...): the tip follows the first step, then rests at 0."""
    rows = np.zeros(round(seconds / PERIOD_S), STEP_DTYPE)
    rows["sample"] = np.arange(len(rows))
    rows["time_s"] = rows["sample"] * PERIOD_S
    rows["reference_rad"] = np.where((rows["time_s"] // 10.0) % 2 == 0, 0.5, 0.0)
    rows["tip_rad"] = np.where(rows["time_s"] < 10.0, 0.5 * (1 - np.exp(-rows["time_s"] / 0.3)), 0.0)
    rows["answered"] = True
    rows.tofile(path)
    return path


def _summary(tmp_path, answered_states, timing="lockstep"):
    scenario = scenario_from_dict(with_overrides({"duration_s": 40.0, "timing": timing}))
    return summarise(scenario, "uds", Reports(_step_log(tmp_path / "plant.steps")), _tap(answered_states))


def test_a_step_the_controller_spent_in_fault_is_not_scored(tmp_path):
    fault_at = round(10.0 / PERIOD_S)
    summary = _summary(tmp_path, [(0, ControllerState.RUN), (fault_at, ControllerState.FAULT)])
    metrics = summary["metrics"]
    assert [s["reason"].split(":")[0] for s in metrics["steps"]][1:] == ["not scored"] * 3
    assert metrics["settling_time_s"] is None and not metrics["converged"]
    text = _text(summary | {"mcap": "run.mcap", "report": "run.report.md"})
    assert ("tip: settling —, overshoot — (not scored: the controller was in FAULT, not RUN, for 10 s of this step), "
            "rms error ") in text
    assert "settling 0.0 s" not in text


def test_without_the_states_the_same_run_scores_the_undriven_steps(tmp_path):
    summary = _summary(tmp_path, [])
    assert summary["metrics"]["settling_time_s"] == 0.0  # the tip at rest inside the band: what the states prevent


def test_a_lockstep_summary_names_its_absent_figures(tmp_path):
    summary = _summary(tmp_path, [(0, ControllerState.RUN)])
    assert summary["deadline_misses"] is None and summary["deadline_misses_reason"] == "lock-step run: no deadlines"
    text = _text(summary | {"mcap": "run.mcap", "report": "run.report.md"})
    assert "lateness — (lock-step run: no deadlines), deadline misses — (lock-step run: no deadlines)" in text
    assert "tip: settling 0.000 s, overshoot 0 %" in text  # to the 8-ms sample
    assert "None" not in text.split("criteria:")[0]
