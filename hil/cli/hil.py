"""``flexlink hil run``: a hardware-in-the-loop run over CAN (plant and controller processes), logged to MCAP;
``flexlink hil suite``: scenario files and folders as a test suite, with JUnit XML and an HTML report
(``hil.rig.suite``, ``docs/suite.md``)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from contextlib import ExitStack, closing
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from hil.can.transport.bus_spec import check_multi_process
from hil.cli._args import (
    add_beam_argument,
    add_bus_arguments,
    add_fixed_step_argument,
    add_key_argument,
    add_out_argument,
    add_settings_argument,
    bus_spec_from_args,
    check_out_dir,
    check_out_file,
    key_file_from_args,
    validating,
)
from hil.cli._tuning import scenario_from_cli
from hil.core.display import absent, figure, seconds
from hil.core.errors import EXIT_INTERRUPTED, RunFailed, RunInvalid
from hil.logs.digest import RunDigest
from hil.logs.report import FigureWorker, ReportFigures, build_report, write_report
from hil.rig.live import LiveStatus
from hil.rig.live_server import DEFAULT_LIVE_ADDRESS, LiveServer, parse_live_address
from hil.rig.rigs import AUTO, rig_channels
from hil.rig.run import default_out_dir, run_hil
from hil.rig.scenario import TIMING_MODES, add_scenario_arguments

if TYPE_CHECKING:
    from hil.rig.suite import CaseResult, SuiteResult

HELP = ("hardware-in-the-loop over CAN: 'run' starts plant and controller nodes, logs to MCAP, checks the scenario; "
        "'suite' runs scenario files as test cases (JUnit XML, HTML report)")
SUITE_HELP = ("run scenario files and folders as a test suite, one case per scenario (and per [suite] "
              "combination), each on a bus of its own; JUnit XML and a self-contained HTML report")
SUITE_EPILOG = ("exit status: 0 every case passed, 1 a case failed or raised, 3 a case was invalid (harness "
                "overrun) and none failed, 2 bad arguments or scenarios (checked before anything runs)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink hil``: the ``run`` and ``suite`` sub-commands."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    run_parser = actions.add_parser("run", help="run one HIL test", description=HELP)
    add_bus_arguments(run_parser)
    add_scenario_arguments(run_parser)
    add_beam_argument(run_parser)
    add_settings_argument(run_parser)
    add_out_argument(run_parser, "run directory (default runs/<time>-<scenario>)")
    add_key_argument(run_parser, "without either the run makes a key of its own (0600 file in a 0700 temp dir, "
                                 "removed afterwards)")
    add_fixed_step_argument(run_parser)
    run_parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    run_parser.add_argument("--progress", action="store_true",
                            help="always show the live status line on stderr (default: on a terminal)")
    run_parser.add_argument("--live", nargs="?", const=DEFAULT_LIVE_ADDRESS, metavar="HOST:PORT",
                            help="serve the run live to Foxglove over its WebSocket protocol, same topics as the "
                                 f"MCAP (default {DEFAULT_LIVE_ADDRESS}; port 0: any free port)")
    run_parser.set_defaults(exit_at_once=True)  # every file closed and every child ended (hil.cli._exit_at_once)
    add_suite_arguments(actions.add_parser("suite", help=SUITE_HELP, description=SUITE_HELP, epilog=SUITE_EPILOG))


def add_suite_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink hil suite``."""
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                        help="scenario file (TOML/JSON) or folder (every *.toml in it, sorted)")
    parser.add_argument("--junit", type=Path, metavar="FILE", help="write JUnit XML here")
    parser.add_argument("--html", type=Path, metavar="FILE", help="write the HTML report here (one file)")
    parser.add_argument("--parallel", type=int, default=1, metavar="N",
                        help="cases at once, each on its own bus (default 1; real time: 1 unless --allow-shared-cpu)")
    parser.add_argument("--timing", choices=TIMING_MODES, default="lockstep",
                        help="timing of every case (default lockstep, the CI case)")
    parser.add_argument("-k", dest="keyword", metavar="EXPR", help="only the cases whose name contains EXPR "
                        "(case-insensitive)")
    parser.add_argument("--duration-s", type=float, metavar="S", help="simulated duration [s] of every case (default: each "
                        "scenario's own)")
    add_out_argument(parser, "suite directory, one run directory per case (default runs/<time>-suite)")
    parser.add_argument("--channels", default=AUTO, metavar="auto|uds|CH[,CH...]",
                        help="the rigs' buses: auto (vcan0..vcanN-1 when all open, else a UDS broker per case), "
                             "uds, or one channel per rig, e.g. vcan0,vcan1 (default auto)")
    parser.add_argument("--allow-shared-cpu", action="store_true",
                        help="let real-time cases run in parallel (their timing then measures each other's load)")
    add_key_argument(parser, "without either each case makes a key of its own")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object at the end")
    parser.set_defaults(_run=suite, error_prefix="hil suite")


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
    with validating():
        live_address = None if args.live is None else parse_live_address(args.live)
    show = args.progress or sys.stderr.isatty()
    with ExitStack() as stack:
        # lock-step: matplotlib imported beside the run, not after it; real time: after it (on 2 cores the import
        # beside the nodes made the plant late: 2-9 deadline misses in a 40-s run)
        figures = stack.enter_context(FigureWorker()) if scenario.timing == "lockstep" else None
        live = None if live_address is None else stack.enter_context(closing(LiveServer(*live_address)))
        if live is not None:
            print(f"flexlink hil: live view on {live.url} (Foxglove: Open connection, Foxglove WebSocket)",
                  file=sys.stderr)

        def draw_figures(so_far: RunDigest) -> None:  # while the nodes stop and the summary is made
            if len(so_far.truth["time_s"]) and so_far.timing is not None:
                figures.draw(ReportFigures.of(build_report(so_far.path, so_far), so_far.path.parent))

        result = run_hil(scenario, spec, out, _draw if show else None, key_file, live,
                         draw_figures if figures is not None else None, args.fixed_step)
        if show:
            print(file=sys.stderr)
        summary = result.summary
        report = write_report(build_report(result.mcap, result.digest), result.mcap.parent, figures)["report"]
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


