"""``flexlink deploy check|run`` arguments: ``--torque-limit-nm`` (at the hub) and ``--gear-ratio`` override the
settings file's ``torque_limit_nm`` and ``gear_ratio``; the controller's command limit is the hub limit over the
model's gear; a run without a reference gets the gentle first motion; refusals are one line, exit 2."""

from __future__ import annotations

import math

import pytest

from hil.cli import build_parser, main
from hil.cli.deploy import _deploy_scenario
from hil.core.reference import parse_reference
from hil.core.settings import prepare
from hil.rig.deploy import FIRST_MOTION, FIRST_MOTION_PATH

SETTINGS = """torque_limit_nm = 0.8
gear_ratio = 3.0
[beam]
length_m = 0.4
"""


def _scenario(tmp_path, *extra, action="check"):
    (tmp_path / "settings.toml").write_text(SETTINGS)
    args = build_parser().parse_args(["deploy", action, "--drive", "cia402", "--channel", "x", "--settings",
                                      str(tmp_path / "settings.toml"), *extra])
    scenario, gear_ratio = _deploy_scenario(args, first_motion=action == "run")
    parts = prepare(scenario.settings)
    return parts, gear_ratio


def test_the_settings_files_limit_and_gear_are_the_defaults(tmp_path) -> None:
    parts, gear_ratio = _scenario(tmp_path)
    assert parts.plant.config.beam.gear_ratio == 3.0 and gear_ratio == 3.0
    # 0.8 N*m at the hub through the model's 3:1 gear: the controller commands at most 0.8 / 3 at the motor
    assert parts.config.torque_limit_nm == pytest.approx(0.8 / 3)


def test_the_flags_override_the_settings_file(tmp_path) -> None:
    parts, gear_ratio = _scenario(tmp_path, "--torque-limit-nm", "0.6", "--gear-ratio", "2")
    assert gear_ratio == 2.0 and parts.plant.config.beam.gear_ratio == 3.0  # the arm's gear; the model keeps its own
    assert parts.config.torque_limit_nm == pytest.approx(0.6 / 3)


def test_a_run_without_a_reference_gets_the_first_motion(tmp_path) -> None:
    parts, _ = _scenario(tmp_path, action="run")
    assert parts.reference.spec == FIRST_MOTION
    assert _scenario(tmp_path, "--reference", "step:0.01", action="run")[0].reference.spec == "step:0.01"


def test_the_first_motion_is_small_slow_and_back_at_zero() -> None:
    """0.1 rad at most, a raised cosine over 4 s (peak rate 0.1 * pi / 8 rad/s), 0 again from 14 s."""
    reference = parse_reference(FIRST_MOTION)
    times = [k * 0.01 for k in range(2001)]
    angles = [reference.angle_rad(t) for t in times]
    assert max(angles) == pytest.approx(0.1) and min(angles) == 0.0
    rates = [(b - a) / 0.01 for a, b in zip(angles, angles[1:])]
    assert max(abs(r) for r in rates) <= 0.1 * math.pi / 8 * 1.01
    assert reference.angle_rad(4.0) == pytest.approx(0.05, abs=1e-3) and reference.angle_rad(15.0) == 0.0
    assert FIRST_MOTION_PATH.endswith("first_motion.csv")


@pytest.mark.parametrize("flag, value, field", [("--gear-ratio", "0", "gear_ratio"),
                                                ("--torque-limit-nm", "-1", "torque_limit_nm")])
def test_out_of_range_flags_are_one_line_exit_2(flag, value, field, capsys) -> None:
    code = main(["deploy", "check", "--drive", "cia402", "--interface", "virtual", "--channel", "dep-x", flag, value])
    err = capsys.readouterr().err
    assert code == 2 and f"{field} = " in err and "allowed" in err and len(err.strip().splitlines()) == 1


def test_a_run_above_the_stated_odrive_limit_is_refused_in_one_line(tmp_path, capsys) -> None:
    code = main(["deploy", "run", "--drive", "odrive", "--interface", "virtual", "--channel", "dep-r", "--out",
                 str(tmp_path / "run"), "--torque-limit-nm", "1.5", "--drive-torque-limit-nm", "1.0"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "torque_limit_nm = 1.5 N*m at the hub is above the drive's 1 N*m" in err
    assert not (tmp_path / "run").exists()


def test_the_stated_odrive_limit_is_refused_with_cia402(tmp_path, capsys) -> None:
    code = main(["deploy", "run", "--drive", "cia402", "--interface", "virtual", "--channel", "dep-c", "--out",
                 str(tmp_path / "run"), "--drive-torque-limit-nm", "1.0"])
    assert code == 2 and "drive_torque_limit_nm is not allowed with --drive cia402" in capsys.readouterr().err
