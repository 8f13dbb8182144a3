"""``flexlink hil run``: a hardware-in-the-loop run over CAN (plant and controller processes), logged to MCAP."""

from __future__ import annotations

import argparse
import json
import sys

from hil.can.transport.bus_spec import check_multi_process
from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_key_argument,
    add_out_argument,
    add_settings_argument,
    bus_spec_from_args,
    check_out_dir,
    key_file_from_args,
    validating,
)
from hil.cli._tuning import scenario_from_cli
from hil.core.errors import EXIT_INTERRUPTED, RunFailed, RunInvalid
from hil.logs.report import build_report, write_report
from hil.rig.live import LiveStatus
from hil.rig.run import default_out_dir, run_hil
from hil.rig.scenario import add_scenario_arguments

HELP = "hardware-in-the-loop over CAN: 'run' starts plant and controller nodes, logs to MCAP, checks the scenario"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink hil``: the ``run`` sub-command."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    run_parser = actions.add_parser("run", help="run one HIL test", description=HELP)
    add_bus_arguments(run_parser)
    add_scenario_arguments(run_parser)
    add_beam_argument(run_parser)
    add_settings_argument(run_parser)
    add_out_argument(run_parser, "run directory (default runs/<time>-<scenario>)")
    add_key_argument(run_parser, "without either the run makes a key of its own (0600 file in a 0700 temp dir, "
                                 "removed afterwards)")
    run_parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    run_parser.add_argument("--progress", action="store_true",
                            help="always show the live status line on stderr (default: on a terminal)")


def run(args: argparse.Namespace) -> int:
    """Run the scenario, write the report beside the MCAP; exit 1 when a criterion failed or a node died,
    3 when the run is invalid (a harness overrun: the plant itself stalled beyond the watchdog horizon).

    Everything is checked first (scenario, reference, bus options, ``--out``); a Ctrl-C still writes
    the summary and the report of what ran, and exits 130.
    """
    with validating():
        scenario = scenario_from_cli(args)
    spec = bus_spec_from_args(args)
    with validating():
        check_multi_process(spec, "hil run")
    out = args.out if args.out is not None else default_out_dir(scenario.name)
    check_out_dir(out)
    key_file = key_file_from_args(args)
    show = args.progress or sys.stderr.isatty()
    result = run_hil(scenario, spec, out, _draw if show else None, key_file)
    if show:
        print(file=sys.stderr)
    summary = result.summary
    report = write_report(build_report(result.mcap), result.mcap.parent)["report"]
    summary["report"] = str(report)
    print(json.dumps(summary) if args.json else _text(summary))
    if result.interrupted:
        print("flexlink hil: interrupted: nodes stopped, log and report of what ran written", file=sys.stderr)
        return EXIT_INTERRUPTED
    if summary["invalid"]:
        raise RunInvalid(summary["failures"][0])
    if not result.passed:
        raise RunFailed("; ".join(summary["failures"]))
    return 0


def _draw(live: LiveStatus) -> None:
    print("\r" + live.line(), end="", file=sys.stderr, flush=True)


def _ms(stats: dict) -> str:
    if stats.get("p50") is None:
        return "n/a"
    return f"p50 {stats['p50'] * 1e3:.3f} / p99 {stats['p99'] * 1e3:.3f} / max {stats['max'] * 1e3:.3f} ms"


def _ms_value(seconds: float | None) -> str:
    return "n/a" if seconds is None else f"{seconds * 1e3:.1f} ms"


def _verdict(s: dict) -> str:
    if s["passed"]:
        return "PASSED (every criterion held)"
    return ("INVALID: " if s["invalid"] else "FAILED: ") + "; ".join(s["failures"])


def _text(s: dict) -> str:
    m = s["metrics"] or {}
    frames = s["frames"]
    lines = [
        f"HIL {s['scenario']}: {s['controller']} controller, {s['timing']} over {s['transport']}, "
        f"{s['duration_s']:g} s simulated",
        f"  tip: settling {m.get('settling_time_s')} s, overshoot {m.get('overshoot_pct', float('nan')):.3g} %, "
        f"rms error {m.get('rms_error_rad', float('nan')):.4g} rad",
        f"  {m.get('horizon', 'verdict: not scored')}",
        f"  lateness {_ms(s['lateness_s'])}, deadline misses {s['deadline_misses']}",
        f"  round trip {_ms(s['roundtrip_s'])}",
        f"  frames sent {frames['sent']}, received {frames['received']}, dropped {frames['dropped']} "
        f"(bad CRC {frames['bad_crc']}, stale {frames['stale']}, foreign {frames['foreign']}); "
        f"foreign frames on the bus (tap) {s.get('foreign_frames', 0)}",
        f"  faults injected {s['faults_injected'] or 'none'}; detected {s['faults_detected']}",
        f"  controller {s['controller_state']} ({s['controller_fault']})",
        f"  harness overruns {s['harness']['overruns']} (worst plant lateness {_ms_value(s['harness']['worst_lateness_s'])}, "
        f"worst controller loop gap {_ms_value(s['harness']['worst_controller_gap_s'])}, "
        f"watchdog trips they caused {s['harness']['watchdog_trips']})",
        "  criteria:",
        *(f"    {'pass' if c['passed'] else 'FAIL'}  {c['name']}: {c['measured']} (limit {c['limit']})"
          for c in s["criteria"]),
        f"  {_verdict(s)}",
        f"  log {s['mcap']}",
        f"  report {s['report']}",
    ]
    return "\n".join(lines)
