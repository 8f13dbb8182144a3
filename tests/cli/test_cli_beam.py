"""``--beam FILE`` on every verb that takes ``--length-m``: the file reaches the plant; refusals are one line, exit 2."""

import json

import pytest

from flexsim.beam_file import dump_beam
from flexsim.params import BeamParams
from hil.cli import build_parser, main
from hil.cli._args import beam_from_args
from hil.cli.analyze import beam_params
from hil.cli.sim import settings_from
from hil.cli.sweep import spec_from
from hil.rig.scenario import scenario_from_args
from hil.studies.sweep_grid import settings_of

ARM = BeamParams(length_m=0.4, tip_mass_kg=0.08, hub_friction_nms=0.001, gear_ratio=2.0, rotor_inertia_kgm2=1e-4)
SCENARIO_VERBS = [["hil", "run"], ["plant"], ["plant", "--drive", "odrive"], ["plant", "--drive", "cia402"],
                  ["controller", "--key-file", "KEY"], ["deploy", "check", "--drive", "odrive"],
                  ["deploy", "run", "--drive", "odrive"]]


@pytest.fixture
def arm(tmp_path):
    return str(dump_beam(ARM, tmp_path / "arm.toml"))


@pytest.fixture
def key(tmp_path, capsys):
    """A deployment key where a verb's arguments say KEY (the controller node checks it first)."""
    path = tmp_path / "key"
    assert main(["keygen", "--out", str(path)]) == 0
    capsys.readouterr()
    return str(path)


def _with_key(argv, key):
    return [key if word == "KEY" else word for word in argv]


def _args(*argv):
    return build_parser().parse_args(list(argv))


def _one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in words:
        assert word in err
    return err


def test_analyze_takes_the_beam(arm, capsys):
    assert beam_params(_args("analyze", "--beam", arm)) == ARM
    assert beam_params(_args("analyze", "--beam", arm, "--modes", "3")) == ARM.with_modes(3)
    assert beam_params(_args("analyze")) == BeamParams(length_m=0.8, n_modes=2)
    assert main(["analyze", "--beam", arm, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["length_m"] == ARM.length_m


def test_sim_and_accuracy_take_the_beam(arm):
    assert settings_from(_args("sim", "--beam", arm, "--untuned")).plant.beam == ARM  # not the built-in beam: untuned
    assert settings_from(_args("sim", "--beam", arm, "--modal-damping", "0.01", "--untuned")).plant.beam.modal_damping \
        == 0.01
    assert settings_from(_args("sim")).plant.beam == BeamParams()
    args = _args("accuracy", "--beam", arm)
    args.controller, args.untuned, args.gauges = "float", True, None  # as accuracy's run sets them
    assert settings_from(args).plant.beam == ARM


def test_sim_runs_on_the_beam(arm, capsys):
    assert main(["sim", "--beam", arm, "--duration-s", "1", "--reference", "square:0.5:1", "--json", "--untuned"]) == 0
    beam = json.loads(capsys.readouterr().out)["settings"]["plant"]["beam"]
    assert beam["gear_ratio"] == ARM.gear_ratio and beam["tip_mass_kg"] == ARM.tip_mass_kg


def test_sweep_takes_the_beam(arm):
    spec = spec_from(_args("sweep", "--beam", arm, "--q", "1,2", "--untuned"))
    assert settings_of({"q": 1.0}, spec.options).plant.beam == ARM
    assert settings_of({"q": 1.0, "ei_factor": 1.2}, spec.options).plant.beam.youngs_modulus_pa == pytest.approx(
        1.2 * ARM.youngs_modulus_pa)


@pytest.mark.parametrize("verb", SCENARIO_VERBS, ids=lambda v: " ".join(v[:3]))
def test_scenario_verbs_take_the_beam(verb, arm):
    args = _args(*verb, "--beam", arm)
    assert scenario_from_args(args, beam_from_args(args, args.length_m)).settings.plant.beam == ARM


def test_export_c_takes_the_beam(tmp_path, capsys):
    builtin = dump_beam(BeamParams(length_m=0.8, n_modes=3), tmp_path / "builtin.toml")  # shipped: not tuned here
    assert main(["export-c", "--beam", str(builtin), "--out", str(tmp_path / "bundle"), "--golden-steps", "0"]) == 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("verb", [["analyze"], ["sim"], ["accuracy"], ["tune"], ["export-c", "--out", "x"],
                                  *SCENARIO_VERBS], ids=lambda v: " ".join(v[:2]))
def test_beam_with_length_is_one_line_exit_2(verb, arm, key, capsys):
    _one_line_error(capsys, [*_with_key(verb, key), "--beam", arm, "--length-m", "0.6"], "--beam and --length-m are exclusive")


def test_sweep_beam_with_a_length_axis_or_modes_is_refused(arm, capsys):
    _one_line_error(capsys, ["sweep", "--beam", arm, "--length-m", "0.4,0.6"], "--beam and --length-m are exclusive")
    _one_line_error(capsys, ["sweep", "--beam", arm, "--modes", "3"], "--beam and --modes are exclusive")
    _one_line_error(capsys, ["sweep", "--beam", arm], "--beam needs --untuned")


@pytest.mark.parametrize("verb", SCENARIO_VERBS, ids=lambda v: " ".join(v[:3]))
def test_beam_with_a_scenario_beam_table_is_one_line_exit_2(verb, arm, key, capsys):
    _one_line_error(capsys, [*_with_key(verb, key), "--scenario", "nominal", "--beam", arm], "--beam is not allowed with a scenario "
                    "that has a [beam] table")


def test_a_bad_beam_file_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("length_m = 20.0\n")
    _one_line_error(capsys, ["sim", "--beam", str(path)], "bad.toml", "length_m = 20.0 is out of range",
                    "0.05 <= length_m <= 10.0")
    _one_line_error(capsys, ["analyze", "--beam", str(tmp_path / "none.toml")], "--beam", "no such file")


def test_tune_needs_a_beam(capsys):
    _one_line_error(capsys, ["tune"], "--length-m L", "--beam FILE")