def suite(args: argparse.Namespace) -> int:
    """Run the suite (``hil.rig.suite``); every argument and every case is checked before anything runs."""
    # imported here: ``hil run`` does without them
    from hil.rig.html_report import write_html  # noqa: PLC0415
    from hil.rig.junit import write_junit  # noqa: PLC0415
    from hil.rig.suite import check_parallel, collect, run_suite  # noqa: PLC0415

    with validating():
        check_parallel(args.parallel, args.timing, args.allow_shared_cpu)
        cases = collect(args.paths, args.keyword, timing=args.timing, duration_s=args.duration_s)
    out = args.out if args.out is not None else Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-suite"
    check_out_dir(out)
    check_out_file(args.junit, "--junit")
    check_out_file(args.html, "--html")
    key_file = key_file_from_args(args)
    with tempfile.TemporaryDirectory(prefix="flexlink-rigs-") as sockets:
        with validating():
            channels = rig_channels(args.channels, min(args.parallel, len(cases)), Path(sockets))
        result = run_suite(cases, out, channels, args.timing, key_file, None if args.json else _print_case)
    written = {"junit": args.junit and write_junit(result, args.junit),
               "html": args.html and write_html(result, args.html)}
    print(json.dumps(_suite_json(result, written)) if args.json else _suite_text(result, written))
    return result.exit_code


def _print_case(result: CaseResult) -> None:
    status = {"passed": "PASS", "failed": "FAIL", "invalid": "INVALID", "error": "ERROR"}[result.status]
    problems = [f"{result.error[0]}: {result.error[1]}"] if result.error is not None else list(result.failures)
    where = f" ({result.time_s:.1f} s, {result.channel})"
    print(f"{status:7} {result.case.name}{where}" + (": " + "; ".join(problems) if problems else ""), flush=True)


def _suite_text(result: SuiteResult, written: dict[str, Path | None]) -> str:
    counts = ", ".join(f"{result.count(status)} {status}" for status in ("passed", "failed", "invalid", "error"))
    lines = [f"suite: {len(result.cases)} cases, {counts} in {result.time_s:.1f} s "
             f"({result.timing}, parallel {result.parallel})"]
    return "\n".join(lines + [f"  {role} {path}" for role, path in written.items() if path])


def _suite_json(result: SuiteResult, written: dict[str, Path | None]) -> dict:
    cases = [{"name": c.case.name, "scenario": str(c.case.source), "status": c.status, "time_s": c.time_s,
              "channel": c.channel, "failures": list(c.failures), "error": c.error and list(c.error[:2]),
              "mcap": str(c.mcap), "criteria": c.criteria} for c in result.cases]
    return {"cases": cases, "time_s": result.time_s, "timing": result.timing, "parallel": result.parallel,
            "exit_code": result.exit_code, **{role: path and str(path) for role, path in written.items()}}


def _draw(live: LiveStatus) -> None:
    print("\r" + live.line(), end="", file=sys.stderr, flush=True)


