"""``deploy calibrate`` on emulated rigs with known errors: the estimate recovers the gauge offset, gain and
polarity, the encoder zero and the torque constant within tolerances derived from the gauge noise and the
encoder quantisation; a reversed torque sign is refused with one line saying what to swap."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from flexsim.bench import realistic_bench
from flexsim.calibration import ModelResponse, doublet_torques
from flexsim.params import BeamParams
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.can.transport import start_broker
from hil.cli import main
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig, with_bench
from hil.core.settings_file import Calibration, ControllerSettings, dump_settings, load_settings
from hil.nodes.controller_node import ControllerNode
from hil.nodes.drives.profile import controller_link
from hil.core.errors import RunFailed
from hil.rig.calibrate import (
    MAX_HUB_RESIDUAL_FRACTION,
    DoubletController,
    TorqueSignReversed,
    calibration_of,
    estimate,
    plan_for,
    record_in_process,
)
from hil.rig.scenario import scenario_from_dict, with_settings

HUB_LIMIT_RAD = math.pi
GAUGE_NOISE_COUNTS = 1e-6 * 1000.0 / (5.0 / 2**16)
"""The realistic gauge's noise at the ADC [counts rms]: 1 uV at the input x 1000 over a 76.3 uV LSB."""


def _rig(**errors) -> PlantConfig:
    """The realistic bench (dry friction, torque constant 5 % low, gauge +1 %, drift) with ``errors`` on top."""
    return replace(with_bench(PlantConfig(realistic_sensors=True), realistic_bench()), **errors)


def _tolerances(config: PlantConfig, rest: int, travel_counts: int, scale: float) -> dict[str, float]:
    """Allowed errors from first principles: the tare's noise over the rest phase (4 sigma) and the rounding of the
    truth to a whole count; the torque scale's relative error from one encoder count of quantisation over the
    hub's travel; the gauge gain's from that and the gauge noise over the model's strain response (4 sigma)."""
    plant = Plant(config)
    _, strain = ModelResponse(plant.model, config.period_s).outputs(
        scale * doublet_torques(plan_for(config, HUB_LIMIT_RAD), config.period_s))
    strain_counts = strain[:, 0] * plant.gauges[0].counts_per_strain
    torque_rel = 1.0 / travel_counts
    return {"offset_counts": 4 * math.sqrt(GAUGE_NOISE_COUNTS**2 + 1 / 12) / math.sqrt(rest) + 0.5,
            "torque_rel": torque_rel,
            "gain_rel": torque_rel + 4 * GAUGE_NOISE_COUNTS / math.sqrt(float(strain_counts @ strain_counts))}


@pytest.mark.parametrize("errors", [
    {},
    {"gauge_gain_scale": 1.15, "torque_constant_scale": 0.9},
    {"gauge_gain_scale": -0.85},  # the bridge wired the other way round
], ids=["bench", "gain-and-torque-error", "reversed-gauge"])
def test_calibration_recovers_the_rigs_errors(errors) -> None:
    config = _rig(**errors)
    plan = plan_for(config, HUB_LIMIT_RAD)
    plant = Plant(config)
    start_rad = 0.3
    plant.state[0] = start_rad  # the arm at rest away from the power-up zero: a rigid rotation, no strain
    assert plant.sample().hub_angle_rad == pytest.approx(start_rad)
    found = estimate(record_in_process(plant, plan), config)
    assert found.hub_residual_rms_counts < 0.5  # the encoder's own quantisation: 1 / sqrt(12) = 0.29 counts
    truth_gain, truth_scale = config.gauge_gain_scale, config.torque_constant_scale
    tol = _tolerances(config, plan.rest_periods(config.period_s), found.hub_travel_counts, truth_scale)
    assert found.encoder_zero_counts == math.floor(start_rad / (2 * math.pi / config.encoder_counts_per_rev))
    assert abs(found.gauge_offset_counts[0] - plant.gauges[0].offset_counts) <= tol["offset_counts"]
    assert found.gauge_polarity == (1 if truth_gain > 0 else -1,)
    assert found.gauge_gain[0] == pytest.approx(abs(truth_gain), rel=tol["gain_rel"])
    assert found.torque_sign == 1
    assert found.torque_constant_scale == pytest.approx(truth_scale, rel=tol["torque_rel"])
    calibration = calibration_of(found, plan.pulse_nm)
    assert calibration.gauge_offset_counts == (round(found.gauge_offset_counts[0]),)
    assert calibration.gauge_polarity == found.gauge_polarity


