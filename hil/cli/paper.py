"""``flexlink paper``: the paper's simulation experiments (Figs. 5-8, longer beams) as a suite."""

from __future__ import annotations

import argparse
import json
import sys

from flexsim.model import FIDELITIES
from hil.cli._args import add_out_argument, check_out_dir
from hil.core.jsonvalue import to_json_value
from hil.studies.paper import build_report, run_paper_suite, tune_learning_rate
from hil.studies.paper_cases import PAPER_CASES
from hil.studies.paper_report import render_markdown, write_figures

HELP = "reproduce the paper's Figs. 5-8 and longer beams: table, figures, docs/paper-reproduction.md"

REPORT_NAME = "paper-reproduction.md"
FIGURE_DIR = "figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink paper``."""
    parser.add_argument("--json", action="store_true", help="print one JSON list, one object per case")
    add_out_argument(parser, f"write DIR/{REPORT_NAME} and DIR/{FIGURE_DIR}/paper_*.png")
    parser.add_argument("--fidelity", choices=FIDELITIES, default="exact", help="plant model fidelity (default exact)")
    parser.add_argument("--controller", choices=("float", "fixed"), default="float", help="ANN twin (default float)")
    parser.add_argument("--tune", action="store_true", help="sweep the learning rate per case and print the best")


def _tune(fidelity: str) -> int:
    for case in PAPER_CASES:
        best, rows = tune_learning_rate(case, fidelity)
        cells = ", ".join(f"{rate:g}: {'conv' if ok else 'no'} {rms:.4f}" for rate, ok, rms in rows)
        print(f"{case.name:14s} best lr {best:g} (table {case.learning_rate:g})  [{cells}]")
    return 0


def _progress(message: str) -> None:
    """One line per part of the suite on stderr (stdout stays the table or the JSON)."""
    print(f"flexlink paper: {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Run the suite; print a table or JSON; with ``--out`` write the report and figures."""
    check_out_dir(args.out)
    if args.tune:
        return _tune(args.fidelity)
    if args.out is not None:
        report = build_report(args.fidelity, args.controller, _progress)
        results = report.results
        args.out.mkdir(parents=True, exist_ok=True)
        write_figures(results, args.out / FIGURE_DIR)
        (args.out / REPORT_NAME).write_text(render_markdown(report, FIGURE_DIR))
    else:
        results = run_paper_suite(args.fidelity, args.controller, progress=_progress)
    if args.json:
        print(json.dumps([to_json_value(r.as_dict()) for r in results]))
    else:
        for r in results:
            m = r.sim.metrics
            print(
                f"{r.case.name:14s} L={r.case.length_m:g} m  Q={r.case.q:g} R={r.case.r:g} S={r.case.s:g}  "
                f"lr={r.case.learning_rate:g}  converged={'yes' if m.converged else 'no'} "
                f"(paper: {'yes' if r.case.paper_converges else 'no'})  overshoot={m.overshoot_pct:.0f}%  "
                f"tail RMS={r.tail_rms_rad:.4f} rad"
            )
        if args.out is not None:
            print(f"wrote {args.out / REPORT_NAME} and {args.out / FIGURE_DIR}/paper_*.png")
    return 0
