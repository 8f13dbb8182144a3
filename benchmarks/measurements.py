"""Render docs/measurements.md from the benchmarks' results (benchmarks/results/*.json).

    python benchmarks/measurements.py [--check]

Each ``--json`` benchmark writes ``benchmarks/results/<name>.json`` through ``_results.publish``: its
result and the command line, the UTC date, the machine and the load average. This page shows, per
benchmark, the command, the date, the machine and the load above a table of its figures: first the
headline figures (``HEADLINES``), then every other scalar of the result. A benchmark that has a
``--json`` output but no results file is listed as not measured in this revision, with the command
that would measure it. ``--check`` renders without writing and exits 1 if the page differs.
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS_DIR = HERE / "results"
PAGE = HERE.parent / "docs" / "measurements.md"

HEADLINES: dict[str, list[tuple]] = {
    "bench_pil": [
        ("isr_cycles_max", "cycles of the image's whole work for one sample, worst (170 MHz, build in `crc`)"),
        ("isr_cycles_p99", "cycles per sample, p99"),
        ("control_isr_cycles_max", "cycles of the one interrupt that steps and sends the TorqueCommand, worst"),
        ("sw_crc_isr_cycles_max", "cycles per sample, worst, software-CRC build"),
        ("isr_instructions_max", "instructions per sample, worst"),
        ("stack_bytes", "stack high-water mark [B] (painted stack)"),
        ("ram_bytes", "RAM [B] (linker map, stack reservation included)"),
        ("flash_bytes", "flash [B] (linker map)"),
        ("host_us_per_isr_p99", "host time per emulated interrupt, p99 [µs] (block hook; load-dependent)"),
        ("emulator.host_us_per_step_native.min", "host µs per learning step, native block hook, min"),
        ("emulator.host_us_per_step_nohook.min", "host µs per learning step, no hook, min"),
        ("emulator.qemu_icount_mips", "QEMU -icount MIPS on the loop image"),
    ],
    "bench_c_step": [
        ("m4_hwcrc_cycles_learning", "Cortex-M4 cycles per learning step, CRC unit behind `flexctl_hal_crc32`"),
        ("m4_hwcrc_cycles_frozen", "Cortex-M4 cycles per frozen step, CRC unit"),
        ("m4_cycles_learning", "Cortex-M4 cycles per learning step, software CRC"),
        ("m4_cycles_frozen", "Cortex-M4 cycles per frozen step, software CRC"),
        ("budget_cycles", "budget: 1 % of 8 ms at 170 MHz [cycles]"),
        ("m0plus_cycles_learning", "Cortex-M0+ cycles per learning step"),
        ("m0plus_cycles_frozen", "Cortex-M0+ cycles per frozen step"),
        ("callgrind_learning", "x86-64 instructions per learning step (callgrind)"),
        ("callgrind_frozen", "x86-64 instructions per frozen step (callgrind)"),
        ("m4_cycles_secoc_verify", "Cortex-M4 cycles, `flexlink_secoc_verify` of one sensor sample (T-table AES)"),
        ("m4_cycles_secoc_verify_reference", "the same, byte-oriented reference AES"),
        ("m4_cycles_secoc_mac_mode_command", "Cortex-M4 cycles, `flexlink_secoc_mac` of one ModeCommand"),
        ("m0plus_cycles_secoc_verify", "Cortex-M0+ cycles, `flexlink_secoc_verify`"),
        ("m4_stack_bytes", "worst stack depth of `flexctl_step`, Cortex-M4 [B]"),
    ],
    "bench_hil": [
        ("transport", "transport"),
        ("realtime_8ms_rogue_0.deadline_misses", "8 ms, no rogue: deadline misses"),
        ("realtime_8ms_rogue_0.lateness_s.p99", "8 ms, no rogue: plant lateness p99 [ms]", 1e3),
        ("realtime_8ms_rogue_0.roundtrip_s.p50", "8 ms, no rogue: sensor → torque round trip p50 [ms]", 1e3),
        ("realtime_8ms_rogue_0.roundtrip_s.p99", "8 ms, no rogue: round trip p99 [ms]", 1e3),
        ("realtime_8ms_rogue_0.bus_load", "8 ms: bus load (fraction of 500 kbit/s)"),
        ("realtime_8ms_rogue_1000.deadline_misses", "8 ms, rogue 1,000 frames/s: deadline misses"),
        ("realtime_8ms_rogue_1000.roundtrip_s.p99", "8 ms, rogue 1,000 frames/s: round trip p99 [ms]", 1e3),
        ("realtime_8ms_rogue_2000.deadline_misses", "8 ms, rogue 2,000 frames/s: deadline misses"),
        ("realtime_8ms_rogue_2000.roundtrip_s.p99", "8 ms, rogue 2,000 frames/s: round trip p99 [ms]", 1e3),
        ("realtime_fast.miss_fraction", "1 kHz: fraction of samples missed"),
        ("realtime_fast.roundtrip_s.p99", "1 kHz: round trip p99 [ms]", 1e3),
        *((f"realtime_8ms_rogue_0.roundtrip_hops_s.{hop}.p99", f"8 ms, no rogue: round trip hop {label} p99 [ms]", 1e3)
          for hop, label in (("plant_to_broker", "plant → broker"), ("broker_to_broker", "broker → controller → broker"),
                             ("controller_step", "controller step"), ("broker_to_plant", "broker → plant"))),
        ("realtime_8ms_rogue_0_c.roundtrip_s.p50", "8 ms, no rogue, the C step: round trip p50 [ms]", 1e3),
        ("realtime_8ms_rogue_0_c.roundtrip_s.p99", "8 ms, no rogue, the C step: round trip p99 [ms]", 1e3),
        ("realtime_8ms_rogue_0_c.roundtrip_hops_s.controller_step.p99", "8 ms, the C step: controller step p99 [ms]", 1e3),
        ("lockstep_run_speedup", "lock-step run alone (plant loop) [× real time]"),
        ("lockstep_cli_speedup", "lock-step `flexlink hil run` from the shell, until it returns [× real time]"),
        ("inprocess_speedup", "the same 60 s in process (`ClosedLoop`, the ceiling) [× real time]"),
        ("lockstep_profile.cpu_s", "lock-step command: CPU of all its processes [s]"),
    ],
    "bench_drive_profiles": [
        *((f"[profile={p}].{key}", f"{p}: {label}") for p in ("flexlink", "odrive", "cia402") for key, label in (
            ("transport", "transport"), ("passed", "run passed"), ("roundtrip_ms.p50", "round trip p50 [ms]"),
            ("roundtrip_ms.p99", "round trip p99 [ms]"), ("deadline_misses", "deadline misses"),
            ("bus_load_rig.500000", "bus load without debug frames, fraction of 500 kbit/s"))),
    ],
    "bench_fuzz": [
        ("frames", "fuzz frames"), ("crashes", "crashes"),
        ("torque_outside_run_applied", "torques taken outside RUN"), ("frames_per_s", "frames per second"),
    ],
    "bench_fuzz_broker": [
        ("frames", "fuzz frames"), ("fuzz_rate_hz", "fuzz rate [frames/s]"),
        ("full_load_rate_hz", "full bus load [frames/s]"), ("crashes", "crashes"),
        ("torque_outside_run_applied", "torques applied outside RUN"),
        ("accounting.plant.reconciles", "plant: every delivered frame counted once"),
        ("accounting.controller.reconciles", "controller: every delivered frame counted once"),
        ("max_sample_lateness_s", "latest real-time sample [ms]", 1e3),
    ],
    "bench_sweep": [
        ("batched_speedup", "batched vs one-run loop [× configurations/s]"),
        ("dask_2_workers_speedup", "Dask 2 workers vs 1 [×]"),
        ("sweep_10k_100s_wall_s", "10,000 × 100 s on 2 workers, measured whole (--full) [s]"),
        ("sweep_10000_x_100s_wall_s", "10,000 × 100 s on 2 workers, scaled [s]"),
        ("batch_state_mb_10000", "batch state at N = 10,000 [MB]"),
    ],
    "bench_goal": [
        ("rows[length_m=0.4].seeds[0].converged", "0.4 m: converged"),
        ("rows[length_m=0.4].worst_settling_s", "0.4 m: settling, worst seed [s]"),
        ("rows[length_m=0.4].settling_bound_s", "0.4 m: settling bound [s]"),
        ("rows[length_m=0.4].worst_overshoot_pct", "0.4 m: overshoot, worst seed [%]"),
        ("rows[length_m=0.4].goal_met", "0.4 m: goal met"),
    ],
    "bench_adaptation": [
        *((f"summary.{c}.diverged", f"{label}: runs diverged (of 18)") for c, label in (
            ("ann_learning_tuned", "ANN learning, tuned start"), ("ann_frozen", "ANN frozen at the tuned weights"),
            ("law", "fixed-point law"), ("lqr", "LQR, true state"), ("observer_lqr", "LQR + Kalman observer"))),
        *((f"summary.ann_learning_tuned_vs_{o}.{v}", f"learning (tuned start) vs {o}: {v}")
          for o in ("ann_frozen", "law", "observer_lqr") for v in ("helps", "hurts", "neutral")),
        ("wall_s", "wall time [s]"),
    ],
    "bench_closed_loop": [
        ("real_time_factor.rk4", "closed loop, float ANN, RK4 [× real time]"),
        ("real_time_factor.zoh", "closed loop, float ANN, exact ZOH [× real time]"),
    ],
    "bench_fixed_step": [
        ("step_us.float learning", "float `step()`, learning [µs]"),
        ("step_us.fixed learning", "fixed `step()`, learning [µs]"),
        ("step_us.float frozen", "float `step()`, frozen [µs]"),
        ("step_us.fixed frozen", "fixed `step()`, frozen [µs]"),
        ("fixed_closed_loop_real_time_factor", "closed loop, fixed ANN, RK4 [× real time]"),
    ],
    "bench_open_loop": [
        ("real_time_factor.rk4", "open loop, RK4 [× real time]"),
        ("real_time_factor.zoh", "open loop, exact ZOH [× real time]"),
    ],
    "bench_metrics": [
        ("run_metrics_100s_ms", "`run_metrics` of a 100-s run [ms]"),
        ("run_metrics_1000s_ms", "`run_metrics` of a 1,000-s run [ms]"),
    ],
}
"""Per benchmark, the figures shown first: (flattened key of the result, label[, factor the value is shown times])."""

NOTES = {
    "bench_drive_profiles": "Each profile is one 10-s real-time HIL run: one reference step, too short for the verdict, so "
                            "*run passed* is no by design; the figures are its frames, bus load and round trip. A controller "
                            "sensor-timeout FAULT after the last sample is the host's end-of-run disable arriving after "
                            "the 50 ms sensor timeout, which happens when the tap trails the bus on a loaded or "
                            "single-CPU host.",
    "bench_hil": "Real-time figures need the CPUs: compare them only at a similar load. Times in seconds. "
                 "The lock-step figures come from one `flexlink hil run --timing lockstep --duration-s 60` started as a "
                 "child process; `lockstep_profile` is its seconds per stage (start-up of the orchestrator and of each "
                 "node, handshake, loop, teardown, report and plots; `stage_profile` in the script says which clock "
                 "marks each) and the CPU seconds of each of its processes, the figure a loaded host distorts least. "
                 "The round trip per hop uses the plant's step log, the broker's receive stamps on `/can/frames` and "
                 "the controller's step time (`roundtrip_hops` in the script); a run whose controller faulted "
                 "(`unanswered_samples` in later results) has round-trip figures of the few samples it answered.",
    "bench_c_step": "Emulated cycles and callgrind instructions are repeatable to the cycle: the load does not change them.",
    "bench_pil": "Cycles, instructions, stack and sizes do not depend on the load; host times do (measured at a load "
                 "average of 11-20 on 2 CPUs: upper bounds).",
    "bench_adaptation": "The full tables and what they say: `docs/learning-value.md` (generated by the same command).",
    "bench_goal": "`--quick`: 200-s runs, one weight seed, no robustness runs; the full table (`--seeds 5`, 1,000-s runs) "
                  "is in `docs/beyond-paper.md`.",
}
"""A sentence shown under a benchmark's heading: how to read its figures."""

