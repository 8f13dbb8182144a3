"""``flexlink hil run``: a hardware-in-the-loop run over CAN (plant and controller processes), logged to MCAP."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import can

from hil.cli._bus_args import add_bus_arguments, bus_spec_from_args
from hil.cli.errors import CliError
from hil.logs.report import build_report, write_report
from hil.rig.run import run_hil
from hil.rig.scenario import add_scenario_arguments, scenario_from_args

HELP = "hardware-in-the-loop over CAN: 'run' starts plant and controller nodes, logs to MCAP, checks the scenario"
EXIT_FAILED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink hil``: the ``run`` sub-command."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    run_parser = actions.add_parser("run", help="run one HIL test", description=HELP)
    add_bus_arguments(run_parser)
    add_scenario_arguments(run_parser)
    run_parser.add_argument("--out", type=Path, metavar="DIR", help="run directory (default runs/<time>-<scenario>)")
    run_parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Run the scenario, write the report beside the MCAP; exit 1 when a criterion failed or a node died."""
    scenario = scenario_from_args(args)
    try:
        result = run_hil(scenario, bus_spec_from_args(args), args.out)
    except can.CanError as err:  # the bus did not open: one line, exit 2
        raise CliError(str(err)) from err
    summary = result.summary
    report = write_report(build_report(result.mcap), result.mcap.parent)["report"]
    summary["report"] = str(report)
    print(json.dumps(summary) if args.json else _text(summary))
    return 0 if result.passed else EXIT_FAILED


def _ms(stats: dict) -> str:
    if stats.get("p50") is None:
        return "n/a"
    return f"p50 {stats['p50'] * 1e3:.3f} / p99 {stats['p99'] * 1e3:.3f} / max {stats['max'] * 1e3:.3f} ms"


def _text(s: dict) -> str:
    m = s["metrics"] or {}
    frames = s["frames"]
    lines = [
        f"HIL {s['scenario']}: {s['controller']} controller, {s['timing']} over {s['transport']}, "
        f"{s['duration_s']:g} s simulated",
        f"  tip: settling {m.get('settling_time_s')} s, overshoot {m.get('overshoot_pct', float('nan')):.3g} %, "
        f"rms error {m.get('rms_error_rad', float('nan')):.4g} rad, converged {m.get('converged')}",
        f"  lateness {_ms(s['lateness_s'])}, deadline misses {s['deadline_misses']}",
        f"  round trip {_ms(s['roundtrip_s'])}",
        f"  frames sent {frames['sent']}, received {frames['received']}, dropped {frames['dropped']} "
        f"(bad CRC {frames['bad_crc']}, stale {frames['stale']}, foreign {frames['foreign']})",
        f"  faults injected {s['faults_injected'] or 'none'}; detected {s['faults_detected']}",
        f"  controller {s['controller_state']} ({s['controller_fault']})",
        f"  {'PASSED' if s['passed'] else 'FAILED: ' + '; '.join(s['failures'])}",
        f"  log {s['mcap']}",
        f"  report {s['report']}",
    ]
    return "\n".join(lines)
