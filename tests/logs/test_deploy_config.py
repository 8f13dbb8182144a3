"""``hil.logs.deploy_config``: a deploy run's MCAP carries its whole configuration (profile, node ids, torque limit,
gear ratio, learning, reference, the controller and its settings file)."""

from __future__ import annotations

import hashlib

from hil.logs.mcap_log import read_run
from hil.logs.report import metadata_values


def test_the_run_config_is_the_runs_whole_configuration(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    config = metadata_values(run, "run_config")
    assert config["kind"] == "deploy" and config["drive"] == {"profile": profile, "node_id": 4, "fault_at_s": None,
                                                       "encoder_zero_counts": 0}
    assert config["node_id"] == 0 and config["controller"] == "fixed" and config["reference"] == "square:0.05:1"
    assert config["gear_ratio"] == 1.0 and config["learning_enabled"] is True and config["timing"] == "realtime"
    assert config["limits"] == {"hub_angle_rad": 3.141592653589793, "hub_velocity_rad_s": 20.0}
    controller = config["controller_config"]
    assert controller["torque_limit_nm"] == config["torque_limit_nm"] and controller["learning_enabled"] is True
    assert config["counts_per_rev"] == controller["encoder_counts_per_rev"] == 16384
    assert config["verdict_basis"]["first_mode_hz"] > 0


def test_a_settings_file_is_recorded_with_its_hash_and_text(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    config = metadata_values(run, "run_config")
    if profile != "odrive":  # the cia402 run has no settings file: the tuned table's defaults
        assert config["settings_file"] is None and "settings.toml" not in run.attachments
        assert config["torque_limit_nm"] == 1.0  # the emulated drive's own limit, which deploy run never exceeds
        return
    text = (mcap.parent.parent / "settings.toml").read_bytes()
    assert run.attachments["settings.toml"] == text
    assert config["settings_file"]["sha256"] == hashlib.sha256(text).hexdigest()
    assert config["settings_file"]["bytes"] == len(text)
    assert config["torque_limit_nm"] == 1.5 and config["controller_config"]["learning_rate"] == 0.04  # the file's


def test_a_run_with_learning_off_says_so(breach_mcap):
    mcap, _ = breach_mcap
    config = metadata_values(read_run(mcap), "run_config")
    assert config["learning_enabled"] is False and config["controller_config"]["learning_enabled"] is False
