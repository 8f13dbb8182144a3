"""The one error path: every mistake the issue lists -> one line naming what and why -> its exit code.

Each row runs the real verb (in process, through ``hil.cli.main``) on a bad input and checks that
stderr is exactly one ``flexlink VERB: error: ...`` line containing the expected words, that no
traceback reaches the user, that the exit code is the documented one, and that nothing was
written. Ctrl-C, SIGKILL-free shutdown and a closed stdout run the CLI as a subprocess.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.can.protocol import frame_id
from hil.can.secoc import write_key_file
from hil.can.transport import open_bus
from hil.cli import main
from hil.logs.mcap_log import RunLog, read_run


def _socketcan_available() -> bool:
    try:
        open_bus("vcan0").shutdown()
    except Exception:  # noqa: BLE001 - any failure means: not here
        return False
    return True


NO_SOCKETCAN = pytest.mark.skipif(_socketcan_available(), reason="vcan0 opens here: nothing to refuse")
OUT_VERBS = [  # every verb with an output directory option, in the shape that makes it run quickly
    ["hil", "run", "--timing", "lockstep", "--duration-s", "0.5"],
    ["sim", "--duration-s", "0.5"],
    ["export-c", "--golden-steps", "0"],
    ["accuracy", "--duration-s", "0.5", "--sweep-bits", "16:16"],
    ["paper"],
]


def _scenario(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


def _run(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def _assert_one_line(err: str, verb: str, *words: str) -> None:
    assert err.count("\n") == 1 and err.startswith(f"flexlink {verb}: error: "), err
    for word in words:
        assert word in err, (word, err)


@NO_SOCKETCAN
@pytest.mark.parametrize("argv", [["hil", "run", "--duration-s", "0.5"], ["plant"], ["controller"]])
def test_vcan0_without_socketcan(argv, tmp_path, capsys):
    key = [] if argv[0] == "hil" else ["--key-file", str(write_key_file(tmp_path / "k"))]
    code, err = _run([*argv, "--channel", "vcan0", *key, *([] if argv[0] != "hil" else ["--out", str(tmp_path / "r")])],
                     capsys)
    assert code == 1
    _assert_one_line(err, argv[0], "vcan0", "no SocketCAN", "--channel auto")
    assert not (tmp_path / "r" / "run.mcap").exists()


def test_uds_channel_in_a_missing_directory(tmp_path, capsys):
    code, err = _run(["hil", "run", "--duration-s", "0.5", "--channel", "uds:/nonexistent/dir/bus.sock",
                      "--out", str(tmp_path / "r")], capsys)
    assert code == 1
    _assert_one_line(err, "hil", "/nonexistent/dir", "does not exist")
    assert not (tmp_path / "r" / "run.mcap").exists()


def test_controller_on_a_uds_channel_in_a_missing_directory(tmp_path, capsys):
    # (a uds: channel nobody serves gets a broker of the node's own, so a second node joins it: only
    # a broker that cannot start is an error)
    code, err = _run(["controller", "--channel", "uds:/nonexistent/dir/bus.sock",
                      "--key-file", str(write_key_file(tmp_path / "k"))], capsys)
    assert code == 1
    _assert_one_line(err, "controller", "/nonexistent/dir", "does not exist")


@pytest.mark.parametrize("argv", OUT_VERBS, ids=lambda a: a[0])
def test_out_at_an_existing_file(argv, tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("keep me")
    start = time.monotonic()
    code, err = _run([*argv, "--out", str(target)], capsys)
    assert code == 2
    _assert_one_line(err, argv[0], "--out", str(target), "exists and is not a directory")
    assert target.read_text() == "keep me"
    assert time.monotonic() - start < 5.0  # refused before the work (paper alone takes ~30 s)


@pytest.mark.parametrize("argv", OUT_VERBS, ids=lambda a: a[0])
def test_out_at_an_unwritable_path(argv, capsys):
    code, err = _run([*argv, "--out", "/proc/flexlink-out"], capsys)  # not creatable, even for root
    assert code == 2
    _assert_one_line(err, argv[0], "--out", "/proc/flexlink-out", "not writable")


def test_report_and_analyze_outputs_are_checked_first(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    code, err = _run(["analyze", "--length-m", "0.4", "--plot", str(target)], capsys)
    assert code == 2
    _assert_one_line(err, "analyze", "--plot", "exists and is not a directory")
    run = tmp_path / "run.mcap"
    with RunLog(run):
        pass
    code, err = _run(["report", str(run), "--out", str(target)], capsys)
    assert code == 2
    _assert_one_line(err, "report", "--out", "exists and is not a directory")


@pytest.mark.parametrize("text, words", [
    ("beam = 5\n", ("scenario beam = 5", "table")),
    ("beam = [1, 2]\n", ("scenario beam = [1, 2]", "table")),
    ("fault = 3\n", ("scenario fault = 3", "list of tables")),
    ('[pass]\nmax_overshoot_pct = "x"\n', ("pass.max_overshoot_pct = 'x'", "number")),
    ('[beam]\nlength_m = "long"\n', ("scenario [beam]: length_m = 'long'", "number")),
    ('[[fault]]\nkind = "drop"\nnode = "plant"\nstart_s = "soon"\n', ("fault[0].start_s = 'soon'", "number")),
    ("duration_s = true\n", ("scenario.duration_s = True", "number")),
    ('recover = "yes"\n', ("scenario.recover = 'yes'", "true or false")),
], ids=["beam-int", "beam-list", "fault-int", "pass-str", "beam-field-str", "fault-field-str", "duration-bool",
        "recover-str"])
def test_scenario_type_errors_at_load_time(text, words, tmp_path, capsys):
    code, err = _run(["hil", "run", "--scenario", _scenario(tmp_path, text), "--out", str(tmp_path / "r")], capsys)
    assert code == 2
    _assert_one_line(err, "hil", *words)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("reference, words", [
    ("bogus", ("reference 'bogus'", "unknown kind")),
    ("square:0.5", ("square needs",)),
    ("step:0", ("has no step",)),
    ("file:/nonexistent.csv", ("does not exist",)),
])
def test_bad_reference_is_refused_before_the_nodes_start(reference, words, tmp_path, capsys):
    code, err = _run(["hil", "run", "--reference", reference, "--out", str(tmp_path / "r")], capsys)
    assert code == 2
    _assert_one_line(err, "hil", *words)
    assert not (tmp_path / "r").exists()


def test_full_disk_is_one_line_naming_the_file(tmp_path, capsys, monkeypatch):
    """/dev/full answers every write with ENOSPC: the real kernel error through the real writer."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    from hil.cli import sim

    def write_to_full_disk(result, data, out):
        with RunLog("/dev/full"):
            pass

    monkeypatch.setattr(sim, "write_outputs", write_to_full_disk)
    code, err = _run(["sim", "--duration-s", "0.5", "--out", str(tmp_path / "r")], capsys)
    assert code == 1
    _assert_one_line(err, "sim", os.strerror(errno.ENOSPC), "/dev/full")


