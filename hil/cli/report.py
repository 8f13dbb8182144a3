"""``flexlink report``: a Markdown + PNG report of one run, built from its MCAP file alone (see hil.logs.report)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil.cli._args import add_out_argument, check_in_file, check_out_dir
from hil.core.display import figure, seconds
from hil.core.errors import ConfigError
from hil.core.plant import PlantConfig

HELP = "report of a HIL, deploy or sim run from its MCAP alone: verdict, metrics, plots, timing, frames, config"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink report``."""
    parser.add_argument("mcap", type=Path, metavar="RUN.mcap", help="run log (finalised or truncated)")
    add_out_argument(parser, "where to write the report (default: next to the MCAP)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Build the report, write ``<stem>.report.md`` and PNGs, print a summary or the JSON."""
    from hil.logs.report import build_report, write_report  # matplotlib only when reporting

    check_in_file(args.mcap, "RUN.mcap")
    check_out_dir(args.out)
    try:
        report = build_report(args.mcap)
    except ValueError as error:
        raise ConfigError(str(error)) from error
    files = write_report(report, args.out if args.out is not None else args.mcap.parent)
    if args.json:
        print(json.dumps(report.as_dict() | {"files": {role: str(path) for role, path in files.items()}}))
        return 0
    print(_text(report.as_dict()))
    for path in files.values():
        print(f"wrote {path}")
    return 0


def _text(data: dict) -> str:
    metrics = data["metrics"]
    state = "complete" if data["complete"] else "TRUNCATED"
    lines = [f"{data['mcap']}: {data['kind']} run, {state}, {data['samples']} samples ({data['trajectory_source']})"]
    if data.get("verdict") is not None:
        failed = [c["name"] for c in data["verdict"]["criteria"] if not c["passed"]]
        lines.append(f"  run: {'PASSED' if not failed else 'FAILED: ' + '; '.join(failed)}")
    if metrics is None:
        lines.append(f"  not scored: {data['metrics_note']}")
    else:
        settling = seconds(metrics["settling_time_s"], _period_s(data["run_config"]), metrics.get("settling_time_s_reason"))
        overshoot = figure(metrics["overshoot_pct"], ".3g", "%", metrics.get("overshoot_pct_reason"))
        lines.append(f"  settling {settling}, overshoot {overshoot}, rms error {metrics['rms_error_rad']:.4g} rad")
        lines.append(f"  {metrics['horizon']}")
    return "\n".join(lines)


def _period_s(run_config: dict) -> float:
    """The run's sample period [s] from its recorded configuration (HIL ``plant_config``, sim ``sim_settings``)."""
    plant = run_config.get("plant_config") or (run_config.get("sim_settings") or {}).get("plant") or {}  # deploy: its model
    return plant.get("period_s", PlantConfig.period_s)
