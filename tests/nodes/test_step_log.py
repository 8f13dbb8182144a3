"""``hil.nodes.step_log``: the plant's per-sample records in RAM or streamed to a file, the same either way."""

import math

import numpy as np
import pytest

from hil.nodes.step_log import CHUNK_ROWS, FIELDS, STEP_DTYPE, StepLog, StepLogTail, read_step_log, step_log_path


def _row(k):
    return {"sample": k, "wall_s": 1.7e9 + 0.008 * k, "time_s": 0.008 * k, "reference_rad": 0.5 * (k % 2),
            "tip_rad": math.sin(k), "hub_rad": math.cos(k), "torque_q15": (k * 37) % 65536 - 32768,
            "applied_torque_nm": 0.001 * k, "answered": k % 3 != 0, "roundtrip_s": None if k % 3 == 0 else 1e-3,
            "lateness_s": None if k % 5 == 0 else 1e-5 * k, "watchdog": k > 400}


def test_a_streamed_log_reads_back_as_the_in_memory_one(tmp_path):
    rows = 3 * CHUNK_ROWS + 17
    ram, streamed = StepLog(), StepLog(tmp_path / "plant.steps")
    for k in range(rows):
        ram.append(**_row(k))
        streamed.append(**_row(k))
    streamed.close()
    back = read_step_log(tmp_path / "plant.steps")
    assert len(back) == rows == ram.steps == streamed.steps
    for name in FIELDS:
        np.testing.assert_array_equal(back[name], ram.column(name))
    assert math.isnan(back["roundtrip_s"][0]) and back["roundtrip_s"][1] == 1e-3
    assert back["torque_q15"].tolist() == [_row(k)["torque_q15"] for k in range(rows)]


def test_the_file_grows_per_chunk_and_ram_holds_one_chunk(tmp_path):
    log = StepLog(tmp_path / "plant.steps")
    for k in range(CHUNK_ROWS - 1):
        log.append(**_row(k))
    assert (tmp_path / "plant.steps").stat().st_size == 0  # nothing flushed before a chunk is full
    log.append(**_row(CHUNK_ROWS - 1))
    assert (tmp_path / "plant.steps").stat().st_size == CHUNK_ROWS * STEP_DTYPE.itemsize
    for k in range(10 * CHUNK_ROWS):
        log.append(**_row(k))
    assert log._kept == [] and log._chunk.nbytes == CHUNK_ROWS * STEP_DTYPE.itemsize
    with pytest.raises(RuntimeError, match="in-memory"):
        log.records()


def test_a_truncated_file_keeps_every_whole_record(tmp_path):
    path = tmp_path / "plant.steps"
    log = StepLog(path)
    for k in range(CHUNK_ROWS):
        log.append(**_row(k))
    log.close()
    with path.open("ab") as stream:
        stream.write(b"\x01\x02\x03")  # a record cut by a kill
    assert len(read_step_log(path)) == CHUNK_ROWS


def test_the_step_log_lies_beside_the_report():
    assert step_log_path("runs/x/plant.json").as_posix() == "runs/x/plant.steps"


def test_a_tail_reads_each_record_once_as_the_writer_appends(tmp_path):
    path = tmp_path / "plant.steps"
    tail = StepLogTail(path)
    assert len(tail.read_new()) == 0  # before the plant created its file
    log = StepLog(path)
    seen = []
    for k in range(3 * CHUNK_ROWS):
        log.append(**_row(k))
        seen.extend(tail.read_new()["sample"].tolist())
    with path.open("ab") as stream:
        stream.write(b"\x01\x02\x03")  # the first bytes of a record still being written
    seen.extend(tail.read_new()["sample"].tolist())
    assert seen == list(range(3 * CHUNK_ROWS))  # every whole record once, in order; the partial one waits
