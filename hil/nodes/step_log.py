"""The plant node's per-sample record, in RAM for an in-process core or streamed to a file by the plant process.

One record per sample (``STEP_DTYPE``, little-endian, packed, 78 bytes): sample number, wall time
``wall_s`` [s] (``time.time()`` when the sample's frames were built: the clock of the CAN frame
timestamps), plant time ``time_s`` [s], ``reference_rad``, ``tip_rad``, ``hub_rad`` [rad], the
command held ``torque_q15`` (Q15 fraction of the torque limit, raw int), ``applied_torque_nm``
[N·m], ``answered`` (the sample's TorqueCommand arrived in time), ``roundtrip_s`` and
``lateness_s`` [s] (NaN: none), ``watchdog`` (tripped). ``StepLog(path)`` appends the records to
``path`` every ``CHUNK_ROWS`` samples (1 s at 8 ms) and keeps no more than that chunk in RAM, so
a plant process of any run length stays flat and a killed run keeps all but its last second;
``StepLog()`` keeps every record in RAM (``column``). ``read_step_log(path)`` reads a file back;
``StepLogTail(path)`` reads what a running plant appended since its last read (the orchestrator's
batches of ``/plant/truth`` and ``/timing``).
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np

STEP_DTYPE = np.dtype([
    ("sample", "<i8"), ("wall_s", "<f8"), ("time_s", "<f8"), ("reference_rad", "<f8"), ("tip_rad", "<f8"),
    ("hub_rad", "<f8"), ("torque_q15", "<i4"), ("applied_torque_nm", "<f8"), ("answered", "?"),
    ("roundtrip_s", "<f8"), ("lateness_s", "<f8"), ("watchdog", "?"),
])
FIELDS = STEP_DTYPE.names
CHUNK_ROWS = 125


class StepLog:
    """Per-sample records (see the module docstring); ``path`` None keeps them in RAM."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.steps = 0
        self._chunk = np.zeros(CHUNK_ROWS, STEP_DTYPE)
        self._rows = 0
        self._kept: list[np.ndarray] = []
        self._file: BinaryIO | None = None if self.path is None else self.path.open("wb")

    def append(self, **values: float | int | bool | None) -> None:
        """One sample's record; every field of ``STEP_DTYPE`` by name (None -> NaN for the times)."""
        row = self._chunk[self._rows]
        for name in FIELDS:
            value = values[name]
            row[name] = np.nan if value is None else value
        self._rows += 1
        self.steps += 1
        if self._rows == CHUNK_ROWS:
            self.flush()

    def flush(self) -> None:
        """Write (or keep) the records since the last flush."""
        rows, self._rows = self._chunk[:self._rows], 0
        if self.path is None:
            self._kept.append(rows.copy())
        elif self._file is not None and len(rows):
            self._file.write(rows.tobytes())
            self._file.flush()

    def close(self) -> None:
        """Flush and close the file (if any)."""
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None

    def records(self) -> np.ndarray:
        """Every record so far (RAM mode only)."""
        if self.path is not None:
            raise RuntimeError("records() needs an in-memory StepLog; read_step_log(path) reads a file")
        return np.concatenate([*self._kept, self._chunk[:self._rows]])

    def column(self, name: str) -> np.ndarray:
        """One field of every record so far (RAM mode only)."""
        return self.records()[name]


def step_log_path(report: str | Path) -> Path:
    """Where a plant process with the JSON report ``report`` streams its step log: ``report`` with suffix ``.steps``."""
    return Path(report).with_suffix(".steps")


def read_step_log(path: str | Path) -> np.ndarray:
    """The records of a step-log file (a truncated last record is ignored)."""
    data = Path(path).read_bytes()
    usable = len(data) - len(data) % STEP_DTYPE.itemsize
    return np.frombuffer(data[:usable], STEP_DTYPE)


class StepLogTail:
    """The whole records appended to a step-log file since the previous ``read_new`` (a reader beside the writer)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._offset = 0

    def read_new(self) -> np.ndarray:
        """The new whole records (none while the file does not exist); a partial last record waits for its rest."""
        try:
            with self.path.open("rb") as stream:
                stream.seek(self._offset)
                data = stream.read()
        except FileNotFoundError:
            return np.zeros(0, STEP_DTYPE)
        usable = len(data) - len(data) % STEP_DTYPE.itemsize
        self._offset += usable
        return np.frombuffer(data[:usable], STEP_DTYPE)
