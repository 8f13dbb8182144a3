"""``flexlink accuracy``: fixed point vs float — tables, open loop, closed loop, word-length sweep.

The plant, gain and run options are those of ``flexlink sim`` (its ``add_arguments``, without
``--controller``, ``--out`` and ``--progress``, which mean something else here or nothing).

``--capture RUN.mcap`` compares instead the two controllers on a run's recorded sensor stream (a HIL
or deploy MCAP: ``hil.logs.sensor_stream``, ``hil.studies.accuracy_capture``); it takes only ``--out``
and ``--json`` besides.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from firmware_model.config import FixedFormats
from flexsim.params import BeamParams
from hil.cli import sim
from hil.cli._args import add_out_argument, check_in_file, check_out_dir, validating
from hil.core.display import absent
from hil.core.errors import ConfigError
from hil.studies.accuracy import accuracy_report, check_sweep_duration
from hil.studies.accuracy_capture import capture_comparison
from hil.studies.accuracy_sweep import SWEEP_FIELDS, formats_with

HELP = "fixed-point vs float accuracy report: table errors, per-step torque, closed-loop tip, word-length sweep"

NOT_FROM_SIM = ("--controller", "--out", "--progress", "--untuned", "--gauges")
"""``flexlink sim`` options this verb does not take (both twins always run; its own ``--out``; the
``ControllerConfig`` defaults or a ``--settings`` file's, not the tuned table, so that the report stays what it
documents)."""

ALWAYS_SHOWN = ("--length-m",)
"""Options the report's command line names even at their default."""

NO_SMALLEST = "not met at the largest bits swept"
"""Why a sweep field has no smallest bit count from which a property holds."""

DEFAULT_SWEEP_DURATION_S = 20.0
"""Length of each sweep run unless ``--sweep-duration-s`` (capped at ``--duration-s``)."""


class _Without:
    """A parser or argument group whose ``add_argument`` skips the options in ``skip``."""

    def __init__(self, target: Any, skip: tuple[str, ...]) -> None:
        self._target = target
        self._skip = skip

    def add_argument_group(self, *args: Any, **kwargs: Any) -> _Without:
        return _Without(self._target.add_argument_group(*args, **kwargs), self._skip)

    def add_argument(self, *names: str, **kwargs: Any) -> Any:
        if any(name in self._skip for name in names):
            return None
        return self._target.add_argument(*names, **kwargs)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink accuracy``: ``flexlink sim``'s plant/gain/run options and the report's own."""
    sim.add_arguments(_Without(parser, NOT_FROM_SIM))
    report = parser.add_argument_group("report")
    add_out_argument(report, "write accuracy.md, accuracy.json and figures/accuracy_*.png into DIR")
    report.add_argument("--sweep-bits", default="8:28:2", metavar="FIRST:LAST[:STEP]",
                        help="fractional bits to sweep, inclusive (default 8:28:2)")
    report.add_argument("--sweep-fields", default=",".join(SWEEP_FIELDS), metavar="F[,F]",
                        help=f"FixedFormats fields to sweep (default {','.join(SWEEP_FIELDS)})")
    report.add_argument("--sweep-duration-s", type=float, metavar="S",
                        help=f"length of each sweep run [s] (default {DEFAULT_SWEEP_DURATION_S:g}, at most --duration-s)")
    report.add_argument("--check-cases", default="", metavar="NAME[,NAME]",
                        help="also compare float and fixed on these `flexlink paper` cases (e.g. fig5,fig7,fig8)")
    report.add_argument("--capture", type=Path, metavar="RUN.mcap",
                        help="instead: fixed vs float on this HIL or deploy run's recorded sensor stream (with --out: "
                             "accuracy_capture.md/.json, figures/accuracy_capture.png); only --out and --json apply")


def parse_bits(text: str) -> list[int]:
    """``FIRST:LAST[:STEP]`` as the inclusive list of bit counts (``ConfigError`` when malformed)."""
    parts = text.split(":")
    try:
        numbers = [int(p) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) not in (2, 3) or (len(numbers) == 3 and numbers[2] < 1) or numbers[0] > numbers[1]:
        raise ConfigError(f"--sweep-bits {text!r}: expected FIRST:LAST[:STEP] with integers FIRST <= LAST and STEP >= 1")
    first, last = numbers[0], numbers[1]
    return list(range(first, last + 1, numbers[2] if len(numbers) == 3 else 1))


def parse_fields(text: str, bits: list[int]) -> list[str]:
    """The sweep fields of ``text``, each checked with every one of ``bits`` (``ConfigError`` otherwise)."""
    fields = [f for f in text.split(",") if f]
    for name in fields:
        if name not in SWEEP_FIELDS:
            raise ConfigError(f"--sweep-fields: {name!r} is not a sweepable field; choose from {', '.join(SWEEP_FIELDS)}")
        for b in bits:
            try:
                formats_with(name, b, FixedFormats())
            except ValueError as error:
                raise ConfigError(f"--sweep-bits: {name} = {b} is not a valid format: {error}") from None
    return fields


def parse_checks(text: str) -> list[tuple[str, Any]]:
    """(name, float ``SimSettings``) of each paper case in ``text`` (``ValueError`` names an unknown one)."""
    from hil.studies.paper_cases import case_by_name

    return [(name, case_by_name(name).sim_settings()) for name in text.split(",") if name]


def command_line(args: argparse.Namespace) -> str:
    """``flexlink accuracy`` with the beam length and every option that differs from its default (report header)."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    words = ["flexlink", "accuracy"]
    for action in parser._actions:
        if not action.option_strings or action.dest == "help":
            continue
        value = getattr(args, action.dest)
        if value is None or (value == action.default and action.option_strings[0] not in ALWAYS_SHOWN):
            continue
        words.append(action.option_strings[0])
        if action.nargs != 0:
            words.append(str(value))
    return shlex.join(words)