def test_an_ideal_rig_is_recovered_to_the_quantisation() -> None:
    """No noise, no friction, the exact torque constant and gauge: only the encoder's counts limit the estimate."""
    config = PlantConfig(gauge_gain_scale=1.2, torque_constant_scale=0.8)
    plan = plan_for(config, HUB_LIMIT_RAD)
    found = estimate(record_in_process(Plant(config), plan), config)
    assert found.gauge_offset_counts == (0.0,) and found.encoder_zero_counts == 0 and found.delay_periods == 0
    assert found.torque_constant_scale == pytest.approx(0.8, rel=1.0 / found.hub_travel_counts)
    assert found.gauge_gain[0] == pytest.approx(1.2, rel=1.0 / found.hub_travel_counts)


def test_a_reversed_torque_sign_is_refused_with_what_to_swap() -> None:
    config = _rig(torque_constant_scale=-0.95)
    plan = plan_for(config, HUB_LIMIT_RAD)
    found = estimate(record_in_process(Plant(config), plan), config)
    assert found.torque_sign == -1
    assert found.torque_constant_scale == pytest.approx(0.95, rel=1.0 / found.hub_travel_counts)
    with pytest.raises(TorqueSignReversed) as refused:
        calibration_of(found, plan.pulse_nm)
    message = str(refused.value)
    assert "\n" not in message and "swap two motor phases" in message and "nothing was written" in message


def test_a_rig_that_does_not_match_the_model_is_not_written() -> None:
    """The rig's tip mass is three times the model's: the hub cannot follow the model, and the estimate is refused."""
    model = _rig()
    rig = replace(model, beam=replace(model.beam, tip_mass_kg=3 * model.beam.tip_mass_kg))
    plan = plan_for(model, HUB_LIMIT_RAD)
    found = estimate(record_in_process(Plant(rig), plan), model)
    assert found.hub_residual_rms_counts > MAX_HUB_RESIDUAL_FRACTION * found.hub_travel_counts
    with pytest.raises(RunFailed, match=r"the hub did not follow the model: residual .* counts rms > .* \(4% of its"):
        calibration_of(found, plan.pulse_nm)


def test_a_pulse_that_would_travel_too_far_is_refused_before_anything_moves() -> None:
    with pytest.raises(ValueError, match="predicts .* rad of hub travel"):
        plan_for(PlantConfig(), hub_angle_limit_rad=0.01)
    with pytest.raises(ValueError, match="pulse_nm = 3.0 is out of range"):
        plan_for(PlantConfig(), HUB_LIMIT_RAD, pulse_nm=3.0)


def test_a_hub_held_by_friction_is_told_not_guessed() -> None:
    config = _rig()
    plan = replace(plan_for(config, HUB_LIMIT_RAD), pulse_nm=0.5 * config.beam.static_friction_nm)
    with pytest.raises(ValueError, match=r"moved the hub [01] counts; at least 8"):
        estimate(record_in_process(Plant(config), plan), config)


NODE = 4


def _emulated_drive(tmp_path, profile: str, plant: dict):
    """Write ``rig.json``: the emulated drive and gauge node of a rig with the ``plant`` errors (real time), for
    ``flexlink plant --scenario rig.json``."""
    drive = {"profile": profile, "node_id": NODE}
    (tmp_path / "rig.json").write_text(json.dumps({"name": "rig", "duration_s": 60.0, "drive": drive, "plant": plant}))
    return drive


REFUSED_RUN = ("the hub did not follow the model", "calibration: a ", "calibration stopped: controller FAULT")
"""What the tool itself refuses (exit 1, nothing written) when this loaded host stalls during a real-time run."""
ATTEMPTS = 3


def _calibrate_on_a_rig(tmp_path, capsys, argv: list[str]) -> tuple[int, str, str]:
    """``flexlink deploy calibrate ARGV`` against a fresh emulated rig (``rig.json``) on a UDS broker, in real time.

    A run the tool refused for its timing is repeated (at most ``ATTEMPTS``): the estimate it writes is what is
    tested, and a stall of this shared 2-core host says nothing about it. (A lock-step standalone drive cannot be
    used here: it runs its steps unanswered until the axis is enabled.)"""
    for _ in range(ATTEMPTS):
        with start_broker(tmp_path / "bus.sock") as broker:
            rig = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                    str(tmp_path / "rig.json"), "--watchdog-timeout-s", "0.5"])
            try:
                code = main(["deploy", "calibrate", "--channel", broker.channel, "--start-timeout-s", "60", *argv])
            finally:
                rig.terminate()
                rig.wait(30)
        captured = capsys.readouterr()
        last = (captured.err.strip().splitlines() or [""])[-1]
        if not (code == 1 and any(reason in last for reason in REFUSED_RUN)):
            break
    return code, captured.out, captured.err


