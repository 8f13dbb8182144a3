"""``flexlink sweep``: thousands of float closed-loop runs in batches, on Dask; Parquet rows, maps, Markdown."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from hil.cli._args import add_beam_argument, add_out_argument, beam_from_args, check_in_file, check_out_dir, validating
from hil.core.errors import ConfigError
from hil.core.progress import DEFAULT_DELAY_S, ProgressBar
from hil.rig.scenario import plant_changes_of, read_scenario_file
from hil.studies.simulate import simulate
from hil.studies.sweep_grid import AXES, DEFAULT_BATCH_SIZE, OPTIONS, SweepSpec, load_toml, parse_values

HELP = ("a sweep of float closed-loop learning runs (grid or random sample over lengths, cost weights, learning "
        "rate, gauges, EI and tip mass, seeds), batched and run on Dask: results.parquet, maps, summary.md")

AXIS_OPTIONS = {name: "--" + name.replace("_", "-") for name in AXES if name not in ("seed", "weight_seed")}
AXIS_OPTIONS |= {"seed": "--seeds", "weight_seed": "--weight-seeds"}
"""Command-line option of each axis (the ``flexlink sim`` names; seeds in the plural)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink sweep``."""
    grid = parser.add_argument_group("axes (comma lists of numbers, a-b integer ranges, a-b:n evenly spaced points)")
    for name, option in AXIS_OPTIONS.items():
        axis = AXES[name]
        choices = f" ({'/'.join(axis.words)})" if axis.words else ""
        default = "tuned" if axis.default is None else f"{axis.default:g}"
        grid.add_argument(option, dest=f"axis_{name}", metavar="VALUES", help=f"{axis.help}{choices} (default {default})")
    grid.add_argument("--config", type=Path, metavar="TOML", help="[grid] axes and [sweep] options from a TOML file "
                      "(command-line options win)")
    grid.add_argument("--sample", type=int, metavar="N", help="N points drawn at random from the grid instead of all")
    grid.add_argument("--sample-seed", type=int, default=None, metavar="S", help="seed of --sample (default 0)")
    shared = parser.add_argument_group("shared settings (as flexlink sim)")
    add_beam_argument(shared)
    shared.add_argument("--duration-s", type=float, help=f"simulated time per run [s] (default {OPTIONS['duration_s']:g})")
    shared.add_argument("--reference", help="step:A or square:A:P (default square:0.5:20 up to 1.4 m, square:0.5:40 beyond)")
    shared.add_argument("--integrator", choices=("rk4", "zoh"), help="default rk4")
    shared.add_argument("--fidelity", choices=("exact", "paper"), help="default exact")
    shared.add_argument("--modes", type=int, help=f"flexible modes (default {OPTIONS['modes']})")
    shared.add_argument("--hub-friction", type=float, metavar="NMS", help="viscous hub friction [N*m*s/rad] (default 0)")
    shared.add_argument("--torque-limit-nm", type=float, help=f"default {OPTIONS['torque_limit_nm']:g}")
    shared.add_argument("--realistic-sensors", action="store_true", default=None, help="strain noise and offset")
    shared.add_argument("--scenario", type=Path, metavar="FILE",
                        help="a scenario file whose [[plant_change]] entries change every run's plant (tip mass, EI, "
                             "viscous friction, modal damping; absolute values, at the same times)")
    shared.add_argument("--untuned", action="store_true", default=None,
                        help="ControllerConfig defaults instead of the shipped tuned settings of each length (a length "
                             "without a shipped entry is refused unless --untuned)")
    run = parser.add_argument_group("run")
    run.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                     help="Dask LocalCluster workers, one thread each (default: one per core); 0: in this process")
    run.add_argument("--scheduler", metavar="ADDR", help="a running Dask scheduler, tcp://HOST:PORT, instead of a LocalCluster")
    run.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE, metavar="N",
                     help=f"configurations advanced together (default {DEFAULT_BATCH_SIZE})")
    add_out_argument(run, "write results.parquet, summary.json, summary.md and the maps into DIR")
    run.add_argument("--map-x", default="q", metavar="AXIS", help="map x axis (default q)")
    run.add_argument("--map-y", default="s", metavar="AXIS", help="map y axis (default s)")
    run.add_argument("--verify-fixed", type=int, default=0, metavar="K",
                     help="rerun the best K converged points with the fixed-point controller")
    run.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    run.add_argument("--progress", action="store_true", help="always show the progress bar (default: on a TTY, after 2 s)")


def spec_from(args: argparse.Namespace) -> SweepSpec:
    """The sweep the arguments (and ``--config``) ask for; ``ValueError`` names a bad option."""
    spec = load_toml(args.config) if args.config is not None else SweepSpec()
    axes = dict(spec.axes)
    for name, option in AXIS_OPTIONS.items():
        text = getattr(args, f"axis_{name}")
        if text is not None:
            try:
                axes[name] = parse_values(name, text)
            except ValueError as err:
                raise ValueError(f"{option} {text!r}: {err}") from None
    options = dict(spec.options)
    for name in OPTIONS:
        value = getattr(args, name)
        if value is not None:
            options[name] = value
    beam = beam_from_args(args, args.axis_length_m)
    if beam is not None:
        given = [option for option, value in (("--modes", args.modes), ("--hub-friction", args.hub_friction))
                 if value is not None]
        if given:
            raise ConfigError(f"--beam and {given[0]} are exclusive: the beam file gives n_modes and hub_friction_nms")
        if not options["untuned"]:
            raise ConfigError("--beam needs --untuned here: the shipped tuned settings are the built-in beam's (a sweep "
                              "of a beam file runs the ControllerConfig defaults and the gain axes)")
        options["beam"] = beam
    if args.scenario is not None:
        entries = read_scenario_file(args.scenario).get("plant_change", [])
        options["plant_changes"] = plant_changes_of(entries, options["duration_s"])
    sample = args.sample if args.sample is not None else spec.sample
    seed = args.sample_seed if args.sample_seed is not None else spec.sample_seed
    return SweepSpec(axes, options, sample, seed)


def check_arguments(args: argparse.Namespace) -> None:
    """``ConfigError`` for a bad run option, before anything runs."""
    check_in_file(args.config, "--config")
    check_out_dir(args.out)
    for option, value, low, high in (("--workers", args.workers, 0, 1024), ("--batch-size", args.batch_size, 1, 100_000),
                                     ("--verify-fixed", args.verify_fixed, 0, 1000)):
        if not low <= value <= high:
            raise ConfigError(f"{option} {value} is out of range; allowed {low} <= {option[2:]} <= {high}")
    for option, axis in (("--map-x", args.map_x), ("--map-y", args.map_y)):
        if axis not in AXES:
            raise ConfigError(f"{option} {axis!r} is not an axis; choose one of {', '.join(AXES)}")
    if args.map_x == args.map_y:
        raise ConfigError(f"--map-x and --map-y are both {args.map_x!r}; a map needs two axes")
    if args.verify_fixed and args.out is None:
        raise ConfigError("--verify-fixed needs --out (the reruns are written to DIR/verify_fixed.json)")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise ConfigError(f"--scheduler {args.scheduler!r} is not a scheduler address; use tcp://HOST:PORT")


def verify_fixed(jobs: list, best: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The best points rerun with the fixed-point controller (one-run loop): verdict, settling, overshoot."""
    by_index = {job.index: job for job in jobs}
    out = []
    for row in best:
        settings = dataclasses.replace(by_index[row["index"]].settings, controller="fixed")
        m = simulate(settings).metrics
        out.append({"index": row["index"], "float_verdict": row["verdict"], "verdict": m.verdict,
                    "converged": m.converged, "settling_time_s": m.settling_time_s, "overshoot_pct": m.overshoot_pct,
                    "horizon": m.horizon})
    return out