NOT_MEASURED = {
    "bench_soak": ("python benchmarks/bench_soak.py --minutes 60 --json",
                   "60 minutes of real time, meaningful only on a quiet host; `pytest -m soak` runs a 10-minute version"),
    "bench_goal": ("python benchmarks/bench_goal.py --seeds 5 --json", "1,000-s runs, 5 seeds, 7 lengths: hours on 2 cores"),
    "bench_fuzz_broker": ("python benchmarks/bench_fuzz.py --broker --frames 100000 --json", "a real-time run at full bus load"),
}
"""Why a benchmark has no results file, and its full-length command (default: ``python benchmarks/<script> --json``)."""

LABEL_KEYS = ("profile", "case", "name", "length_m", "estimator", "encoder_bits", "period_s", "step")
MAX_ROWS = 80
MAX_LIST = 12
SKIP = re.compile(r"profile_|\.runs\[|worker_blas|^rows\[name=|^verdicts\[name=")


def published_names() -> dict[str, Path]:
    """Every results name a benchmark script publishes (``publish("name", …)``) → its script."""
    names = {}
    for script in sorted(HERE.glob("bench_*.py")):
        for match in re.finditer(r"publish\(\s*\"([a-z0-9_]+)\"", script.read_text()):
            names[match.group(1)] = script
    return names


