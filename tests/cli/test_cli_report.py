"""``flexlink report`` and ``flexlink replay`` on a run made by ``flexlink hil run``: files, JSON, exit codes."""

import json

import matplotlib.image
import pytest

from hil.cli import main
from hil.logs.mcap_log import read_run
from hil.logs.report import metadata_values


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    # 1.5 s is too short for the verdict (3 settled steps): the run FAILS on that criterion alone
    assert main(["hil", "run", "--timing", "lockstep", "--duration-s", "1.5", "--out", str(out), "--json"]) == 1
    summary = metadata_values(read_run(out / "run.mcap"), "summary")
    assert [c["name"] for c in summary["criteria"] if not c["passed"]] == ["converged"]
    return out


def test_report_writes_markdown_and_pngs_next_to_the_mcap(run_dir, capsys):
    capsys.readouterr()
    assert main(["report", str(run_dir / "run.mcap")]) == 0
    out = capsys.readouterr().out
    summary = metadata_values(read_run(run_dir / "run.mcap"), "summary")
    assert f"rms error {summary['metrics']['rms_error_rad']:.4g} rad" in out
    text = (run_dir / "run.report.md").read_text()
    for section in ("## Closed-loop metrics", "## Timing", "## Frames", "## Controller", "## Run configuration"):
        assert section in text
    assert "![tip, hub and torque](run.loop.png)" in text
    for name in ("run.loop.png", "run.timing.png"):
        assert matplotlib.image.imread(run_dir / name).shape[0] > 100


def test_report_json_and_out_directory(run_dir, tmp_path, capsys):
    capsys.readouterr()
    assert main(["report", str(run_dir / "run.mcap"), "--out", str(tmp_path / "r"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    summary = metadata_values(read_run(run_dir / "run.mcap"), "summary")
    assert data["metrics"] == summary["metrics"] and data["frames"]["nodes"] == summary["frames"]
    assert data["files"]["report"] == str(tmp_path / "r" / "run.report.md")
    assert (tmp_path / "r" / "run.timing.png").is_file()


def test_replay_exit_codes(run_dir, capsys):
    mcap = str(run_dir / "run.mcap")
    assert main(["replay", mcap, "--controller", "fixed"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("MATCH") and "ParamAck) recorded 2, replayed 2, compared 2, mismatches 0" in text  # enable, disable
    assert main(["replay", mcap, "--set", "learning_rate=0.07", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert not data["matched"] and data["mismatches"] > 0 and data["settings"] == {"learning_rate": 0.07}


@pytest.mark.parametrize("verb", ["report", "replay"])
def test_missing_or_bad_file_exits_2(verb, tmp_path, capsys):
    assert main([verb, str(tmp_path / "nope.mcap")]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main([verb, str(junk)]) == 2
    assert "error" in capsys.readouterr().err