def run(args: argparse.Namespace) -> int:
    """Check everything, run the sweep, print the summary, write the run directory."""
    try:  # pyarrow and dask are the `sweep` extra: every other verb works without them
        from hil.studies.batched import member_of
        from hil.studies.sweep import jobs_of, run_sweep
        from hil.studies.sweep_report import markdown, plot_maps, read_rows
    except ModuleNotFoundError as err:
        raise ConfigError(f"flexlink sweep needs {err.name}: pip install 'flexlink[sweep]'") from err
    check_arguments(args)
    with validating():
        spec = spec_from(args)
        jobs = jobs_of(spec)
        if spec.options.get("plant_changes"):
            member_of(jobs[0].settings)  # the batched loop's refusal of a change it does not model, before the run
    progress = ProgressBar("sweep", force=args.progress, delay_s=0.0 if args.progress else DEFAULT_DELAY_S)
    summary = run_sweep(jobs, args.out, workers=args.workers, scheduler=args.scheduler, batch_size=args.batch_size,
                        keep_best=max(args.verify_fixed, 10 if args.out is not None else 0), on_progress=progress)
    data = summary.as_dict()
    if args.out is not None:
        rows = read_rows(summary.results_path)
        maps = plot_maps(rows, args.map_x, args.map_y, args.out) if rows else []
        verified = verify_fixed(jobs, summary.best[:args.verify_fixed])
        if args.verify_fixed:
            (args.out / "verify_fixed.json").write_text(json.dumps(verified, indent=2) + "\n")
            data["verify_fixed"] = verified
        (args.out / "summary.md").write_text(markdown(rows, data | {"best": summary.best}, args.map_x, args.map_y,
                                                      maps, verified))
        (args.out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    if args.json:
        print(json.dumps(data))
    else:
        print(f"{data['configurations']} configurations, {data['converged']} converged "
              f"({', '.join(f'{n} {v}' for v, n in sorted(data['verdicts'].items()))}) in {data['wall_s']:.1f} s "
              f"({data['configs_per_s']:.1f} per second)")
        if args.out is not None:
            print(f"wrote {summary.results_path}, {args.out / 'summary.md'}")
    return 0
