"""Soak benchmark: a long real-time HIL run — RSS of every process over time, MCAP size, losses, overruns.

    python benchmarks/bench_soak.py [--minutes 60] [--channel auto] [--sample-s 10] [--json]

Starts ``flexlink hil run`` (fixed controller, nominal scenario, real time) for ``--minutes``
and samples the resident set size (``VmRSS``) of the orchestrator and of each child it started
(UDS broker, controller, plant) every ``--sample-s`` seconds. Reports RSS per process at the
start of sampling, the middle and the end (0 / 30 / 60 min of a 60-minute soak) and its slope in MB/h (least squares over all
samples after the first minute while the plant runs: the orchestrator's summary and report
after the run are not the run; its peak, ``VmHWM``, includes them), MCAP MB per hour of run, and per hour of real-time running:
deadline misses, unanswered samples (``/timing`` answered = false), lost frames and harness
overruns (``summary.harness``). A benchmark, not a test: the figures depend on the machine
and its load; ``tests/rig/test_soak.py`` (marker ``soak``, skipped by default) runs 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hil.logs.mcap_log import RunScan
from hil.rig.run import node_role

ROLES = {"hil.can.transport": "broker"}
"""Spawned helpers by the module they run (the nodes: ``hil.rig.run.node_role``)."""


def rss_mb(pid: int, field: str = "VmRSS") -> float | None:
    """Resident set size of ``pid`` [MB] (``VmHWM``: its peak so far), None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def processes(orchestrator: int) -> dict[str, int]:
    """The orchestrator and its children by role (broker, controller, plant)."""
    found = {"orchestrator": orchestrator}
    try:
        children = Path(f"/proc/{orchestrator}/task/{orchestrator}/children").read_text().split()
    except FileNotFoundError:
        return found
    for pid in map(int, children):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_text().split("\0")
        except FileNotFoundError:
            continue
        role = node_role(pid) or ROLES.get(argv[2] if len(argv) > 2 else "")
        if role:
            found[role] = pid
    return found


def soak(minutes: float, channel: str = "auto", sample_s: float = 10.0, out: Path | None = None) -> dict[str, Any]:
    """Run the soak (see the module docstring); the measured figures as a dict."""
    out = Path(tempfile.mkdtemp(prefix="flexlink-soak-")) if out is None else out
    out.mkdir(parents=True, exist_ok=True)
    duration_s = minutes * 60
    command = [sys.executable, "-m", "hil", "hil", "run", "--duration-s", f"{duration_s:g}", "--controller", "fixed",
               "--channel", channel, "--out", str(out / "run"), "--json"]
    summary_path = out / "summary.json"  # a file, not a pipe: the summary (>64 kB) must not block the run's exit
    with summary_path.open("wb") as stdout:
        process = subprocess.Popen(command, stdout=stdout, stderr=subprocess.DEVNULL)
    samples: list[dict[str, Any]] = []
    start = None
    while process.poll() is None:
        pids = processes(process.pid)
        if start is None and "plant" in pids and (out / "run" / "run.mcap").exists():
            start = time.monotonic()
        if start is not None:
            row = {"t_s": time.monotonic() - start}
            row.update({role: rss_mb(pid) for role, pid in pids.items()})
            row["orchestrator_peak"] = rss_mb(process.pid, "VmHWM")
            samples.append(row)
        time.sleep(sample_s if start is not None else 0.2)
    summary = json.loads(summary_path.read_text())
    return _figures(summary, samples, out / "run" / "run.mcap")


def _figures(summary: dict[str, Any], samples: list[dict[str, Any]], mcap: Path) -> dict[str, Any]:
    hours = summary["duration_s"] / 3600
    answered = [data["answered"] for topic, _t, data in RunScan(mcap) if topic == "/timing"]
    rss: dict[str, Any] = {}
    for role in ("orchestrator", "broker", "controller", "plant"):
        series = [(s["t_s"], s[role]) for s in samples if s.get(role) is not None and s.get("plant") is not None]
        if not series:
            continue
        times, values = np.array(series).T
        steady = times >= min(60.0, times[-1] / 2)
        slope = float(np.polyfit(times[steady] / 3600, values[steady], 1)[0]) if steady.sum() >= 2 else None
        rss[role] = {"start_mb": float(values[0]), "middle_mb": float(values[len(values) // 2]),
                     "end_mb": float(values[-1]), "slope_mb_per_h": slope}
    per_hour = (lambda count: None if hours == 0 or count is None else count / hours)
    return {
        "duration_s": summary["duration_s"], "rss": rss,
        "orchestrator_peak_mb": max((s["orchestrator_peak"] for s in samples if s.get("orchestrator_peak")), default=None),
        "mcap_mb_per_h": per_hour(mcap.stat().st_size / 1e6),
        "deadline_misses_per_h": per_hour(summary["deadline_misses"]),
        "unanswered_samples_per_h": per_hour(len(answered) - sum(answered)),
        "lost_frames_per_h": per_hour(summary["frames"]["lost"]),
        "harness_overruns_per_h": per_hour(summary["harness"]["overruns"]),
        "harness_overruns": summary["harness"]["overruns"], "worst_lateness_s": summary["harness"]["worst_lateness_s"],
        "transport": summary["transport"], "passed": summary["passed"], "invalid": summary["invalid"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the real-time run (default 60)")
    parser.add_argument("--channel", default="auto", help="CAN channel (default auto)")
    parser.add_argument("--sample-s", type=float, default=10.0, help="RSS sampling interval [s] (default 10)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    figures = soak(args.minutes, args.channel, args.sample_s)
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_soak.json
        publish("bench_soak", figures)
        return
    print(f"soak {figures['duration_s']:g} s over {figures['transport']}: MCAP {figures['mcap_mb_per_h']:.1f} MB/h")
    for role, r in figures["rss"].items():
        slope = "n/a" if r["slope_mb_per_h"] is None else f"{r['slope_mb_per_h']:+.1f} MB/h"
        print(f"  {role:12s} RSS {r['start_mb']:.1f} / {r['middle_mb']:.1f} / {r['end_mb']:.1f} MB (start/middle/end), {slope}")
    print(f"  orchestrator peak RSS {figures['orchestrator_peak_mb']:.1f} MB (VmHWM, the end-of-run report included)")
    print(f"  per hour: deadline misses {figures['deadline_misses_per_h']:.0f}, unanswered samples "
          f"{figures['unanswered_samples_per_h']:.0f}, lost frames {figures['lost_frames_per_h']:.0f}, harness overruns "
          f"{figures['harness_overruns_per_h']:.1f} (worst plant lateness {figures['worst_lateness_s'] * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
