"""CAN captures in the formats the usual CAN tools read and write, through python-can's own writers.

``export_capture(mcap, out, fmt)`` writes a HIL run's raw bus (``/can/frames``: every frame the
tap saw, in bus order, with its bus timestamp and direction) as

- ``candump``: the can-utils ``candump -L`` log (``(1718000000.123456) vcan0 688#...``; ``.log``),
- ``asc``: Vector ASCII log (``.asc``; timestamps relative to the first frame),
- ``blf``: Vector binary logging format (``.blf``),
- ``trc``: PEAK PCAN-View trace, version 2.1 (``.trc``).

``read_capture(path)`` reads any of them back (python-can's ``LogReader``, chosen by suffix);
``hil.logs.replay.replay_capture`` feeds such a capture, e.g. one taken on a real rig with
``candump -L`` or CANalyzer, through a fresh controller core.

Frames the tap sent itself (the host's commands, ``tx``) are marked ``is_rx = False``; the rest
are received frames. The CAN channel written is ``channel`` (default ``vcan0``, the name
``candump`` logs carry; BLF and ASC store channel 1).
"""

from __future__ import annotations

from pathlib import Path

import can

from hil.logs.mcap_log import logged_frames, read_run

FORMATS: dict[str, str] = {"candump": ".log", "asc": ".asc", "blf": ".blf", "trc": ".trc"}
"""Export format -> the file suffix python-can's ``LogReader`` knows it by."""
_WRITERS: dict[str, type[can.io.generic.MessageWriter]] = {
    "candump": can.CanutilsLogWriter, "asc": can.ASCWriter, "blf": can.BLFWriter, "trc": can.TRCWriter,
}
READABLE_SUFFIXES = tuple(FORMATS.values())


def format_of(path: Path) -> str:
    """The export format a file name's suffix names; ``ValueError`` naming the allowed suffixes."""
    for name, suffix in FORMATS.items():
        if path.suffix.lower() == suffix:
            return name
    raise ValueError(f"capture {str(path)!r}: suffix {path.suffix!r} is not one of {', '.join(READABLE_SUFFIXES)}")


def export_capture(mcap: str | Path, out: str | Path, fmt: str | None = None, channel: str = "vcan0") -> int:
    """Write the raw frames of the run log ``mcap`` to ``out`` in ``fmt`` (None: by ``out``'s suffix).

    Returns the number of frames written. ``ValueError`` for an unknown format or a suffix that
    does not match it (python-can's readers pick the parser by suffix), or a file without frames.
    """
    out = Path(out)
    fmt = format_of(out) if fmt is None else fmt
    if fmt not in FORMATS:
        raise ValueError(f"format = {fmt!r} is not allowed; choose one of {', '.join(FORMATS)}")
    if out.suffix.lower() != FORMATS[fmt]:
        raise ValueError(f"--out {str(out)!r}: a {fmt} capture must end in {FORMATS[fmt]} (how readers recognise it)")
    frames = logged_frames(read_run(mcap))
    if not frames:
        raise ValueError(f"{mcap}: no /can/frames to export (not a HIL run log?)")
    writer = _WRITERS[fmt](out, channel=channel) if fmt == "candump" else _WRITERS[fmt](out)
    with writer:
        for frame, direction in frames:
            frame.is_rx = direction != "tx"
            writer.on_message_received(frame)
    return len(frames)


def read_capture(path: str | Path) -> list[can.Message]:
    """Every data frame of the capture ``path`` (candump ``.log``, ``.asc``, ``.blf``, ``.trc``), in file order."""
    path = Path(path)
    format_of(path)
    with can.LogReader(path) as reader:
        return [m for m in reader if not m.is_error_frame]