def _converged(flag: bool | None) -> str:
    """yes / no; None (a run too short for the verdict's 3 steps): "too short"."""
    return "too short" if flag is None else "yes" if flag else "no"


def _goal(data: dict[str, Any]) -> str:
    """``met``, or ``NOT met: `` and why (``goal_shortfalls``)."""
    return "met" if data["goal_met"] else "NOT met: " + "; ".join(data["goal_shortfalls"])


def _bits(smallest: dict[str, int | None]) -> str:
    """``{field: bits}`` of the sweep as ``{'field': 12}``; a field with none as ``— (reason)``."""
    shown = {name: absent(NO_SMALLEST) if bits is None else bits for name, bits in smallest.items()}
    return "{" + ", ".join(f"{name!r}: {value}" for name, value in shown.items()) + "}"


def summary(data: dict[str, Any]) -> str:
    """A few readable lines of the report's headline numbers."""
    return "\n".join((
        f"tanh table: max {data['tanh_max_error_lsb']:.3f} LSB, RMS {data['tanh_rms_error_lsb']:.3f} LSB; "
        f"sin/cos max {data['sin_max_error_lsb']:.3f}/{data['cos_max_error_lsb']:.3f} LSB",
        f"open loop torque: frozen max {data['open_loop_torque_max_error_lsb']:g} LSB "
        f"(RMS {data['open_loop_torque_rms_error_lsb']:.3f}), learning max "
        f"{data['open_loop_learning_torque_max_error_lsb']:g} LSB (RMS {data['open_loop_learning_torque_rms_error_lsb']:.3f})",
        f"closed loop tip: RMS {100 * data['closed_loop_rms_tip_diff_rel']:.3g} % of the step, max "
        f"{100 * data['closed_loop_max_tip_diff_rel']:.3g} % (float kicked by 1 LSB vs float: RMS "
        f"{100 * data['closed_loop_sensitivity_rms_tip_diff_rel']:.3g} %)",
        f"converged: float {_converged(data['float_converged'])}, fixed {_converged(data['fixed_converged'])}; "
        f"goal (RMS <= 1 %, float and fixed converge) {_goal(data)}",
        f"sweep ({data['sweep_duration_s']:g} s runs): smallest converging bits {_bits(data['smallest_converging_bits'])}, "
        f"within 1 % {_bits(data['smallest_bits_within_goal'])}, open loop within tolerance "
        f"{_bits(data['smallest_bits_open_loop_tolerance'])}",
    ))


