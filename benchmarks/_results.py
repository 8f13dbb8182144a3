"""The one output point of every ``--json`` benchmark: print the result, and keep it with where it came from.

``publish(name, result)`` prints ``result`` as JSON on stdout (what ``--json`` always printed) and writes
``benchmarks/results/<name>.json``: ``{"meta": {...}, "result": result}``, the metadata being the command
line, the UTC start and end of the process, the machine (``platform``, CPU count, CPU model from
``/proc/cpuinfo``) and the load averages (1, 5, 15 min) when the result was written. ``python
benchmarks/measurements.py`` renders ``docs/measurements.md`` from these files.

A script imports it at its output point (``from _results import publish``): run as ``python
benchmarks/X.py``, ``benchmarks/`` is ``sys.path[0]``; tests that load a script as a module never reach it.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shlex
import sys
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"
ROOT = RESULTS_DIR.parents[1]


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.split(":", 1)[0].strip() in ("model name", "Model", "cpu model"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _started_utc() -> str | None:
    """The process's start (``/proc/self/stat`` field 22 after the boot time), ISO 8601 UTC."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        ticks = int(fields[19])
        boot = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                    if line.startswith("btime "))
    except (OSError, ValueError, IndexError, StopIteration):
        return None
    start = boot + ticks / os.sysconf("SC_CLK_TCK")
    return _dt.datetime.fromtimestamp(start, _dt.timezone.utc).isoformat(timespec="seconds")


def _command() -> str:
    script = Path(sys.argv[0]).resolve()
    try:
        script_text = str(script.relative_to(ROOT))
    except ValueError:
        script_text = sys.argv[0]
    return shlex.join(["python", script_text, *sys.argv[1:]])


def metadata() -> dict:
    """Where and how this result was produced."""
    return {
        "command": _command(),
        "started_utc": _started_utc(),
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "cpu_model": _cpu_model()},
        "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()],
    }


def publish(name: str, result, *, indent: int | None = None) -> None:
    """Print ``result`` as JSON and write it with its metadata to ``benchmarks/results/<name>.json``."""
    print(json.dumps(result, indent=indent))
    RESULTS_DIR.mkdir(exist_ok=True)
    record = {"meta": metadata(), "result": result}
    (RESULTS_DIR / f"{name}.json").write_text(json.dumps(record, indent=1) + "\n")
