"""``flexlink sim``: JSON against simulate(), gains reach the config, bad input exits 2, --out files."""

import json

import matplotlib.image
import pytest

from flexsim.params import BeamParams
from hil.cli import main
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.logs.mcap_log import read_run
from hil.logs.schemas import PLANT_TRUTH_TOPIC
from hil.studies.simulate import simulate

SHORT = ["--duration-s", "2", "--reference", "square:0.5:2"]


def _run(capsys, *argv):
    code = main(["sim", *SHORT, *argv])
    return code, capsys.readouterr()


def test_json_matches_simulate_with_the_same_settings(capsys):
    code, out = _run(capsys, "--controller", "float", "--length-m", "0.6", "--q", "2", "--s", "0.1",
                     "--realistic-sensors", "--seed", "4", "--json", "--untuned")
    assert code == 0
    data = json.loads(out.out)
    expected = simulate(SimSettings(
        plant=PlantConfig(beam=BeamParams(length_m=0.6), realistic_sensors=True, seed=4), controller="float",
        controller_settings={"q": 2.0, "s": 0.1}, reference="square:0.5:2", duration_s=2.0,
    )).metrics.as_dict()
    for key in ("rise_time_s", "overshoot_pct", "undershoot_pct", "settling_time_s", "steady_state_error_rad",
                "rms_error_rad", "peak_torque_nm", "converged"):
        assert data[key] == expected[key], key
    assert data["steps"] == expected["steps"]
    assert data["settings"]["controller_settings"] == {"q": 2.0, "s": 0.1}
    assert data["settings"]["plant"]["beam"]["length_m"] == 0.6


def test_plant_options_reach_the_settings(capsys):
    code, out = _run(capsys, "--controller", "baseline", "--hub-friction", "0.01", "--modal-damping", "0.02",
                     "--integrator", "zoh", "--fidelity", "paper", "--torque-limit-nm", "0.8", "--json")
    assert code == 0
    plant = json.loads(out.out)["settings"]["plant"]
    assert (plant["integrator"], plant["fidelity"], plant["torque_limit_nm"]) == ("zoh", "paper", 0.8)
    assert (plant["beam"]["hub_friction_nms"], plant["beam"]["modal_damping"]) == (0.01, 0.02)


def test_readable_summary_and_out_directory(capsys, tmp_path):
    out_dir = tmp_path / "run"
    code, out = _run(capsys, "--controller", "fixed", "--out", str(out_dir))
    assert code == 0
    assert "fixed controller, L = 0.4 m" in out.out and "rms error" in out.out and "verdict: too short" in out.out
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert metrics["settings"]["controller"] == "fixed" and metrics["rms_error_rad"] > 0
    image = matplotlib.image.imread(out_dir / "run.png")
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    log = read_run(out_dir / "run.mcap")
    assert log.complete and len(log.messages[PLANT_TRUTH_TOPIC]) == 250
    assert json.loads(log.metadata["metrics"]["rms_error_rad"]) == metrics["rms_error_rad"]


def test_progress_flag_draws_a_finished_bar(capsys):
    code, out = _run(capsys, "--controller", "float", "--json", "--progress")
    assert code == 0
    assert "100%" in out.err and "250/250" in out.err
    json.loads(out.out)


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--q", "-1"], "q"),
        (["--learning-rate", "0"], "learning_rate"),
        (["--duration-s", "0"], "duration_s"),
        (["--reference", "ramp:1"], "ramp"),
        (["--length-m", "-0.4"], "length_m"),
        (["--weights", "/nonexistent.npz"], "weights_path"),
    ],
)
def test_bad_input_exits_2_naming_the_field(capsys, tmp_path, argv, field):
    out_dir = tmp_path / "never"
    code = main(["sim", *argv, "--out", str(out_dir)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("flexlink sim: error: ") and err.count("\n") == 1 and field in err
    assert not out_dir.exists()


def test_unknown_controller_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["sim", "--controller", "pid"])
    assert stop.value.code == 2
    assert "--controller" in capsys.readouterr().err


def test_out_that_is_a_file_exits_2(capsys, tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    code = main(["sim", *SHORT, "--out", str(path)])
    assert code == 2 and "--out" in capsys.readouterr().err


def test_the_tuned_settings_of_a_shipped_length_are_the_default_and_options_override_them(capsys):
    from hil.core.tuning_table import tuned_entry

    entry = tuned_entry(0.4)
    code, out = _run(capsys, "--controller", "float", "--length-m", "0.4005", "--s", "0.3", "--json")
    assert code == 0
    data = json.loads(out.out)["settings"]
    assert data["controller_settings"] == entry.controller_settings | {"s": 0.3}
    assert tuple(data["plant"]["gauge_xi"]) == entry.gauge_xi


def test_lqr_runs_in_process_and_settles_a_step(capsys):
    code, out = main(["sim", "--controller", "lqr", "--length-m", "0.4", "--reference", "step:0.5", "--duration-s", "3",
                      "--json"]), capsys.readouterr()
    assert code == 0
    data = json.loads(out.out)
    assert data["settling_time_s"] is not None and data["settling_time_s"] < 1.0


def test_a_scenarios_plant_change_runs_in_sim_and_a_bad_one_exits_2(capsys, tmp_path):
    scenario = tmp_path / "payload.toml"
    scenario.write_text("[[plant_change]]\nat_s = 1.0\ntip_mass_kg = 0.1\n")
    code, out = main(["sim", *SHORT, "--scenario", str(scenario), "--json"]), capsys.readouterr()
    assert code == 0
    changes = json.loads(out.out)["settings"]["plant"]["plant_changes"]
    assert changes == [{"at_s": 1.0, "values": [["tip_mass_kg", 0.1]], "ramp_s": 0.0}]
    scenario.write_text("[[plant_change]]\nat_s = 1.0\ntip_mass_kg = -1.0\n")
    code = main(["sim", *SHORT, "--scenario", str(scenario), "--out", str(tmp_path / "never")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("flexlink sim: error: scenario plant_change[0].tip_mass_kg = -1.0 is out of range")
    assert not (tmp_path / "never").exists()
