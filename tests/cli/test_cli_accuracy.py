"""``flexlink accuracy``: JSON on stdout and the report files, options reach the settings, bad input exits 2."""

import json

import matplotlib.image
import pytest

from hil.cli import main
from hil.core.plant import PlantConfig

SHORT = ["--duration-s", "1", "--reference", "square:0.5:1", "--sweep-bits", "8:24:16", "--sweep-fields",
         "weight_frac_bits", "--sweep-duration-s", "0.5"]


def test_json_and_report_files(capsys, tmp_path):
    limit = PlantConfig.torque_limit_nm + 0.25  # not the default, whatever the default is
    code = main(["accuracy", *SHORT, "--length-m", "0.6", "--q", "2", "--torque-limit-nm", str(limit), "--json",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    data = json.loads(out)
    assert data["settings"]["plant"]["beam"]["length_m"] == 0.6
    assert data["settings"]["plant"]["torque_limit_nm"] == limit
    assert data["settings"]["controller_settings"] == {"q": 2.0}
    assert data["settings"]["duration_s"] == 1.0 and data["sweep_duration_s"] == 0.5
    assert [p["bits"] for p in data["sweep"]] == [8, 24]
    assert json.loads((tmp_path / "accuracy.json").read_text())["sweep"] == data["sweep"]
    md = (tmp_path / "accuracy.md").read_text()
    assert f"flexlink accuracy --length-m 0.6 --torque-limit-nm {limit} --q 2.0" in md
    for name in ("closed_loop", "difference", "open_loop", "sweep"):
        image = matplotlib.image.imread(tmp_path / "figures" / f"accuracy_{name}.png")
        assert image.shape[0] > 100 and image.shape[1] > 100
        assert f"figures/accuracy_{name}.png" in md


@pytest.mark.parametrize("argv, message", [
    (["--duration-s", "0"], "duration_s"),
    (["--sweep-bits", "28:8"], "--sweep-bits"),
    (["--sweep-bits", "8:28:0"], "--sweep-bits"),
    (["--sweep-bits", "eight:28"], "--sweep-bits"),
    (["--sweep-bits", "2:4"], "weight_frac_bits = 2"),
    (["--sweep-fields", "activation_frac_bits"], "activation_frac_bits"),
    (["--sweep-duration-s", "5"], "sweep_duration_s"),
    (["--check-cases", "fig99"], "fig99"),
])
def test_bad_input_exits_2_with_a_message(capsys, argv, message):
    code = main(["accuracy", "--duration-s", "1", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "flexlink accuracy" in err


def test_out_must_be_a_directory(capsys, tmp_path):
    target = tmp_path / "file"
    target.write_text("")
    assert main(["accuracy", *SHORT, "--out", str(target)]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_the_goal_is_met_only_when_both_loops_converge(capsys):
    code = main(["accuracy", *SHORT, "--length-m", "0.6"])
    out = capsys.readouterr().out
    assert code == 0
    assert ("converged: float too short, fixed too short; goal (RMS <= 1 %, float and fixed converge) NOT met: "
            "float too short (2 complete step(s), 3 needed; step 2: step shorter than the 3 s dwell); fixed too short") in out
    assert "goal (RMS <= 1 %, float and fixed converge) met" not in out
    assert "smallest converging bits {'weight_frac_bits': — (not met at the largest bits swept)}" in out
    assert "None" not in out