@pytest.mark.parametrize("profile", ["odrive", "cia402"])
def test_deploy_calibrate_over_the_bus_writes_the_calibration_the_controller_then_uses(tmp_path, profile, capsys) -> None:
    truth = {"realistic_sensors": True, "gauge_gain_scale": -1.1, "torque_constant_scale": 0.9}
    _emulated_drive(tmp_path, profile, truth)
    settings_path = tmp_path / "settings.toml"
    # the sensor timeout a loaded test machine meets (the settings' own applies to the calibration too)
    dump_settings(ControllerSettings(beam=BeamParams(), controller={"q": 0.5, "sensor_timeout_s": 0.5}), settings_path)
    code, out, err = _calibrate_on_a_rig(tmp_path, capsys, ["--drive", profile, "--node-id", str(NODE),
                                                           "--settings", str(settings_path), "--json"])
    assert code == 0, err
    assert f"wrote [calibration] into {settings_path}" in err
    settings = load_settings(settings_path)
    calibration = settings.calibration
    found = json.loads(out)
    rig = PlantConfig(**truth)
    tol = _tolerances(rig, 125, found["hub_travel_counts"], 0.9)
    assert abs(calibration.gauge_offset_counts[0] - Plant(rig).gauges[0].offset_counts) <= tol["offset_counts"] + 0.5
    assert calibration.gauge_polarity == (-1,)
    # real time: a command now and then lands a period late, modelled from the frames' times but not exactly (the
    # drive's own process is late too); the bound is the residual the tool accepts, as a fraction of the travel
    assert found["hub_residual_rms_counts"] <= MAX_HUB_RESIDUAL_FRACTION * found["hub_travel_counts"]
    assert calibration.gauge_gain[0] == pytest.approx(1.1, rel=MAX_HUB_RESIDUAL_FRACTION)
    assert calibration.torque_constant_scale == pytest.approx(0.9, rel=MAX_HUB_RESIDUAL_FRACTION)
    assert settings.controller == {"q": 0.5, "sensor_timeout_s": 0.5}  # the rest of the file kept
    config = settings.controller_config()
    nominal = controller_config_for(Plant(settings.plant_config())).tip_gain_rad_per_count[0]
    assert config.strain_offset_counts == calibration.gauge_offset_counts
    assert config.tip_gain_rad_per_count[0] == pytest.approx(-nominal / calibration.gauge_gain[0])


