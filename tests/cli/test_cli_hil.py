"""``flexlink hil run`` end to end on the loopback transport: summary JSON, MCAP and report on disk."""

import json
from pathlib import Path

from hil.cli import main
from hil.logs.mcap_log import read_run


def test_lockstep_run_prints_summary_and_writes_mcap_and_report(tmp_path, capsys):
    code = main(["hil", "run", "--timing", "lockstep", "--duration-s", "2", "--controller", "float",
                 "--out", str(tmp_path / "run"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == (0 if summary["passed"] else 1)
    assert summary["transport"] in ("socketcan", "uds")
    assert summary["timing"] == "lockstep"
    report = Path(summary["report"])
    assert report.is_file() and "## Closed-loop metrics" in report.read_text()
    run = read_run(summary["mcap"])
    assert run.complete
    torque_frames = [m for m in run.messages["/can/TorqueCommand"]]
    assert len(torque_frames) >= 240  # 2 s at 8 ms = 250 samples, all answered in lock-step


def test_bad_duration_stops_before_anything_runs(tmp_path, capsys):
    code = main(["hil", "run", "--duration-s", "-1", "--out", str(tmp_path / "run")])
    assert code == 2
    assert "duration" in capsys.readouterr().err
    assert not (tmp_path / "run" / "run.mcap").exists()


def test_bus_errors_are_one_line(tmp_path, capsys):
    """A bus option no run can use is a configuration error (exit 2); a bus that does not open, a bus error (1)."""
    from hil.cli import main
    from hil.can.transport.bus_spec import socketcan_available

    assert main(["hil", "run", "--interface", "virtual", "--channel", "x", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot cross processes" in err and "\n" not in err
    if not socketcan_available():  # (not the node verbs here: they set up the real-time scheduler of this process)
        assert main(["hil", "run", "--interface", "socketcan", "--channel", "vcan0", "--out", str(tmp_path)]) == 1
        err = capsys.readouterr().err.strip()
        assert "SocketCAN is not available on this kernel" in err and "\n" not in err


def test_a_bad_live_address_stops_before_anything_runs(tmp_path, capsys):
    code = main(["hil", "run", "--live", "localhost", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--live 'localhost' is not allowed" in err and "\n" not in err
    assert not (tmp_path / "run").exists()


def test_a_live_run_says_where_it_serves_and_still_writes_the_mcap(tmp_path, capsys):
    code = main(["hil", "run", "--timing", "lockstep", "--duration-s", "1", "--live", "127.0.0.1:0",
                 "--out", str(tmp_path / "run"), "--json"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert code == (0 if summary["passed"] else 1)
    assert "flexlink hil: live view on ws://127.0.0.1:" in captured.err
    assert read_run(summary["mcap"]).complete
