"""flexlink identify: refusals (one line, exit 2), the in-process run and one over the UDS broker."""

from pathlib import Path

import pytest

from hil.cli import main

GUESS = """length_m = 0.4
coulomb_friction_nm = 0.06
static_friction_nm = 0.078
stribeck_velocity_rad_s = 0.05
modal_damping = 0.005
"""
TRUE = """length_m = 0.4
youngs_modulus_pa = 80e9
hub_inertia_kgm2 = 0.012
tip_mass_kg = 0.08
modal_damping = [0.004, 0.01]
coulomb_friction_nm = 0.04
static_friction_nm = 0.052
stribeck_velocity_rad_s = 0.05
"""


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    guess, true = tmp_path / "guess.toml", tmp_path / "true.toml"
    guess.write_text(GUESS)
    true.write_text(TRUE)
    return guess, true


@pytest.mark.parametrize("extra, message", [
    (["--duration-s", "5"], "--duration-s 5 is out of range"),
    (["--node-id", "9"], "--node-id 9 is out of range"),
])
def test_refusals_are_one_line_exit_2(files, tmp_path, capsys, extra, message):
    code = main(["identify", "--beam", str(files[0]), "--out", str(tmp_path / "o"), "--in-process", *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0]


def test_missing_and_bad_beam_file(tmp_path, capsys):
    assert main(["identify", "--beam", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("length_m = -1\n")
    assert main(["identify", "--beam", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "length_m" in capsys.readouterr().err


def _frequencies(path: Path):
    from flexsim.beam_file import load_beam
    from flexsim.model import build_model

    return build_model(load_beam(path)).natural_frequencies_hz


def test_in_process_identifies_the_rig_beam(files, tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["identify", "--beam", str(files[0]), "--rig-beam", str(files[1]), "--in-process", "--duration-s", "40",
                 "--rig-gauge-gain", "1.1", "--rig-gauge-offset-counts", "500", "--rig-torque-constant-scale", "0.95",
                 "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    for name in ("beam.toml", "identify.mcap", "report.md", "fit_time.png", "fit_residuals.png", "fit_frf.png"):
        assert (out / name).is_file()
    found, true = _frequencies(out / "beam.toml"), _frequencies(files[1])
    assert abs(found / true - 1).max() < 0.02


def test_failed_validation_writes_no_beam(files, tmp_path, capsys):
    """A rig whose envelope trips at once: nothing to validate on, no beam.toml, exit 1, one line."""
    out = tmp_path / "o"
    code = main(["identify", "--beam", str(files[0]), "--rig-beam", str(files[1]), "--in-process", "--duration-s", "30",
                 "--angle-limit-rad", "0.05", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "not written" in err[0]
    assert not (out / "beam.toml").exists() and (out / "report.md").is_file()


def test_over_the_uds_broker(files, tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["identify", "--beam", str(files[0]), "--rig-beam", str(files[1]), "--duration-s", "30",
                 "--interface", "flexlink_uds", "--channel", f"uds:{tmp_path / 'b.sock'}", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert abs(_frequencies(out / "beam.toml") / _frequencies(files[1]) - 1).max() < 0.02


@pytest.mark.vcan
def test_over_vcan0(files, tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["identify", "--beam", str(files[0]), "--rig-beam", str(files[1]), "--duration-s", "30",
                 "--interface", "socketcan", "--channel", "vcan0", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert abs(_frequencies(out / "beam.toml") / _frequencies(files[1]) - 1).max() < 0.02
