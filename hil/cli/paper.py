"""``flexlink paper``: the paper's simulation experiments (Figs. 5-8, longer beams) as a suite."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flexsim.model import FIDELITIES
from hil.cli._args import check_out_dir
from hil.core.errors import ConfigError
from hil.core.jsonvalue import to_json_value
from hil.core.progress import ProgressBar
from hil.studies.paper import CaseResult, build_report, run_case, run_paper_suite, tune_learning_rate
from hil.studies.paper_cases import PAPER_CASES, SENSINGS, case_by_name
from hil.studies.paper_report import render_markdown, write_figures

HELP = "reproduce the paper's Figs. 5-8 and longer beams: table, figures, docs/paper-reproduction.md"

REPORT_NAME = "paper-reproduction.md"
FIGURE_DIR = "figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink paper``."""
    parser.add_argument("--json", action="store_true", help="print one JSON list, one object per case")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help=f"write DIR/{REPORT_NAME} and DIR/{FIGURE_DIR}/paper_*.png"
    )
    parser.add_argument("--fidelity", choices=FIDELITIES, default="exact", help="plant model fidelity (default exact)")
    parser.add_argument("--controller", choices=("float", "fixed"), default="float", help="ANN twin (default float)")
    parser.add_argument("--sensing", choices=(*SENSINGS, "both"), default="both",
                        help="paper: the paper's ideal measurements (unquantised encoder, noise-free gauge); realistic: "
                        "the 14-bit encoder through the Tustin estimator; both (default): each case both ways")
    parser.add_argument("--case", metavar="NAME", help=f"run one case only ({', '.join(c.name for c in PAPER_CASES)})")
    parser.add_argument("--duration-s", type=float, metavar="S",
                        help="learning run length [s] of each case (default: the case's, 100 s)")
    parser.add_argument("--long-horizon-s", type=float, metavar="S",
                        help="with --out: also rerun every case for S seconds (e.g. 1000) and report that verdict")
    parser.add_argument("--progress", action="store_true", help="always show the progress bars (default: on a TTY)")
    parser.add_argument("--tune", action="store_true", help="sweep the learning rate per case and print the best")


def _tune(fidelity: str, sensings: tuple[str, ...]) -> int:
    for sensing in sensings:
        for case in PAPER_CASES:
            best, rows = tune_learning_rate(case, fidelity, sensing=sensing)
            cells = ", ".join(f"{rate:g}: {'conv' if ok else 'no'} {rms:.4f}" for rate, ok, rms in rows)
            print(f"{case.name:14s} {sensing + ' sensing':18s} best lr {best:g} (table "
                  f"{case.learning_rate_for(sensing):g})  [{cells}]")
    return 0


def _check(args: argparse.Namespace) -> None:
    """Reject option combinations that cannot work, before anything runs."""
    check_out_dir(args.out)
    if args.case is not None:
        try:
            case_by_name(args.case)
        except ValueError as error:
            raise ConfigError(str(error)) from None
        if args.out is not None:
            raise ConfigError("--out regenerates the whole report; it cannot be combined with --case")
    if args.long_horizon_s is not None and args.out is None:
        raise ConfigError("--long-horizon-s adds a column to the report: give --out DIR (or use --case/--duration-s)")
    if args.out is not None and args.sensing != "both":
        raise ConfigError(f"--sensing {args.sensing} is not allowed with --out; the report shows both sensings "
                          "(allowed: --sensing both)")
    if args.controller == "fixed" and args.sensing != "realistic":
        raise ConfigError(f"--sensing {args.sensing} is not allowed with --controller fixed; the paper's sensing is "
                          "the paper's float ANN (allowed with fixed: --sensing realistic)")
    if args.out is not None and args.duration_s is not None:
        raise ConfigError("--out runs every case for its own 100 s; use --long-horizon-s for a longer rerun")


def _row(r: CaseResult) -> str:
    m = r.sim.metrics
    return (f"{r.case.name:14s} {r.sensing + ' sensing':18s} L={r.case.length_m:g} m  Q={r.case.q:g} R={r.case.r:g} S={r.case.s:g}  "
            f"lr={r.sim.controller_config.learning_rate:g}  {r.sim.settings.reference}, {r.sim.settings.duration_s:g} s  "
            f"{m.verdict} (paper: {'converges' if r.case.paper_converges else 'fails'})  "
            f"overshoot={m.overshoot_pct:.0f}%  tail RMS={r.tail_rms_rad:.4f} rad\n"
            f"{'':14s} {m.horizon}; last step: {m.steps[-1].reason}")


def run(args: argparse.Namespace) -> int:
    """Run the suite (or one case); print a table or JSON; with ``--out`` write the report and figures."""
    _check(args)
    sensings = SENSINGS if args.sensing == "both" else (args.sensing,)
    if args.tune:
        return _tune(args.fidelity, sensings)

    def progress(label: str) -> ProgressBar:
        return ProgressBar(label, force=args.progress, delay_s=0.0)

    if args.case is not None:
        results = [run_case(case_by_name(args.case), args.fidelity, args.controller, duration_s=args.duration_s,
                            on_step=progress(f"{args.case} ({sensing} sensing)"), sensing=sensing)
                   for sensing in sensings]
    elif args.out is not None:
        report = build_report(args.fidelity, args.controller, args.long_horizon_s, progress)
        results = report.paper_sensing + report.results
        args.out.mkdir(parents=True, exist_ok=True)
        write_figures(results + report.long_horizon, args.out / FIGURE_DIR)
        (args.out / REPORT_NAME).write_text(render_markdown(report, FIGURE_DIR))
    else:
        results = [r for sensing in sensings for r in run_paper_suite(args.fidelity, args.controller,
                                                                      duration_s=args.duration_s, progress=progress,
                                                                      sensing=sensing)]
    if args.json:
        print(json.dumps([to_json_value(r.as_dict()) for r in results]))
    else:
        for r in results:
            print(_row(r))
        if args.out is not None:
            print(f"wrote {args.out / REPORT_NAME} and {args.out / FIGURE_DIR}/paper_*.png")
    return 0
