"""``--settings FILE``: one settings file gives one ``ControllerConfig`` in every verb; refusals are one line, exit 2."""

import pytest

from flexsim.params import BeamParams
from hil.cli import build_parser, main
from hil.cli._args import plant_files_from_args
from hil.cli.export_c import configuration
from hil.cli.sim import settings_from
from hil.core.settings import prepare
from hil.core.settings_file import ControllerSettings, dump_settings, load_settings
from hil.rig.scenario import scenario_from_args

SETTINGS = ControllerSettings(
    beam=BeamParams(length_m=0.6, n_modes=4, modal_damping=0.005, tip_mass_kg=0.07),
    controller={"cost": "extended", "q": 0.2, "r": 1.0, "s": 0.12, "strain_rate_weight": 0.01, "c3b": -1.0,
                "tip_blend": 0.5, "velocity_weight": "s", "velocity_estimator": "observer",
                "velocity_observer_hz": 20.0, "learning_rate": 0.05, "weight_seed": 0,
                "friction_compensation": {"enabled": True, "coulomb_nm": 0.045, "static_nm": 0.06,
                                          "stribeck_velocity_rad_s": 0.05, "velocity_deadband_rad_s": 0.02,
                                          "error_deadband_rad": 0.02}},
    gauge_xi=(0.05,), torque_limit_nm=1.5, margins={"settling_time_s": 1.18, "meets_margins": True},
)
SCENARIO_VERBS = [["hil", "run"], ["controller"], ["deploy", "run", "--drive", "odrive"],
                  ["deploy", "check", "--drive", "odrive"], ["plant"]]


@pytest.fixture
def path(tmp_path):
    return str(dump_settings(SETTINGS, tmp_path / "settings.toml"))


def _args(*argv):
    return build_parser().parse_args(list(argv))


def _sim_config(*argv):
    args = _args(*argv)
    if argv[0] == "accuracy":
        args.controller, args.untuned, args.gauges = "float", False, None  # as accuracy's run sets them
    return prepare(settings_from(args)).config


def test_every_verb_builds_the_same_configuration(path):
    expected = load_settings(path).controller_config()
    assert expected.torque_limit_nm == 1.5 and expected.q == 0.2 and expected.gauge_count == 1
    assert expected.friction_compensation.enabled and expected.friction_compensation.coulomb_nm == 0.045
    configs = {"sim": _sim_config("sim", "--settings", path), "accuracy": _sim_config("accuracy", "--settings", path),
               "export-c": configuration(_args("export-c", "--settings", path, "--out", "x"))[0]}
    for verb in SCENARIO_VERBS:
        args = _args(*verb, "--settings", path)
        configs[" ".join(verb[:2])] = prepare(scenario_from_args(args, **plant_files_from_args(args)).settings).config
    assert {verb: config for verb, config in configs.items() if config != expected} == {}


def test_explicit_options_and_scenario_tables_override_the_file(path, tmp_path):
    assert _sim_config("sim", "--settings", path, "--q", "3").q == 3.0
    assert _sim_config("sim", "--settings", path, "--torque-limit-nm", "1.0").torque_limit_nm == 1.0
    scenario = tmp_path / "s.toml"
    scenario.write_text("[controller_settings]\nlearning_rate = 0.2\n")
    args = _args("hil", "run", "--scenario", str(scenario), "--settings", path)
    settings = scenario_from_args(args, **plant_files_from_args(args)).settings
    assert settings.controller_settings["learning_rate"] == 0.2 and settings.controller_settings["q"] == 0.2
    assert settings.plant.beam == SETTINGS.beam


def test_export_c_carries_the_friction_compensation_into_the_parameters(path, tmp_path, capsys):
    from firmware_model.c_params import friction_field

    out = tmp_path / "bundle"
    assert main(["export-c", "--settings", path, "--out", str(out), "--golden-steps", "0"]) == 0
    header = (out / "flexctl_params.h").read_text()
    name, value, _ = friction_field(load_settings(path).controller_config())
    assert ".friction" in header and f"= {value}," in header and value.startswith("{1, 983, 328,")  # on; Tc, Ts - Tc in Q15 of 1.5 N*m


