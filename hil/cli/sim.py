"""``flexlink sim``: one closed-loop simulation; summary or JSON metrics, optional run directory."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from firmware_model.config import ControllerConfig
from flexsim.integrate import IntegratorName
from flexsim.model import FIDELITIES
from flexsim.params import BeamParams
from hil.cli._args import (
    add_beam_argument,
    add_out_argument,
    add_settings_argument,
    beam_from_args,
    check_out_dir,
    settings_from_args,
    validating,
)
from hil.cli._tuning import tuned_on_the_spot
from hil.core.errors import ConfigError
from hil.core.controllers import CONTROLLER_KINDS, MODEL_CONTROLLER_KINDS
from hil.core.display import figure, seconds
from hil.core.metrics import absent_reasons, reported_step
from hil.core.plant import PlantConfig
from hil.core.progress import DEFAULT_DELAY_S, ProgressBar
from hil.core.settings import SimResult, SimSettings
from hil.core.settings_file import ControllerSettings
from hil.core.tuning_table import GAUGE_POSITIONS, with_tuned
from hil.rig.scenario import plant_changes_of, read_scenario_file
from hil.studies.simulate import simulate

HELP = ("closed-loop simulation of the link under the ANN (fixed or float), the baseline or the full-state LQR; "
        "the ANN starts from --settings FILE, else the shipped tuned settings of the length (hil/core/tuned/tuned.json), "
        "else settings tuned on the spot")

INTEGRATORS: tuple[IntegratorName, ...] = ("rk4", "zoh")
GAIN_ARGUMENTS = ("q", "r", "s", "learning_rate", "velocity_weight", "cost", "tip_blend", "strain_rate_weight", "c3b",
                  "velocity_estimator")
"""Arguments passed on as ``ControllerConfig`` fields when given (else the config's defaults)."""
METRIC_KEYS = ("rise_time_s", "overshoot_pct", "undershoot_pct", "settling_time_s", "steady_state_error_rad",
               "rms_error_rad", "peak_torque_nm", "converged", "verdict", "verdict_steps", "verdict_window_s", "horizon")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``flexlink sim``."""
    beam, cfg = BeamParams(), ControllerConfig
    plant = parser.add_argument_group("plant")
    plant.add_argument("--length-m", type=float, help=f"beam length [m] (default {beam.length_m})")
    add_beam_argument(plant)
    add_settings_argument(plant)
    plant.add_argument("--hub-friction", type=float, metavar="NMS",
                       help=f"viscous hub friction [N*m*s/rad] (default {beam.hub_friction_nms}, or the beam file's)")
    plant.add_argument("--modal-damping", type=float, metavar="Z",
                       help=f"damping ratio of every flexible mode (default {beam.modal_damping}, or the beam file's)")
    plant.add_argument("--modes", type=int,
                       help=f"flexible modes of the model (default {beam.n_modes}, or the beam file's)")
    plant.add_argument("--fidelity", choices=FIDELITIES, default="exact", help="model fidelity (default exact)")
    plant.add_argument("--integrator", choices=INTEGRATORS, default="rk4", help="rk4 (paper) or zoh (exact); default rk4")
    plant.add_argument("--torque-limit-nm", type=float,
                       help=f"actuator torque limit [N*m] (default {PlantConfig.torque_limit_nm}, or the settings file's)")
    plant.add_argument("--realistic-sensors", action="store_true", help="strain noise and offset, actuator lag")
    plant.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    control = parser.add_argument_group("controller")
    control.add_argument("--controller", choices=CONTROLLER_KINDS, default="fixed", help="default fixed")
    control.add_argument("--q", type=float, help=f"tip-error cost weight (default {cfg.q})")
    control.add_argument("--r", type=float, help=f"torque cost weight (default {cfg.r})")
    control.add_argument("--s", type=float, help=f"hub-velocity cost weight (default {cfg.s})")
    control.add_argument("--learning-rate", type=float, metavar="LR", help=f"default {cfg.learning_rate}")
    control.add_argument("--velocity-weight", choices=("s", "2s/T"), help=f"velocity term of dJ/dtau (default {cfg.velocity_weight})")
    control.add_argument("--cost", choices=("paper", "extended"), help="cost of the learning rule (default: tuned)")
    control.add_argument("--tip-blend", type=float, metavar="ALPHA", help="extended cost: tip/hub error blend in [0, 1]")
    control.add_argument("--strain-rate-weight", type=float, metavar="W", help="extended cost: weight on the strain rate")
    control.add_argument("--c3b", type=float, help="extended cost: torque -> strain-rate gain in dJ/dtau")
    control.add_argument("--velocity-estimator", choices=("observer", "tustin", "filtered"), help="hub-velocity estimator")
    control.add_argument("--gauges", type=int, choices=sorted(GAUGE_POSITIONS), help="strain gauges (default: tuned)")
    control.add_argument("--untuned", action="store_true",
                         help="ControllerConfig defaults instead of the shipped (or on-the-spot) tuned settings")
    control.add_argument("--weights", metavar="NPZ", help="initial network weights (Weights.save file)")
    run = parser.add_argument_group("run")
    run.add_argument("--reference", help="step:A, square:A:P or file:CSV (default square:0.5:20 up to 1.4 m, "
                     "square:0.5:40 beyond)")
    run.add_argument("--duration-s", type=float, default=100.0, help="simulated time [s] (default 100)")
    run.add_argument("--scenario", type=Path, metavar="FILE",
                     help="a scenario file whose [[plant_change]] entries change the plant during the run "
                          "(docs/learning-value.md); its other tables are hil run's")
    run.add_argument("--json", action="store_true", help="print one JSON object (metrics and settings)")
    add_out_argument(run, "write metrics.json, run.png and run.mcap into DIR")
    run.add_argument("--progress", action="store_true", help="always show the progress bar (default: on a TTY, after 2 s)")


BEAM_ARGUMENTS = {"hub_friction": "hub_friction_nms", "modal_damping": "modal_damping"}
"""Arguments that set a ``BeamParams`` field when given (over the beam file's or the default)."""


def beam_of(args: argparse.Namespace, settings: ControllerSettings | None = None) -> BeamParams:
    """The beam: ``settings``', ``--beam`` or the built-in beam of ``--length-m``, with ``--modes`` and
    ``BEAM_ARGUMENTS`` on top."""
    beam = settings.beam if settings is not None else beam_from_args(args, args.length_m)
    if beam is None:
        beam = BeamParams() if args.length_m is None else BeamParams(length_m=args.length_m)
    if args.modes is not None:
        beam = beam.with_modes(args.modes)
    return dataclasses.replace(beam, **{field: getattr(args, name) for name, field in BEAM_ARGUMENTS.items()
                                        if getattr(args, name) is not None})


def given_beam(args: argparse.Namespace) -> str:
    """How the arguments name the beam, as ``flexlink tune`` takes it (``--beam FILE`` / ``--length-m L``)."""
    if args.beam is not None:
        return f"--beam {args.beam}"
    return f"--length-m {BeamParams().length_m if args.length_m is None else args.length_m:g}"


def settings_from(args: argparse.Namespace) -> SimSettings:
    """The ``SimSettings`` the arguments ask for (``ValueError`` names a bad one); with ``--settings`` its plant,
    gauges, torque limit, ``ControllerConfig`` fields and weights, each explicit option on top."""
    settings = settings_from_args(args, args.length_m)
    plant_fields = {"fidelity": args.fidelity, "integrator": args.integrator, "realistic_sensors": args.realistic_sensors,
                    "seed": args.seed}
    gains = {name: getattr(args, name) for name in GAIN_ARGUMENTS if getattr(args, name) is not None}
    if args.torque_limit_nm is not None:
        plant_fields["torque_limit_nm"] = args.torque_limit_nm
    if settings is not None:
        for option, given in (("--untuned", args.untuned), ("--gauges", args.gauges is not None)):
            if given:
                raise ConfigError(f"--settings and {option} are exclusive: the settings file gives the controller "
                                  "settings and the gauges")
        plant = dataclasses.replace(settings.plant_config(**plant_fields), beam=beam_of(args, settings))
        return SimSettings(plant=plant, controller=args.controller, controller_settings=settings.controller_settings()
                           | gains, reference=args.reference, duration_s=args.duration_s,
                           weights_path=args.weights or settings.weights_path,
                           encoder_zero_counts=0 if settings.calibration is None else settings.calibration.encoder_zero_counts)
    plant = PlantConfig(beam=beam_of(args), **plant_fields)
    on_the_spot = None if args.untuned else tuned_on_the_spot(plant.beam, given_beam(args), args.gauges)
    if on_the_spot is not None:
        plant = dataclasses.replace(plant, gauge_xi=on_the_spot.gauge_xi)
        gains = on_the_spot.controller_settings() | gains
    elif not args.untuned:
        plant, gains, _ = with_tuned(plant, gains, args.gauges)
    elif args.gauges is not None:
        plant = dataclasses.replace(plant, gauge_xi=GAUGE_POSITIONS[args.gauges])
    return SimSettings(plant=plant, controller=args.controller, controller_settings=gains,
                       reference=args.reference, duration_s=args.duration_s, weights_path=args.weights)


def report(result: SimResult) -> dict[str, Any]:
    """The JSON object of a run: the metric keys (an absent one with its ``<key>_reason``), every step's metrics,
    and the settings."""
    metrics = result.metrics.as_dict()
    reasons = {key: text for key, text in metrics.items() if key.endswith("_reason")}
    return ({key: metrics[key] for key in METRIC_KEYS} | reasons
            | {"steps": metrics["steps"], "settings": result.settings.as_dict()})


def title(result: SimResult) -> str:
    """One-line description of the run (summary header and plot title)."""
    s, c = result.settings, result.controller_config
    gains = "" if s.controller in MODEL_CONTROLLER_KINDS else f", q={c.q:g} r={c.r:g} s={c.s:g} lr={c.learning_rate:g}"
    return (f"{s.controller} controller, L = {s.plant.beam.length_m:g} m ({s.plant.fidelity}, {s.plant.integrator}), "
            f"{s.reference}, {s.duration_s:g} s{gains}")


def summary(result: SimResult) -> str:
    """Readable metrics of the last step and the run."""
    m = result.metrics
    why = absent_reasons(reported_step(m.steps))
    period_s = result.settings.plant.period_s

    def shown(key: str, spec: str, unit: str) -> str:
        return figure(getattr(m, key), spec, unit, why.get(f"{key}_reason"))

    return "\n".join((
        title(result),
        f"  last complete step ({len(m.steps)} steps):",
        f"    rise time        {seconds(m.rise_time_s, period_s, why.get('rise_time_s_reason'))}",
        f"    overshoot        {shown('overshoot_pct', '.2f', '%')}",
        f"    undershoot       {shown('undershoot_pct', '.2f', '%')}",
        f"    settling time    {seconds(m.settling_time_s, period_s, why.get('settling_time_s_reason'))}",
        f"    steady-state err {shown('steady_state_error_rad', '.2e', 'rad')}",
        f"  rms error          {m.rms_error_rad:.4f} rad",
        f"  peak torque        {m.peak_torque_nm:.3f} N*m",
        f"  {m.horizon}",
    ))


def write_outputs(result: SimResult, data: dict[str, Any], out: Path) -> list[Path]:
    """``metrics.json``, ``run.png`` and ``run.mcap`` in ``out`` (created); returns the paths."""
    from hil.core.plots import plot_run  # matplotlib only when writing files
    from hil.logs.sim_log import write_sim_log

    out.mkdir(parents=True, exist_ok=True)
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(data, indent=2) + "\n")
    return [metrics_path, plot_run(result.trajectory, out / "run.png", title(result)), write_sim_log(result, out / "run.mcap")]


def with_plant_changes(settings: SimSettings, scenario: Path | None) -> SimSettings:
    """``settings`` with the ``[[plant_change]]`` entries of the scenario file ``scenario`` (None: unchanged)."""
    if scenario is None:
        return settings
    changes = plant_changes_of(read_scenario_file(scenario).get("plant_change", []), settings.duration_s)
    return dataclasses.replace(settings, plant=dataclasses.replace(settings.plant, plant_changes=changes))


def run(args: argparse.Namespace) -> int:
    """Validate, simulate, print; write the run directory when ``--out`` is given."""
    check_out_dir(args.out)
    with validating():
        settings = with_plant_changes(settings_from(args), args.scenario)
    progress = ProgressBar("sim", force=args.progress, delay_s=0.0 if args.progress else DEFAULT_DELAY_S)
    result = simulate(settings, progress)
    data = report(result)
    print(json.dumps(data) if args.json else summary(result))
    if args.out is not None:
        written = write_outputs(result, data, args.out)
        if not args.json:
            for path in written:
                print(f"wrote {path}")
    return 0
