"""The ``run_config`` of a deploy run: everything needed to read, report and replay it from its MCAP alone.

``deploy_run_config(scenario, parts, limits, settings_file)`` gathers (JSON-ready):

- ``kind`` ``"deploy"``; ``scenario`` (name) and ``scenario_data`` (the resolved scenario: file and
  command-line overrides, ``hil.rig.scenario.Scenario.data``);
- ``drive``: ``profile`` (odrive | cia402), the drive's ``node_id``, ``fault_at_s``; ``node_id`` the arm's
  flexlink node id (gauge node, TorqueCommand);
- ``controller`` (kind: fixed | float | c | baseline) and ``controller_config`` (every
  ``ControllerConfig`` field, so ``replay`` rebuilds the controller bit for bit), with
  ``torque_limit_nm`` [N*m, at the hub], ``gear_ratio`` (motor revolutions per hub revolution, the
  beam's), ``learning_enabled``, ``period_s`` [s] and ``counts_per_rev`` pulled out for reading;
- ``reference`` (the ``hil.core.reference`` spec the host's Setpoint frames follow), ``duration_s``;
- ``limits`` (the stop bounds: hub angle [rad], hub velocity [rad/s]);
- ``plant_config`` (the model the controller was configured from) and ``verdict_basis``
  (its first-mode frequency [Hz] and torque limit [N*m]) for tracking figures;
- ``settings_file``: path, SHA-256 and size of the ``--settings`` file (its text is the attachment
  ``settings.toml``) or null; ``weights``: SHA-256 of the initial weights file (attachment
  ``weights.npz``) or null (drawn from ``weight_seed``).

``write_deploy_config`` writes the record and the attachments.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

from hil.core.jsonvalue import to_json_value
from hil.core.settings import verdict_basis
from hil.logs.mcap_log import RunLog

SETTINGS_ATTACHMENT = "settings.toml"
WEIGHTS_ATTACHMENT = "weights.npz"
DEPLOY_KIND = "deploy"


def file_record(path: str | Path | None) -> dict[str, Any] | None:
    """``{"path", "sha256", "bytes"}`` of a file, or None without one."""
    if path is None:
        return None
    data = Path(path).read_bytes()
    return {"path": str(path), "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def deploy_run_config(scenario: Any, parts: Any, limits: Any, settings_file: str | Path | None = None) -> dict[str, Any]:
    """The ``run_config`` record of a deploy run (module docstring). ``scenario``: a ``hil.rig.scenario.Scenario``,
    ``parts``: its ``hil.core.settings.prepare`` result, ``limits``: ``hil.rig.deploy.Limits`` (duck-typed)."""
    settings, config = scenario.settings, parts.config
    return to_json_value({
        "kind": DEPLOY_KIND,
        "scenario": scenario.name,
        "drive": dataclasses.asdict(scenario.drive),
        "node_id": scenario.node_id,
        "controller": settings.controller,
        "controller_config": dataclasses.asdict(config),
        "torque_limit_nm": config.torque_limit_nm,
        "gear_ratio": settings.plant.beam.gear_ratio,
        "learning_enabled": bool(config.learning_enabled),
        "period_s": config.period_s,
        "counts_per_rev": config.encoder_counts_per_rev,
        "reference": settings.reference,
        "duration_s": settings.duration_s,
        "timing": "realtime",
        "limits": dataclasses.asdict(limits),
        "plant_config": dataclasses.asdict(settings.plant),
        "verdict_basis": dataclasses.asdict(verdict_basis(parts.plant)),
        "settings_file": file_record(settings_file),
        "weights": file_record(settings.weights_path),
        "scenario_data": scenario.data,
    })


def write_deploy_config(log: RunLog, run_config: dict[str, Any], weights_path: str | Path | None,
                        settings_file: str | Path | None) -> None:
    """The ``run_config`` metadata record, the settings file's text and the weights file as attachments."""
    log.add_metadata("run_config", run_config)
    if settings_file is not None:
        log.add_attachment(SETTINGS_ATTACHMENT, Path(settings_file).read_bytes(), media_type="application/toml")
    if weights_path is not None:
        log.add_attachment(WEIGHTS_ATTACHMENT, Path(weights_path).read_bytes())
