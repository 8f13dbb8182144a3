"""What a deploy run's report shows: its trajectory from the decoded drive topics, and its verdict.

``deploy_trajectory(run, run_config)``: one row per drive feedback sample (``/drive/feedback``) with
the ``hil.logs.digest.TRUTH_COLUMNS``: ``time_s`` from the first frame [s], ``hub_rad`` (the drive's
position through the gear ratio), ``reference_rad`` (the host's last Setpoint before it, encoder
counts x rad per count), ``applied_torque_nm`` (the last torque commanded to the drive, held;
``torque_q15`` its Q15 fraction of the controller's limit) and ``tip_rad``: the tip as the
controller estimates it, hub + sum of ``tip_gain_rad_per_count`` x (ADC code - ``strain_offset_counts``)
of the sample's GaugeFrame (the one whose ``sync_counter`` is the sample's trigger mod 256, the
nearest in time; NaN without one). A real drive has no tip truth: tracking figures are of this estimate.

``deploy_roundtrips_s(run)``: drive feedback -> torque command to the drive [s], on the tap's
timestamps (what the controller process added, between the frame's arrival and its answer).

``deploy_verdict(run, run_config, summary, trajectory)``: what a deploy run passes on — it ran its
duration (``stopped_by`` = duration), its log is complete, the controller never reported FAULT,
the drive reported no fault (none in the summary, no faulted feedback sample, no EMCY with an error
code, no ODrive heartbeat with an axis error), and the decoded
hub angle and velocity stayed within the run's stop limits. ``{"passed", "criteria": [{name,
passed, measured, limit}]}``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from firmware_model.c_params import config_from_dict
from firmware_model.interface import ControllerState
from hil.can.contract import SYNC_COUNTER_MODULUS
from hil.logs.digest import RunDigest
from hil.logs.drive_log import COMMAND_TOPIC, FEEDBACK_TOPIC

Q15_ONE = 32768
GAUGE_TOPIC, SETPOINT_TOPIC = "/can/GaugeFrame", "/can/Setpoint"
GAUGE_MATCH_PERIODS = 3
"""A GaugeFrame pairs with a feedback sample of its trigger counter at most this many periods away."""


def _held(times_ns: np.ndarray, at_ns: np.ndarray, values: np.ndarray, before: float) -> np.ndarray:
    """The last of ``values`` (logged at ``times_ns``) at or before each of ``at_ns``; ``before`` where none was."""
    index = np.searchsorted(times_ns, at_ns, side="right") - 1
    return np.where(index >= 0, values[np.clip(index, 0, None)] if len(values) else before, before)


def deploy_trajectory(run: RunDigest, run_config: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The trajectory columns of a deploy run (module docstring); empty columns without feedback."""
    config = config_from_dict(run_config["controller_config"])
    feedback = run.deploy.get(FEEDBACK_TOPIC)
    if feedback is None or run.start_ns is None:
        return {name: np.zeros(0) for name in ("time_s", "reference_rad", "hub_rad", "tip_rad", "torque_q15",
                                               "applied_torque_nm")}
    t_ns, hub = feedback["t_ns"], feedback["hub_rad"]
    empty = {"t_ns": np.zeros(0)}
    setpoint = run.deploy.get(SETPOINT_TOPIC, empty | {"tip_setpoint_counts": np.zeros(0)})
    command = run.deploy.get(COMMAND_TOPIC, empty | {"torque_nm": np.zeros(0)})
    reference = _held(setpoint["t_ns"], t_ns, setpoint["tip_setpoint_counts"], 0.0) * config.rad_per_count
    torque = np.nan_to_num(_held(command["t_ns"], t_ns, command["torque_nm"], 0.0))
    q15 = np.clip(np.round(torque / config.torque_limit_nm * Q15_ONE), -Q15_ONE, Q15_ONE - 1)
    return {"time_s": (t_ns - run.start_ns) * 1e-9, "reference_rad": reference, "hub_rad": hub,
            "tip_rad": hub + _deflection_rad(run, feedback, config), "torque_q15": q15, "applied_torque_nm": torque}


