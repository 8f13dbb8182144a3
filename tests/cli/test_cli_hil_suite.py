"""``flexlink hil suite``: bad input is one line and exit 2 before anything runs; a failing case exits 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main

SUITE_SCENARIOS = Path(__file__).parents[1] / "rig" / "suite_scenarios"


def _scenario(folder: Path, name: str, extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\nduration_s = 2.0\n[pass]\nrequire_converged = false\n{extra}')
    return path


@pytest.mark.parametrize("argv, message", [
    (["{tmp}/missing"], "{tmp}/missing: no such scenario file or folder"),
    (["{tmp}/cases", "-k", "nothing"], "-k 'nothing': no case name contains it"),
    (["{tmp}/cases", "--parallel", "0"], "--parallel 0: allowed an integer >= 1"),
    (["{tmp}/cases", "--timing", "realtime", "--parallel", "2"], "--parallel 2: real-time cases would share the CPU"),
    (["{tmp}/cases", "--parallel", "2", "--channels", "vcan0"], "--channels 'vcan0': 1 channel(s) for --parallel 2"),
    (["{tmp}/bad.toml"], "{tmp}/bad.toml: scenario suite.seed[0] = 1.5 is out of range"),
    (["{tmp}/cases", "--junit", "{tmp}"], "--junit '{tmp}' is a directory, not a file"),
])
def test_bad_input_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys, argv, message):
    _scenario(tmp_path / "cases", "one")
    _scenario(tmp_path / "cases", "two")
    _scenario(tmp_path, "bad", "[suite]\nseed = [1.5]\n")
    out = tmp_path / "out"
    code = main(["hil", "suite", *(a.format(tmp=tmp_path) for a in argv), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("flexlink hil suite: error: ") and "\n" not in err
    assert message.format(tmp=tmp_path) in err
    assert not out.exists()


def test_hil_run_keeps_its_error_prefix(tmp_path, capsys):
    assert main(["hil", "run", "--duration-s", "-1", "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err.startswith("flexlink hil: error: ")


def test_a_failing_case_exits_1_and_writes_junit_html_and_json(tmp_path, capsys):
    junit, html = tmp_path / "junit.xml", tmp_path / "report.html"
    code = main(["hil", "suite", str(SUITE_SCENARIOS), "-k", "imposs", "--out", str(tmp_path / "runs"),
                 "--junit", str(junit), "--html", str(html), "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert code == 1 == printed["exit_code"]
    [case] = printed["cases"]
    assert case["name"] == "impossible" and case["status"] == "failed" and case["failures"]
    assert Path(case["mcap"]).is_file() and printed["junit"] == str(junit) and printed["html"] == str(html)
    assert junit.is_file() and html.read_text().startswith("<!DOCTYPE html>")