CAPTURE_OPTIONS = ("--capture", "--out", "--json")
"""The options ``--capture`` takes."""


def _capture(args: argparse.Namespace) -> int:
    """Fixed vs float on the recorded sensor stream of ``--capture``: print, write with ``--out``."""
    from hil.logs.sensor_stream import sensor_stream
    from hil.studies.accuracy_capture_report import capture_json, capture_summary, write_capture_report

    check_in_file(args.capture, "--capture")
    check_out_dir(args.out)
    extra = [option for option in _given_options(args) if option not in CAPTURE_OPTIONS]
    if extra:
        raise ConfigError(f"--capture takes only {', '.join(CAPTURE_OPTIONS[1:])} besides; given {', '.join(extra)}")
    if args.capture.suffix != ".mcap":
        raise ConfigError(f"--capture {args.capture}: not an MCAP (.mcap) run log; allowed a HIL or deploy run's MCAP")
    with validating():
        stream = sensor_stream(args.capture)
        comparison = capture_comparison(stream.config, stream.weights, stream.calls)
    about = {"source": stream.source, "kind": stream.kind, "controller": stream.controller,
             "replay_matched": stream.replay.matched, "replay_compared": stream.replay.compared,
             "replay_mismatches": stream.replay.mismatches}
    data = capture_json(comparison, about)
    print(json.dumps(data) if args.json else capture_summary(data))
    if args.out is not None:
        for path in write_capture_report(comparison, about, args.out, command_line(args)):
            if not args.json:
                print(f"wrote {path}")
    return 0


def _given_options(args: argparse.Namespace) -> list[str]:
    """The options of ``args`` that differ from their defaults (``command_line``'s words that start with --)."""
    return [word for word in shlex.split(command_line(args)) if word.startswith("--") and word not in ALWAYS_SHOWN]


def run(args: argparse.Namespace) -> int:
    """Validate, run the four comparisons, print (summary or JSON), write the report with ``--out``;
    or, with ``--capture``, the comparison on a capture."""
    from hil.studies.accuracy_report import report_json, write_report  # matplotlib only here

    if args.capture is not None:
        return _capture(args)
    check_out_dir(args.out)
    bits = parse_bits(args.sweep_bits)
    fields = parse_fields(args.sweep_fields, bits)
    args.controller = "float"  # settings_from needs one; accuracy_report runs both twins
    args.untuned, args.gauges = args.settings is None, None  # a settings file's ControllerConfig, else the defaults
    if args.beam is None and args.settings is None and args.length_m is None:
        args.length_m = BeamParams().length_m  # the report's command line always names the length
    with validating():
        checks = parse_checks(args.check_cases)
        settings = sim.settings_from(args)
    sweep_s = min(DEFAULT_SWEEP_DURATION_S, settings.duration_s) if args.sweep_duration_s is None else args.sweep_duration_s
    with validating():
        check_sweep_duration(settings, sweep_s)

    def progress(message: str) -> None:
        print(f"flexlink accuracy: {message}", file=sys.stderr, flush=True)

    report = accuracy_report(settings, bits, sweep_s, fields, checks, progress)
    data = report_json(report)
    print(json.dumps(data) if args.json else summary(data))
    if args.out is not None:
        for path in write_report(report, args.out, command_line(args)):
            if not args.json:
                print(f"wrote {path}")
    return 0
