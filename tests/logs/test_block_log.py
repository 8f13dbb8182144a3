"""``hil.logs.block_log``: a block tap writes the frame-by-frame tap's messages (text, log time, topic order per
topic), observer calls and decoder counters; the plant's step rows as ``log_plant_steps`` writes them row by row."""

import math

import numpy as np
from mcap.reader import make_reader

from hil.can.protocol import Decoder
from hil.logs.digest import LiveDigest
from hil.logs.mcap_log import RunLog, logged_frames, read_run
from hil.nodes.step_log import STEP_DTYPE
from hil.rig.tap import TapLog, log_plant_steps


def _messages(path):
    """Per topic, the (log time, publish time, JSON bytes) of each message in file order."""
    per_topic = {}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            per_topic.setdefault(channel.topic, []).append((message.log_time, message.publish_time, message.data))
    return per_topic


def _digest_fields(digest):
    return (digest.per_message, digest.tap_counters, digest.states, digest.faults, digest.last_status,
            digest.last_timing, digest.step_time_s.tolist(), digest.start_ns, digest.topics)


def _tap_file(path, frames, blocks):
    decoder = Decoder(0)
    with RunLog(path) as log:
        log.observer = digest = LiveDigest(log, decoder)
        tap = TapLog(log, decoder, blocks=blocks)
        assert tap.blocks is blocks
        for k, frame in enumerate(frames):
            tap.add(frame, "tx" if k % 7 == 0 else "rx")
            if k % 97 == 0:
                tap.decode_pending(0.0)
        tap.decode_all()
    return _messages(path), digest.digest(), decoder.counters, tap.states.changes


def test_a_block_tap_writes_the_frame_by_frame_tap_s_messages(tmp_path, hil_mcap, damage_frames):
    frames = damage_frames([frame for frame, _ in logged_frames(read_run(hil_mcap))], np.random.default_rng(7),
                           {"corrupted": 0.01, "short": 0.005, "lost": 0.005, "repeated": 0.005, "foreign": 0.005,
                            "extended": 0.002, "remote": 0.002})
    one = _tap_file(tmp_path / "one.mcap", frames, blocks=False)
    block = _tap_file(tmp_path / "block.mcap", frames, blocks=True)
    assert block[0] == one[0]
    assert len(one[0]["/can/frames"]) == len(frames) and len(one[0]) > 10
    assert _digest_fields(block[1]) == _digest_fields(one[1])
    assert block[2] == one[2] and block[3] == one[3]
    assert one[2].bad_crc and one[2].wrong_length and one[2].foreign and one[2].repeated and one[3]


def _steps(n):
    rng = np.random.default_rng(3)
    steps = np.zeros(n, STEP_DTYPE)
    steps["sample"] = np.arange(n)
    for name in ("time_s", "reference_rad", "tip_rad", "hub_rad", "applied_torque_nm", "roundtrip_s", "lateness_s"):
        steps[name] = rng.normal(size=n)
    steps["wall_s"] = 1.7e9 + 0.008 * np.arange(n) + rng.random(n) * 1e-4
    steps["torque_q15"] = rng.integers(-32768, 32768, n)
    steps["answered"], steps["watchdog"] = rng.random(n) < 0.5, rng.random(n) < 0.1
    steps["roundtrip_s"][::5] = math.nan  # no answer: null
    steps["lateness_s"][3] = -0.0
    return steps


class _RowByRow(RunLog):
    """A RunLog whose ``log`` is overridden: ``log_plant_steps`` takes its row-by-row path."""

    def log(self, topic, payload, log_time_ns=None):
        super().log(topic, payload, log_time_ns)


def test_step_rows_are_logged_as_row_by_row(tmp_path):
    steps = _steps(300)
    for path, kind in ((tmp_path / "rows.mcap", _RowByRow), (tmp_path / "block.mcap", RunLog)):
        with kind(path) as log:
            assert log.plain is (kind is RunLog)
            log_plant_steps(log, steps[:120])
            log_plant_steps(log, steps[120:])
    rows, block = _messages(tmp_path / "rows.mcap"), _messages(tmp_path / "block.mcap")
    assert block == rows and len(rows["/plant/truth"]) == len(rows["/timing"]) == 300
    assert b'"roundtrip_s":null' in rows["/timing"][0][2]