def _deflection_rad(run: RunDigest, feedback: Mapping[str, np.ndarray], config: Any) -> np.ndarray:
    """The controller's tip-minus-hub estimate [rad] per feedback sample from its GaugeFrame (NaN: none)."""
    gauges = run.deploy.get(GAUGE_TOPIC)
    deflection = np.full(len(feedback["t_ns"]), math.nan)
    if gauges is None:
        return deflection
    adc = np.stack([gauges["strain_adc_0"], gauges["strain_adc_1"]])[:config.gauge_count]
    gains = np.asarray(config.tip_gain_rad_per_count, dtype=float)[:, None]
    offsets = np.asarray(config.strain_offset_counts, dtype=float)[:, None]
    per_frame = np.sum(gains * (adc - offsets), axis=0)
    window_ns = GAUGE_MATCH_PERIODS * config.period_s * 1e9
    counters = gauges["sync_counter"]
    for counter in np.unique(counters):
        frames = np.flatnonzero(counters == counter)
        samples = np.flatnonzero(feedback["trigger"] % SYNC_COUNTER_MODULUS == counter)
        if not len(samples):
            continue
        times = gauges["t_ns"][frames]
        nearest = np.clip(np.searchsorted(times, feedback["t_ns"][samples]), 0, len(frames) - 1)
        earlier = np.clip(nearest - 1, 0, None)
        pick = np.where(np.abs(times[earlier] - feedback["t_ns"][samples]) < np.abs(times[nearest] -
                        feedback["t_ns"][samples]), earlier, nearest)
        close = np.abs(times[pick] - feedback["t_ns"][samples]) <= window_ns
        deflection[samples[close]] = per_frame[frames[pick[close]]]
    return deflection


def deploy_roundtrips_s(run: RunDigest) -> np.ndarray:
    """Drive feedback -> the next torque command to the drive, on the tap's timestamps [s]: one value per feedback
    sample answered before the next one arrived."""
    feedback, command = run.deploy.get(FEEDBACK_TOPIC), run.deploy.get(COMMAND_TOPIC)
    if feedback is None or command is None:
        return np.zeros(0)
    fed, sent = feedback["t_ns"], command["t_ns"]
    index = np.searchsorted(sent, fed, side="left")
    answered = index < len(sent)
    following = np.append(fed[1:], np.inf)
    answered[answered] &= sent[index[answered]] < following[answered]
    return (sent[index[answered]] - fed[answered]) * 1e-9


def deploy_verdict(run: RunDigest, run_config: Mapping[str, Any], summary: Mapping[str, Any] | None,
                   trajectory: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The verdict of a deploy run (module docstring)."""
    summary = summary or {}
    limits = run_config.get("limits") or {}
    feedback = run.deploy.get(FEEDBACK_TOPIC, {})
    hub = np.abs(trajectory["hub_rad"])
    velocity = np.abs(feedback.get("hub_velocity_rad_s", np.zeros(0)))
    faults_seen = int(np.nansum(feedback.get("drive_fault", np.zeros(0))))
    fault_states = sum(1 for _t, state in run.states if state == ControllerState.FAULT)
    criteria = [
        _criterion("ran its duration", summary.get("stopped_by") == "duration", summary.get("stopped_by"), "duration"),
        _criterion("log complete", run.complete, run.complete, True),
        _criterion("no controller FAULT", fault_states == 0, fault_states, 0),
        _criterion("no drive fault", faults_seen == 0 and run.drive_fault_reports == 0
                   and str(summary.get("drive_faults", "0")) == "0" and summary.get("drive_fault") in (None, "None"),
                   {"faulted feedback samples": faults_seen, "fault reports": run.drive_fault_reports,
                    "summary": summary.get("drive_fault")}, 0),
        _criterion("|hub angle| within the limit [rad]", _within(hub, limits.get("hub_angle_rad")),
                   _max(hub), limits.get("hub_angle_rad")),
        _criterion("|hub velocity| within the limit [rad/s]", _within(velocity, limits.get("hub_velocity_rad_s")),
                   _max(velocity), limits.get("hub_velocity_rad_s")),
    ]
    return {"passed": all(c["passed"] for c in criteria), "criteria": criteria}


def _criterion(name: str, passed: bool, measured: Any, limit: Any) -> dict[str, Any]:
    return {"name": name, "passed": bool(passed), "measured": measured, "limit": limit}


def _max(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if len(finite) else None


def _within(values: np.ndarray, limit: float | None) -> bool:
    peak = _max(values)
    return limit is None or peak is None or peak <= limit

