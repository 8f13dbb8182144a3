"""``flexlink sweep``: JSON summary, the run directory, errors named before anything runs."""

from __future__ import annotations

import json
import re

import pyarrow.parquet as pq
import pytest

from hil.cli import main

SHORT = ["--duration-s", "6", "--reference", "square:0.5:4", "--workers", "0"]


def test_json_summary_and_run_directory(capsys, tmp_path):
    code = main(["sweep", *SHORT, "--length-m", "0.4,0.8", "--q", "0.5,1", "--seeds", "0-1", "--out", str(tmp_path),
                 "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["configurations"] == 8 and data["converged"] == data["verdicts"].get("converged", 0)
    assert data["wall_s"] > 0 and data["configs_per_s"] > 0
    table = pq.read_table(tmp_path / "results.parquet")
    assert table.num_rows == 8 and {"q", "length_m", "seed", "verdict", "fixed_point_radius"} <= set(table.column_names)
    for name in ("summary.md", "summary.json", "map_converged.png", "map_settling_time_s.png"):
        assert (tmp_path / name).is_file()


def test_toml_config_and_command_line_override(capsys, tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text('[grid]\nlength_m = [0.4]\ns = "0.1,0.2"\nq = [1.0]\n[sweep]\nduration_s = 2.0\n')
    code = main(["sweep", "--config", str(config), "--q", "0.5,1,2", "--reference", "square:0.5:1", "--workers", "0",
                 "--json"])
    assert code == 0
    assert json.loads(capsys.readouterr().out)["configurations"] == 6


def test_verify_fixed_reruns_the_best_points(capsys, tmp_path):
    code = main(["sweep", "--duration-s", "30", "--reference", "square:0.5:10", "--workers", "0", "--length-m", "0.4",
                 "--weight-seeds", "0,1", "--verify-fixed", "1", "--out", str(tmp_path), "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["converged"] >= 1 and len(data["verify_fixed"]) == 1
    assert data["verify_fixed"][0]["verdict"] in ("converged", "not converged", "diverged")
    assert "fixed-point controller" in (tmp_path / "summary.md").read_text()


@pytest.mark.parametrize(("argv", "message"), [
    (["--q", "0.1-0.5"], "--q '0.1-0.5': .*needs a point count"),
    (["--seeds", "3-1"], "--seeds '3-1': .*ends below its start"),
    (["--learning-rate", "500"], "learning_rate"),
    (["--workers", "-1"], "--workers -1 is out of range"),
    (["--map-x", "colour"], "--map-x 'colour' is not an axis"),
    (["--verify-fixed", "2"], "--verify-fixed needs --out"),
    (["--scheduler", "localhost:8786"], "tcp://HOST:PORT"),
    (["--config", "/nonexistent.toml"], "no such file"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    assert main(["sweep", *SHORT, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexlink sweep: error: ") and len(err.strip().splitlines()) == 1
    assert re.search(message, err)


def test_without_the_sweep_extra_every_other_verb_works_and_sweep_says_what_to_install(tmp_path):
    """A plain ``pip install flexlink`` has no pyarrow/dask: the CLI must still start (it imported them eagerly)."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['pyarrow'] = None; sys.modules['pyarrow.parquet'] = None\n"
            "from hil.cli import main\n"
            "assert main(['analyze', '--length-m', '0.4']) == 0\n"
            "sys.exit(main(['sweep', '--duration-s', '1', '--workers', '0']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert "flexlink sweep needs pyarrow: pip install 'flexlink[sweep]'" in done.stderr


def test_a_scenarios_plant_change_reaches_every_run_and_an_unmodelled_one_exits_2(capsys, tmp_path):
    scenario = tmp_path / "payload.toml"
    scenario.write_text("[[plant_change]]\nat_s = 1.0\ntip_mass_kg = 0.1\n")
    code = main(["sweep", *SHORT, "--length-m", "0.4", "--q", "0.5,1", "--scenario", str(scenario), "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["configurations"] == 2
    scenario.write_text("[[plant_change]]\nat_s = 1.0\ngauge_gain_scale = 0.85\n")
    code = main(["sweep", *SHORT, "--length-m", "0.4", "--scenario", str(scenario)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "plant_changes sets gauge_gain_scale: the batched loop models changes of" in err
