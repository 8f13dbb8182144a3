"""``hil.logs.capture`` and ``flexlink export-log`` / ``replay CAPTURE``: a run's bus as candump, ASC, BLF and TRC,
read back by python-can's own readers and by cantools, and replayed through a fresh controller."""

import cantools
import pytest

from hil.can.protocol import DBC_PATH, frame_id
from hil.cli import main
from hil.logs.capture import FORMATS, export_capture, read_capture
from hil.logs.mcap_log import logged_frames, read_run
from hil.logs.replay import replay_capture
from hil.rig.run import run_config_of
from hil.rig.scenario import scenario_from_dict, with_overrides

TIMESTAMP_RESOLUTION_S = {"candump": 1e-6, "asc": 1e-6, "blf": 1e-5, "trc": 1e-4}
"""What each format stores: candump and ASC µs, BLF 10 µs (python-can's writer), TRC 2.1 0.1 ms."""


@pytest.fixture(scope="module")
def recorded(hil_mcap):
    return logged_frames(read_run(hil_mcap))


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_format_round_trips_through_python_cans_reader(hil_mcap, recorded, tmp_path, fmt):
    out = tmp_path / f"bus{FORMATS[fmt]}"
    assert export_capture(hil_mcap, out, fmt) == len(recorded) > 250
    back = read_capture(out)
    assert len(back) == len(recorded)
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(f.arbitration_id, bytes(f.data)) for f, _ in recorded]
    start, first = recorded[0][0].timestamp, back[0].timestamp  # ASC keeps times relative to the first frame
    worst_s = max(abs((m.timestamp - first) - (f.timestamp - start)) for m, (f, _) in zip(back, recorded))
    assert worst_s <= TIMESTAMP_RESOLUTION_S[fmt]
    if fmt in ("candump", "asc", "blf"):  # TRC 2.1 as python-can writes it keeps no direction
        assert [m.is_rx for m in back] == [direction != "tx" for _, direction in recorded]


def test_cantools_decodes_the_candump_log_as_the_run_log_does(hil_mcap, tmp_path):
    out = tmp_path / "bus.log"
    export_capture(hil_mcap, out)
    db = cantools.database.load_file(DBC_PATH)
    torque_id = frame_id("TorqueCommand")
    with out.open() as stream:
        parsed = [entry for entry in cantools.logreader.Parser(stream) if entry.frame_id == torque_id]
    decoded = [db.decode_message(torque_id, entry.data, decode_choices=False) for entry in parsed]
    logged = [m.data for m in read_run(hil_mcap).messages["/can/TorqueCommand"]]
    assert len(decoded) == len(logged) == 250
    assert [d["sample_counter"] for d in decoded] == [m["sample_counter"] for m in logged]
    assert [d["torque_q15"] for d in decoded] == pytest.approx([m["torque_q15"] for m in logged], abs=1 / 32768)


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_a_capture_replays_bit_for_bit_with_the_scenarios_configuration(hil_mcap, hil_run, tmp_path, suffix):
    """A capture carries no configuration: the scenario the run was made from gives it."""
    out = tmp_path / f"bus{suffix}"
    export_capture(hil_mcap, out)
    result = replay_capture(out, run_config_of(scenario_from_dict(with_overrides(hil_run))))
    assert result.matched and result.compared == result.recorded == 250 and result.mismatches == 0
    other = replay_capture(out, run_config_of(scenario_from_dict(with_overrides(hil_run, length_m=0.8))))
    assert not other.matched and other.mismatches > 0  # another beam's configuration: not the recorded firmware


def test_the_cli_exports_and_replays_a_capture(hil_mcap, tmp_path, capsys):
    out = tmp_path / "bus.asc"
    assert main(["export-log", str(hil_mcap), "--format", "asc", "--out", str(out)]) == 0
    assert "frames ->" in capsys.readouterr().out
    code = main(["replay", str(out), "--controller", "fixed", "--duration-s", "2", "--timing", "lockstep", "--json"])
    assert code == 0 and '"matched": true' in capsys.readouterr().out


@pytest.mark.parametrize(("argv", "message"), [
    (["--format", "blf", "--out", "x.log"], "must end in .blf"),
    (["--out", "x.txt"], "is not one of .log, .asc, .blf, .trc"),
])
def test_export_log_refuses_a_suffix_readers_would_not_recognise(hil_mcap, tmp_path, capsys, argv, message):
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    assert main(["export-log", str(hil_mcap), *argv]) == 2
    assert message in capsys.readouterr().err
