"""What a live viewer costs a real-time HIL run: deadline misses and round trip with no viewer, with a
viewer that reads everything, and with one that subscribes and then stops reading.

    python benchmarks/bench_live.py [--duration-s 20] [--repeats 1] [--json]

Each case is a real-time ``run_hil`` of the default scenario over a UDS broker of its own, served
live (``--live``'s ``LiveServer`` on a free port) except in the ``none`` case; the viewer is
``tests/rig/foxglove_client.py`` (the protocol spec's client the tests use). The cases alternate
within each repeat, so a change in the host's load hits all three alike. Per case: deadline misses
(plant node), round trip p50/p99/max [s] (plant's send to the torque answer), messages published
and received, and whether the run passed its own criteria.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "rig")]

from foxglove_client import FoxgloveClient  # noqa: E402

from hil.rig.live_server import LiveServer  # noqa: E402
from hil.rig.run import run_hil  # noqa: E402
from hil.rig.scenario import scenario_from_dict, with_overrides  # noqa: E402

VIEWERS = ("none", "reading", "stalled")


def run_case(viewer: str, duration_s: float, out: Path) -> dict:
    """One real-time run with ``viewer`` attached (``none``: no live server at all)."""
    scenario = scenario_from_dict(with_overrides({"name": f"live_{viewer}", "controller": "fixed", "timing": "realtime",
                                                  "duration_s": duration_s, "pass": {"require_converged": False}}))
    server = None if viewer == "none" else LiveServer("127.0.0.1", 0)
    client = None if server is None else FoxgloveClient(server.url, read=viewer == "reading")
    try:
        if client is not None:
            client.start()
            client.subscribed.wait(5.0)
        result = run_hil(scenario, f"uds:{out / 'bus.sock'}", out / "run", live=server)
    finally:
        if client is not None:
            client.stop.set()
            client.join(5.0)
        if server is not None:
            server.close()
    summary = result.summary
    return {"viewer": viewer, "passed": result.passed, "invalid": summary["invalid"],
            "deadline_misses": summary["deadline_misses"], "roundtrip_s": summary["roundtrip_s"],
            "published": None if server is None else server.published,
            "received": None if client is None else sum(len(m) for m in client.messages.values()),
            "load_average_1min": round(os.getloadavg()[0], 2)}


def measure(duration_s: float, repeats: int) -> dict:
    """Every viewer case ``repeats`` times, alternating; the runs and their figures per viewer."""
    runs: dict[str, list[dict]] = {viewer: [] for viewer in VIEWERS}
    with tempfile.TemporaryDirectory(prefix="bench-live-") as folder:
        for repeat in range(repeats):
            for viewer in VIEWERS:
                out = Path(folder) / f"{viewer}{repeat}"
                out.mkdir()
                runs[viewer].append(run_case(viewer, duration_s, out))
    return {"duration_s": duration_s, "repeats": repeats, "cases": runs}


def _text(result: dict) -> str:
    lines = [f"real-time runs of {result['duration_s']} s, {result['repeats']} per viewer"]
    for viewer, runs in result["cases"].items():
        for run in runs:
            rt = run["roundtrip_s"] or {}
            lines.append(f"  {viewer:8s} passed={run['passed']} misses={run['deadline_misses']} round trip "
                         f"p50/p99/max [ms] {rt.get('p50', float('nan')) * 1e3:.2f}/"
                         f"{rt.get('p99', float('nan')) * 1e3:.2f}/{rt.get('max', float('nan')) * 1e3:.2f} "
                         f"published={run['published']} received={run['received']} load={run['load_average_1min']}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    started = time.monotonic()
    result = measure(args.duration_s, args.repeats) | {"wall_s": None}
    result["wall_s"] = round(time.monotonic() - started, 1)
    if args.json:
        from _results import publish

        publish("bench_live", result)
    else:
        print(_text(result))


if __name__ == "__main__":
    main()
