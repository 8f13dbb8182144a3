"""``flexlink analyze``: natural frequencies, poles and zeros of the link; or its critical length."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flexsim.analysis import Analysis, analyze, critical_length_m
from flexsim.model import FIDELITIES
from flexsim.modes import BASES
from flexsim.params import BeamParams
from hil.cli._args import add_beam_argument, beam_from_args, check_out_dir, validating

DEFAULT_LENGTH_M = 0.8
DEFAULT_MODES = 2
HELP = "plant analysis: natural frequencies, poles, tip/hub zeros (or 'critical-length')"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink analyze``."""
    parser.add_argument("action", nargs="?", choices=["critical-length"], help="compute the critical length instead")
    parser.add_argument("--length-m", type=float, help=f"beam length [m] (default {DEFAULT_LENGTH_M})")
    add_beam_argument(parser)
    parser.add_argument("--modes", type=int, help="number of flexible modes, 1..8 (default 2, or the beam file's)")
    parser.add_argument("--fidelity", choices=FIDELITIES, default="exact", help="model fidelity (default exact)")
    parser.add_argument("--basis", choices=BASES, default="pinned", help="assumed-modes basis (default pinned)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write the figures (PNG) into DIR")


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _as_json(result: Analysis) -> dict[str, object]:
    return {
        "length_m": result.length_m,
        "fidelity": result.fidelity,
        "modes": result.modes,
        "natural_frequencies_hz": [float(f) for f in result.natural_frequencies_hz],
        "poles": _pairs(result.poles),
        "tip_zeros": _pairs(result.tip_zeros),
        "hub_zeros": _pairs(result.hub_zeros),
        "rhp_tip_zeros": _pairs(result.rhp_tip_zeros),
    }


def _format(values: np.ndarray) -> str:
    return ", ".join(f"{v.real:.4g}{v.imag:+.4g}j" for v in values) or "none"


def _summary(result: Analysis) -> str:
    freqs = ", ".join(f"{f:.4g}" for f in result.natural_frequencies_hz)
    return "\n".join(
        (
            f"flexible link, L = {result.length_m:g} m, {result.fidelity} model, {result.modes} modes",
            f"  natural frequencies [Hz]: {freqs}",
            f"  poles [1/s]:     {_format(result.poles)}",
            f"  tip zeros [1/s]: {_format(result.tip_zeros)}",
            f"  hub zeros [1/s]: {_format(result.hub_zeros)}",
            f"  RHP tip zeros:   {len(result.rhp_tip_zeros)} ({_format(result.rhp_tip_zeros)})",
        )
    )


def beam_params(args: argparse.Namespace) -> BeamParams:
    """The beam to analyse: ``--beam`` (``--modes`` overrides its n_modes) or the built-in beam of ``--length-m``."""
    beam = beam_from_args(args, args.length_m)
    if beam is None:
        length_m = DEFAULT_LENGTH_M if args.length_m is None else args.length_m
        return BeamParams(length_m=length_m, n_modes=DEFAULT_MODES if args.modes is None else args.modes)
    return beam if args.modes is None else beam.with_modes(args.modes)


def run(args: argparse.Namespace) -> int:
    """Print the analysis (or critical length); optionally write the figures."""
    check_out_dir(args.plot, "--plot")
    with validating():
        params = beam_params(args)
    if args.action == "critical-length":
        length = critical_length_m(args.fidelity, params.n_modes, params, args.basis)
        if args.json:
            print(json.dumps({"critical_length_m": length}))
        elif length is None:
            print(f"critical length ({args.fidelity}, {params.n_modes} modes): none in 0.1-3 m")
        else:
            print(f"critical length ({args.fidelity}, {params.n_modes} modes): {length:.4f} m")
    else:
        result = analyze(params, args.fidelity, args.basis)
        print(json.dumps(_as_json(result)) if args.json else _summary(result))
    if args.plot is not None:
        from hil.studies.analysis_plots import write_analysis_plots  # matplotlib only when plotting

        written = write_analysis_plots(params, args.fidelity, args.basis, args.plot)
        if not args.json:
            for path in written:
                print(f"wrote {path}")
    return 0
