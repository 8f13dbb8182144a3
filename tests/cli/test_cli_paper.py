"""``flexlink paper``: one case with its verdict line, JSON, option errors before anything runs."""

import json

import pytest

from hil.cli import main
from hil.studies.paper import run_case
from hil.studies.paper_cases import case_by_name


def test_one_case_prints_its_verdict_horizon(capsys):
    assert main(["paper", "--case", "fig5", "--duration-s", "40", "--sensing", "realistic"]) == 0
    out = capsys.readouterr().out
    expected = run_case(case_by_name("fig5"), duration_s=40.0).sim.metrics
    assert out.startswith("fig5           realistic sensing ") and "square:0.5:20, 40 s" in out
    assert expected.horizon in out and expected.horizon.startswith("verdict over steps 2..4 of 4, t = 10..39.992 s")


def test_one_case_as_json_with_progress_is_judged_with_both_sensings_by_default(capsys):
    assert main(["paper", "--case", "fig5_undamped", "--duration-s", "20", "--json", "--progress"]) == 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert [(r["sensing"], r["encoder_counts_per_rev"]) for r in rows] == [("paper", 2**24), ("realistic", 16384)]
    assert all(r["case"] == "fig5_undamped" and r["verdict"] == "too short" and r["converged"] is None for r in rows)
    assert "fig5_undamped (paper sensing) [" in captured.err and "100%" in captured.err


@pytest.mark.parametrize("argv, message", [
    (["--case", "fig9"], "paper case 'fig9' is unknown"),
    (["--case", "fig5", "--out", "x"], "cannot be combined with --case"),
    (["--long-horizon-s", "1000"], "give --out DIR"),
    (["--out", "x", "--duration-s", "50"], "use --long-horizon-s"),
    (["--out", "x", "--sensing", "paper"], "the report shows both sensings"),
    (["--controller", "fixed"], "--sensing both is not allowed with --controller fixed"),
])
def test_bad_option_combinations_stop_before_anything_runs(argv, message, capsys, tmp_path):
    assert main(["paper", *argv]) == 2
    assert message in capsys.readouterr().err