def test_debug_shows_the_traceback(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown kind"):
        main(["--debug", "hil", "run", "--reference", "bogus", "--out", str(tmp_path / "r")])


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    from importlib.metadata import version

    assert capsys.readouterr().out.strip() == f"flexlink {version('flexlink')}"


def test_a_closed_stdout_is_quiet():
    """``flexlink ... | head``: the reader is gone before the verb prints; no traceback, no 'Exception ignored'."""
    process = subprocess.Popen([sys.executable, "-m", "hil", "analyze", "--length-m", "0.4", "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()
    err = process.stderr.read().decode()
    assert process.wait(60) == 1
    assert err == ""


def _live_samples(path: Path) -> int:
    """PlantTruthAngles frames (one per plant sample) in the complete chunks of a run log being written."""
    frames = read_run(path).messages.get("/can/frames", []) if path.exists() else []
    truth_id = frame_id("PlantTruthAngles", 0)
    return sum(m.data["id"] == truth_id for m in frames)


def test_ctrl_c_during_hil_run_stops_nodes_finalises_log_and_writes_report(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--duration-s", "60", "--out", str(out),
                                "--channel", f"uds:{tmp_path / 'bus.sock'}"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120  # the nodes start slowly on a loaded machine (load 25 seen here)
    while time.monotonic() < deadline and (sampled := _live_samples(out / "run.mcap")) <= 50:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    assert sampled > 50, "the plant did not start sampling within 120 s"
    out_text, err_text = (s.decode() for s in process.communicate(timeout=60))
    assert process.returncode == 130, (err_text[-2000:], out_text[-500:])
    assert "Traceback" not in err_text and "interrupted" in err_text
    assert "interrupted (Ctrl-C)" in out_text and "report" in out_text
    run = read_run(out / "run.mcap")
    assert run.complete and len(run.messages["/plant/truth"]) > 0
    assert (out / "run.report.md").is_file()
    for name in ("plant", "controller"):  # both nodes stopped cleanly and wrote their reports
        assert (out / f"{name}.json").is_file()


def test_a_node_without_a_key_and_a_key_file_too_open_are_refused_naming_why(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("FLEXLINK_KEY_FILE", raising=False)
    code, err = _run(["controller", "--channel", "uds:/nonexistent/dir/bus.sock"], capsys)
    assert code == 2
    _assert_one_line(err, "controller", "no SecOC key", "--key-file", "flexlink keygen")
    loose = write_key_file(tmp_path / "loose")
    loose.chmod(0o644)
    code, err = _run(["plant", "--key-file", str(loose)], capsys)
    assert code == 2
    _assert_one_line(err, "plant", "mode 0644", "chmod 600")


def test_keygen_writes_a_0600_file_and_never_overwrites(tmp_path, capsys):
    path = tmp_path / "deploy.key"
    assert _run(["keygen", "--out", str(path)], capsys)[0] == 0
    assert path.stat().st_mode & 0o777 == 0o600 and len(bytes.fromhex(path.read_text().strip())) == 16
    before = path.read_text()
    code, err = _run(["keygen", "--out", str(path)], capsys)
    assert code == 2 and "never overwritten" in err and path.read_text() == before


def test_exit_at_once_runs_the_atexit_handlers_flushes_and_keeps_the_status_but_not_with_a_thread_running():
    """``hil run`` ends with ``os._exit`` (no module teardown): the ``atexit`` handlers still run (a profiler's dump),
    the buffered output still arrives and the status is the verb's; a process with a thread still running is left to
    the interpreter's own exit."""
    script = ("import atexit, sys, threading\n"
              "from hil.cli import _exit_at_once\n"
              "atexit.register(lambda: print('atexit ran'))\n"
              "if sys.argv[1] == 'thread':\n"
              "    threading.Thread(target=threading.Event().wait, args=(0.5,)).start()\n"
              "print('buffered', end=' ')\n"
              "_exit_at_once(7)\n"
              "print('after')\n")
    done = subprocess.run([sys.executable, "-c", script, "alone"], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout) == (7, "buffered atexit ran\n"), done.stderr
    with_thread = subprocess.run([sys.executable, "-c", script, "thread"], capture_output=True, text=True, timeout=60)
    assert (with_thread.returncode, with_thread.stdout) == (0, "buffered after\natexit ran\n"), with_thread.stderr