def test_sim_runs_with_the_settings(path, capsys):
    assert main(["sim", "--settings", path, "--duration-s", "1", "--reference", "square:0.5:1"]) == 0
    assert "L = 0.6 m" in capsys.readouterr().out


def _one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in words:
        assert word in err


@pytest.mark.parametrize("verb", [["sim"], ["accuracy"], ["export-c", "--out", "x"], ["hil", "run"]],
                         ids=lambda v: v[0])
@pytest.mark.parametrize("other", [["--length-m", "0.6"], ["--beam", "arm.toml"]], ids=lambda o: o[0])
def test_settings_with_a_beam_or_length_is_one_line_exit_2(verb, other, path, capsys):
    _one_line_error(capsys, [*verb, "--settings", path, *other], f"--settings and {other[0]} are exclusive")


@pytest.mark.parametrize("other", [["--untuned"], ["--gauges", "2"]], ids=lambda o: o[0])
def test_sim_settings_with_untuned_or_gauges_is_one_line_exit_2(other, path, capsys):
    _one_line_error(capsys, ["sim", "--settings", path, *other], f"--settings and {other[0]} are exclusive")


def test_settings_with_a_scenario_beam_table_is_one_line_exit_2(path, capsys):
    _one_line_error(capsys, ["hil", "run", "--scenario", "nominal", "--settings", path],
                    "--settings is not allowed with a scenario that has a [beam] table")


def test_a_bad_settings_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nlearning_rate = 500.0\n")
    _one_line_error(capsys, ["sim", "--settings", str(bad)], "bad.toml", "learning_rate = 500.0 is out of range",
                    "1e-09 <= learning_rate <= 100.0")
    _one_line_error(capsys, ["export-c", "--settings", str(tmp_path / "none.toml"), "--out", "x"], "--settings",
                    "no such file")


@pytest.mark.slow
def test_tune_out_writes_the_settings_every_verb_takes(tmp_path, capsys):
    assert main(["tune", "--length-m", "0.4", "--gauges", "1", "--no-verify", "--out", str(tmp_path)]) == 0
    settings = load_settings(tmp_path / "settings.toml")
    assert settings.beam.length_m == 0.4 and settings.gauge_xi == (0.05,) and settings.gear_ratio == 1.0
    assert settings.controller["cost"] == "extended" and settings.controller["weight_seed"] == 0
    assert settings.margins["meets_margins"] is True and settings.torque_limit_nm == 2.0
    assert configuration(_args("export-c", "--settings", str(tmp_path / "settings.toml"), "--out", "x"))[0] == \
        settings.controller_config()


def test_the_calibrations_encoder_zero_reaches_sim_and_the_c_firmware(tmp_path, capsys):
    from dataclasses import replace

    from hil.core.settings_file import Calibration

    calibration = Calibration((700,), (1.25,), (1,), -1234, 1, 0.95)
    path = str(dump_settings(replace(SETTINGS, calibration=calibration), tmp_path / "calibrated.toml"))
    assert settings_from(_args("sim", "--settings", path)).encoder_zero_counts == -1234
    assert settings_from(_args("sim", "--settings", str(dump_settings(SETTINGS, tmp_path / "s.toml")))).encoder_zero_counts == 0
    out = tmp_path / "bundle"
    assert main(["export-c", "--settings", path, "--out", str(out), "--golden-steps", "0"]) == 0
    assert "#define FLEXCTL_PARAMS_ENCODER_ZERO_COUNTS (INT64_C(-1234))" in (out / "flexctl_params.h").read_text()
    # the application subtracts it before the step: tests/firmware_model/test_flexlink_app.py