def _label(item: dict, index: int) -> str:
    parts = [f"{k}={item[k]}" for k in LABEL_KEYS if k in item and not isinstance(item[k], (dict, list))]
    return "[" + (", ".join(parts) or str(index)) + "]"


def flatten(value, prefix: str = "") -> list[tuple[str, object]]:
    """(dotted key, scalar) pairs of a JSON value; lists of objects keyed by their label fields."""
    if isinstance(value, dict):
        rows = []
        for key, item in value.items():
            rows += flatten(item, f"{prefix}.{key}" if prefix else str(key))
        return rows
    if isinstance(value, list):
        if all(not isinstance(v, (dict, list)) for v in value):
            if len(value) > MAX_LIST:
                return [(prefix, f"({len(value):,} values)")]
            return [(prefix, ", ".join(_scalar(v) for v in value))]
        rows = []
        for i, item in enumerate(value):
            if isinstance(item, dict):
                label = _label(item, i)
                item = {k: v for k, v in item.items() if k not in LABEL_KEYS or isinstance(v, (dict, list))}
            else:
                label = f"[{i}]"
            rows += flatten(item, f"{prefix}{label}" if prefix else label)
        return rows
    return [(prefix, value)]


def _scalar(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if value == int(value) and abs(value) < 1e15:
            return f"{int(value):,}"
        return f"{value:,.1f}" if abs(value) >= 100 else f"{value:.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def _description(script: Path) -> str:
    doc = ast.get_docstring(ast.parse(script.read_text())) or ""
    return doc.splitlines()[0].rstrip(".") + "." if doc else ""


def _machine(meta: dict) -> str:
    m = meta.get("machine", {})
    return f"{m.get('cpu_model') or 'unknown CPU'}, {m.get('cpu_count')} CPUs, {m.get('platform')}"


def section(name: str, script: Path, record: dict) -> list[str]:
    meta, result = record["meta"], record["result"]
    load = meta.get("load_average_1_5_15") or []
    lines = [f"## {name}", "", _description(script) + (f" {NOTES[name]}" if name in NOTES else ""), "",
             "| command | date (UTC) | machine | load average 1 / 5 / 15 min at the end |", "|---|---|---|---|",
             f"| `{meta['command']}` | {meta.get('started_utc') or '?'} → {meta.get('finished_utc') or '?'} | "
             f"{_machine(meta)} | {' / '.join(f'{x:.2f}' for x in load)} |", ""]
    rows: list[tuple[str, str]] = []
    shown = set()
    flat = dict(flatten(result))
    for key, label, *factor in HEADLINES.get(name, []):
        value = flat.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and factor:
            value = value * factor[0]
        if value is not None:
            rows.append((f"**{label}**", f"**{_scalar(value)}**"))
            shown.add(key)
    rest = [(k, v) for k, v in flat.items() if k not in shown and not SKIP.search(k)]
    for key, value in rest[:MAX_ROWS]:
        rows.append((f"`{key}`", _scalar(value)))
    lines += ["| figure | value |", "|---|---|", *(f"| {label} | {value} |" for label, value in rows)]
    if len(rest) > MAX_ROWS:
        lines.append(f"| … | {len(rest) - MAX_ROWS} more values in `benchmarks/results/{name}.json` |")
    return lines + [""]


def render(results_dir: Path = RESULTS_DIR) -> str:
    names = published_names()
    records = {path.stem: json.loads(path.read_text()) for path in sorted(results_dir.glob("*.json"))}
    lines = ["# Measurements", "",
             "Generated by `python benchmarks/measurements.py` from `benchmarks/results/*.json`; do not edit by hand",
             "(`tests/benchmarks/test_measurements.py` checks that the page is what the results give). Each",
             "`--json` benchmark writes its result there with the command line, the date, the machine and the",
             "load average; rerun a command below and then the generator to refresh a section. Figures depend",
             "on the machine and its load, real-time ones most: compare figures of one machine and load.", "",
             "| benchmark | command | finished (UTC) | machine | load 1 / 5 / 15 min at the end |", "|---|---|---|---|---|"]
    for name, record in records.items():
        meta = record["meta"]
        load = " / ".join(f"{x:.2f}" for x in meta.get("load_average_1_5_15") or [])
        machine = meta.get("machine", {})
        lines.append(f"| [{name}](#{name}) | `{meta['command']}` | {meta.get('finished_utc')} | "
                     f"{machine.get('cpu_model') or '?'}, {machine.get('cpu_count')} CPUs | {load} |")
    missing = [n for n in names if n not in records]
    for name in missing:
        command = NOT_MEASURED.get(name, (f"python benchmarks/{names[name].name} --json", ""))[0]
        lines.append(f"| {name} | `{command}` | not measured in this revision | | |")
    lines.append("")
    for name, record in records.items():
        lines += section(name, names.get(name, HERE / f"{name}.py"), record)
    if missing:
        lines += ["## Not measured in this revision", ""]
        for name in missing:
            command, why = NOT_MEASURED.get(name, (f"python benchmarks/{names[name].name} --json", ""))
            lines += [f"- **{name}** ({_description(names[name]).rstrip('.')}): `{command}`" + (f" — {why}" if why else "")]
        lines.append("")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/measurements.md is not what the results give")
    args = parser.parse_args()
    page = render()
    if args.check:
        same = PAGE.exists() and PAGE.read_text() == page
        print("docs/measurements.md is up to date" if same else "docs/measurements.md differs: run "
              "python benchmarks/measurements.py", file=sys.stderr)
        return 0 if same else 1
    PAGE.write_text(page)
    print(f"wrote {PAGE.relative_to(HERE.parent)} from {len(list(RESULTS_DIR.glob('*.json')))} results", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