def _ms(stats: dict, reason: str | None) -> str:
    """Percentiles [s] as ``p50 … / p99 … / max … ms``; ``absent(reason)`` without samples."""
    if stats.get("p50") is None:
        return absent(reason)
    return f"p50 {stats['p50'] * 1e3:.3f} / p99 {stats['p99'] * 1e3:.3f} / max {stats['max'] * 1e3:.3f} ms"


def _ms_value(value_s: float | None) -> str:
    """A time [s] in ms to 0.1 ms; None as ``— (not reported)``."""
    return figure(None if value_s is None else value_s * 1e3, ".1f", "ms", "not reported")


def _verdict(s: dict) -> str:
    if s["passed"]:
        return "PASSED (every criterion held)"
    return ("INVALID: " if s["invalid"] else "FAILED: ") + "; ".join(s["failures"])


def _measured(value: object) -> str:
    """A criterion's measured value as printed; None (nothing measured) as ``—``."""
    return absent(None) if value is None else str(value)


def _tip(s: dict) -> str:
    """The tip line: the reported step's settling and overshoot, the run's RMS error (or why there are none)."""
    m = s["metrics"]
    if m is None:
        return f"tip: {absent('not scored: ' + s['metrics_reason'])}"
    settling_why, overshoot_why = m.get("settling_time_s_reason"), m.get("overshoot_pct_reason")
    if settling_why is not None and settling_why == overshoot_why:  # the step was not scored: one reason for both
        return f"tip: settling {absent(None)}, overshoot {absent(settling_why)}, rms error {m['rms_error_rad']:.4g} rad"
    return (f"tip: settling {seconds(m['settling_time_s'], s['period_s'], settling_why)}, "
            f"overshoot {figure(m['overshoot_pct'], '.3g', '%', overshoot_why)}, rms error {m['rms_error_rad']:.4g} rad")


def _pil_line(b: dict) -> str:
    """The firmware image's budgets (``hil.nodes.pil_node.PilBudgets``) in one line."""
    def n(key: str) -> str:
        return absent("no sample") if b.get(key) is None else f"{b[key]:,.0f}"
    return (f"  image (pil, {b['clock_hz'] / 1e6:g} MHz): per sample {n('isr_cycles_max')} cycles max, "
            f"{n('isr_cycles_p99')} p99, {n('isr_instructions_max')} instructions max; stack {n('stack_bytes')} B, "
            f"RAM {n('ram_bytes')} B, flash {n('flash_bytes')} B; host {n('host_us_per_isr_p99')} us per interrupt p99")


def _step(step: str | None) -> str:
    """Which step ran the controller, as the summary's first line names it."""
    return {"c": " (compiled C step)", "python": " (Python step)", "pil": " (firmware image)"}.get(step or "", "")


def _text(s: dict) -> str:
    m = s["metrics"] or {}
    frames = s["frames"]
    no_deadlines = s.get("deadline_misses_reason")
    lines = [
        f"HIL {s['scenario']}: {s['controller']} controller{_step(s.get('controller_step'))}, {s['timing']} over "
        f"{s['transport']}, "
        f"{s['duration_s']:g} s simulated",
        f"  {_tip(s)}",
        f"  {m.get('horizon', 'verdict: not scored')}",
        f"  lateness {_ms(s['lateness_s'], no_deadlines)}, "
        f"deadline misses {figure(s['deadline_misses'], 'd', reason=no_deadlines)}",
        f"  round trip {_ms(s['roundtrip_s'], 'no sample answered')}",
        f"  frames sent {frames['sent']}, received {frames['received']}, dropped {frames['dropped']} "
        f"(bad CRC {frames['bad_crc']}, stale {frames['stale']}, foreign {frames['foreign']}); "
        f"foreign frames on the bus (tap) {s.get('foreign_frames', 0)}",
        f"  faults injected {s['faults_injected'] or 'none'}; detected {s['faults_detected']}",
        f"  controller {s['controller_state']} ({s['controller_fault']})",
        f"  harness overruns {s['harness']['overruns']} (worst plant lateness {_ms_value(s['harness']['worst_lateness_s'])}, "
        f"worst controller loop gap {_ms_value(s['harness']['worst_controller_gap_s'])}, "
        f"watchdog trips they caused {s['harness']['watchdog_trips']})",
        *([_pil_line(s["pil"])] if "pil" in s else []),
        "  criteria:",
        *(f"    {'pass' if c['passed'] else 'FAIL'}  {c['name']}: {_measured(c['measured'])} (limit {c['limit']})"
          for c in s["criteria"]),
        f"  {_verdict(s)}",
        f"  log {s['mcap']}",
        f"  report {s['report']}",
    ]
    return "\n".join(lines)