def test_deploy_calibrate_of_a_reversed_torque_sign_says_what_to_swap_and_writes_nothing(tmp_path, capsys) -> None:
    _emulated_drive(tmp_path, "odrive", {"torque_constant_scale": -1.0})
    out = tmp_path / "calibrated.toml"
    (tmp_path / "beam.toml").write_text("length_m = 0.4\n")
    (tmp_path / "cal.json").write_text(json.dumps({"name": "cal", "controller_settings": {"sensor_timeout_s": 0.5}}))
    code, _, err = _calibrate_on_a_rig(tmp_path, capsys, ["--drive", "odrive", "--node-id", str(NODE), "--beam",
                                                          str(tmp_path / "beam.toml"), "--write", str(out),
                                                          "--scenario", str(tmp_path / "cal.json")])
    err = err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("flexlink deploy: error: torque sign reversed: ") and "swap two motor phases" in err[-1]
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--drive", "odrive"], "give --settings FILE"),
    (["--drive", "flexlink", "--write", "x.toml"], "drive = 'flexlink' is not allowed in deploy calibrate"),
    (["--drive", "odrive", "--write", "x.toml", "--pulse-nm", "5"], "pulse_nm = 5.0 is out of range"),
    (["--drive", "odrive", "--write", "x.toml", "--start-timeout-s", "0"], "start_timeout_s = 0.0 is out of range"),
    (["--drive", "odrive", "--write", "x.toml", "--hub-angle-limit-rad", "nan"], "Limits.hub_angle_rad = nan"),
])
def test_deploy_calibrate_refuses_bad_arguments_before_the_bus(argv, message, capsys) -> None:
    assert main(["deploy", "calibrate", "--channel", "uds:/nonexistent/bus.sock", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_the_calibration_round_trips_through_the_settings_file(tmp_path) -> None:
    calibration = Calibration((655, -12), (1.01, 0.97), (1, -1), 1234, 1, 0.95)
    settings = ControllerSettings(beam=BeamParams(), controller={"q": 0.2}, gauge_xi=(0.05, 0.3),
                                  calibration=calibration)
    assert load_settings(dump_settings(settings, tmp_path / "s.toml")) == settings


@pytest.mark.parametrize("table, message", [
    ("gauge_offset_counts = [40000]\ngauge_gain = [1.0]\ngauge_polarity = [1]",
     "gauge_offset_counts[i] = 40000 is not allowed; allowed an integer -32768 <= gauge_offset_counts[i] <= 32767"),
    ("gauge_offset_counts = [0]\ngauge_gain = [3.0]\ngauge_polarity = [1]",
     "gauge_gain[i] = 3.0 is out of range; allowed 0.5 <= gauge_gain[i] <= 2"),
    ("gauge_offset_counts = [0]\ngauge_gain = [1.0]\ngauge_polarity = [0]", "gauge_polarity[i] = 0 is not allowed"),
    ("gauge_offset_counts = [0, 1]\ngauge_gain = [1.0]\ngauge_polarity = [1]", "must be a list of 1 entries"),
    ("gauge_offset_counts = [0]\ngauge_gain = [1.0]\ngauge_polarity = [1]\ntorque_sign = -1",
     "torque_sign = -1 is not allowed; allowed 1"),
    ("gauge_offset_counts = [0]\ngauge_gain = [1.0]", "missing key(s) gauge_polarity"),
    ("gauge_offset_counts = [0]\ngauge_gain = [1.0]\ngauge_polarity = [1]\ngain = 2", "unknown key(s) gain"),
])
def test_a_bad_calibration_table_is_one_line_naming_the_field_and_range(tmp_path, table, message) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f"[calibration]\n{table}\n")
    with pytest.raises(ValueError) as refused:
        load_settings(path)
    assert message in str(refused.value) and "\n" not in str(refused.value) and "[calibration]" in str(refused.value)


def test_a_calibration_and_a_controller_offset_in_one_file_is_refused(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[controller]\nstrain_offset_counts = [3]\n[calibration]\ngauge_offset_counts = [0]\n"
                    "gauge_gain = [1.0]\ngauge_polarity = [1]\n")
    with pytest.raises(ValueError, match=r"\[controller\] strain_offset_counts is not allowed with a \[calibration\]"):
        load_settings(path)


def test_the_controller_node_counts_the_hub_from_the_calibrations_encoder_zero() -> None:
    """A settings file's [calibration] zero reaches the scenario's [drive], the drive link and the controller's
    measurement (the node steps on counts - zero); the tare and the gains reach its configuration."""
    calibration = Calibration((700,), (1.25,), (1,), 1000, 1, 0.95)
    settings = ControllerSettings(beam=BeamParams(), controller={}, calibration=calibration)
    scenario = scenario_from_dict(with_settings({"name": "z", "duration_s": 1.0}, settings))
    assert scenario.drive.encoder_zero_counts == 1000
    assert tuple(scenario.settings.controller_settings["strain_offset_counts"]) == (700,)
    config = controller_config_for(Plant(scenario.settings.plant), **scenario.settings.controller_settings)
    link = controller_link(scenario.drive, config.encoder_counts_per_rev, config.period_s, config.torque_limit_nm)
    controller = DoubletController(config, np.zeros(10), 10**6)
    key = Key(bytes(range(16)))
    node = ControllerNode(controller, key=key, drive=link)
    for frame in SecOcSender(key).secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": 1})):
        node.on_frame(frame, 0.0)
    node.on_frame(Encoder(0).encode("SensorFrame", {"encoder_counts": 1234, "strain_adc_0": 700}, counter=1), 0.001)
    assert [row[1] for row in controller.rows] == [234]


def test_deploy_calibrate_of_a_hub_friction_holds_is_a_failed_run_not_a_traceback(tmp_path, capsys) -> None:
    beam = {"coulomb_friction_nm": 0.06, "static_friction_nm": 0.078}
    (tmp_path / "rig.json").write_text(json.dumps({"name": "rig", "duration_s": 60.0, "beam": beam, "tuned": False,
                                                   "drive": {"profile": "odrive", "node_id": NODE}}))
    settings_path = tmp_path / "settings.toml"
    dump_settings(ControllerSettings(beam=BeamParams(**beam), controller={"sensor_timeout_s": 0.5}), settings_path)
    before = settings_path.read_text()
    code, _, err = _calibrate_on_a_rig(tmp_path, capsys, ["--drive", "odrive", "--node-id", str(NODE), "--settings",
                                                          str(settings_path), "--pulse-nm", "0.02"])
    assert code == 1 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("flexlink deploy: error: calibration: the torque pulse moved the hub")
    assert settings_path.read_text() == before
