"""Identification on emulated rigs whose beam is drawn at random: parameter and frequency errors, interval
coverage, validation NRMSE and fit time per seed (``flexlink identify``'s experiment and fit, in process).

Per seed (``draw_rig``): EI x U(0.7, 1.3), hub inertia x U(0.5, 1.5), tip mass U(0, 3) x 0.05 kg, modal
damping U(0.2 %, 2 %) per mode, Coulomb friction U(0, 5 %) of the 2 N*m limit (static 1.3 x, Stribeck 0.05
rad/s: the realistic bench's), gauge gain U(0.8, 1.2), gauge offset U(-1000, 1000) counts, torque constant
0.95, the realistic sensors (noise, amplifier offset, offset drift 0.05 counts/s). The guess is the
built-in beam with the realistic bench's friction, tip mass fitted.

Per seed also each interval's half-width over its estimate (``relative_half_widths``; the frequencies too), and
over the seeds the coverage per parameter and the median and mean relative half-width (an interval that covers by
being wide shows there). The intervals' model-error term comes from an ensemble of twins of each seed's experiment on
its rig's plant (``hil.rig.identify.replica_of``; ``flexsim.identification._twin_ensemble_errors``; their CPU time
is in the fit's); the same keys with ``_single_twin`` give the previous round's intervals from the same fit
(``1.96 sigma`` plus the first twin's shift alone), so before and after come from one run.

``--tune``: then ``tuned_converges_on_truth`` (tune on the identified beam, learn on the true one).

Goals (issue 22): f1, f2 within 2 %; hub inertia within 10 %; tip mass within 10 % or 5 g; Coulomb within
10 % or 0.2 % of the torque limit, on every seed; fit <= 60 s for a 60-s capture.

    python benchmarks/bench_identify.py --seeds 20 --json [--tune] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

from flexsim.beam_file import dump_beam, load_beam
from flexsim.bench import realistic_bench
from flexsim.excitation import design_excitation
from flexsim.faults import Fault
from flexsim.identification import Z95, Estimate, FitResult, identify
from flexsim.model import build_model
from flexsim.params import BeamParams
from flexsim.sensors import StrainGauge
from hil.core.metrics import RunMetrics, verdict_reason
from hil.core.plant import PlantConfig, plant_gauges
from hil.core.settings import SimResult
from hil.rig.identify import capture_in_process, replica_of

TORQUE_LIMIT_NM = 2.0
TORQUE_CONSTANT_SCALE = 0.95


def draw_rig(seed: int) -> tuple[PlantConfig, dict[str, float]]:
    """The emulated rig of ``seed`` and its true values by estimate name (module docstring)."""
    rng = np.random.default_rng(seed)
    base = BeamParams()
    coulomb = rng.uniform(0.0, 0.05) * TORQUE_LIMIT_NM
    beam = replace(base, youngs_modulus_pa=base.youngs_modulus_pa * rng.uniform(0.7, 1.3),
                   hub_inertia_kgm2=base.hub_inertia_kgm2 * rng.uniform(0.5, 1.5),
                   tip_mass_kg=base.tip_mass_kg * rng.uniform(0.0, 3.0),
                   modal_damping=tuple(float(z) for z in rng.uniform(0.002, 0.02, base.n_modes)),
                   coulomb_friction_nm=coulomb, static_friction_nm=1.3 * coulomb, stribeck_velocity_rad_s=0.05)
    gain, offset = rng.uniform(0.8, 1.2), rng.uniform(-1000.0, 1000.0)
    config = PlantConfig(beam=beam, realistic_sensors=True, torque_limit_nm=TORQUE_LIMIT_NM, seed=seed,
                         torque_constant_scale=TORQUE_CONSTANT_SCALE, gauge_gain_scale=gain,
                         gauge_offset_drift_counts_s=0.05, strain_faults=(Fault("bias", 0.0, 1e9, offset),))
    truth = {"youngs_modulus_pa": beam.youngs_modulus_pa, "hub_inertia_kgm2": beam.hub_inertia_kgm2,
             "tip_mass_kg": beam.tip_mass_kg, "hub_friction_nms": 0.0, "coulomb_friction_nm": coulomb,
             "torque_constant_scale": TORQUE_CONSTANT_SCALE, "gauge_gain_0": gain,
             "gauge_offset_counts_0": _analog_offset_counts(plant_gauges(config)[0]) + round(offset),
             "gauge_offset_drift_counts_s_0": config.gauge_offset_drift_counts_s}
    truth |= {f"modal_damping_{i + 1}": z for i, z in enumerate(beam.modal_damping)}
    return config, truth


def _analog_offset_counts(gauge: StrainGauge) -> float:
    """The gauge's zero-strain output in counts before the ADC rounds it (what a fit of the dithered codes
    estimates; ``offset_counts`` is its nearest code, up to 0.5 count away)."""
    return gauge.amplifier_offset_v / gauge.lsb_v


def guess_beam() -> BeamParams:
    """The starting guess: the built-in beam with the realistic bench's friction, 0.5 % damping."""
    bench = realistic_bench(TORQUE_LIMIT_NM)
    return replace(bench.beam(BeamParams()), modal_damping=0.005)


def tuned_converges_on_truth(identified: BeamParams, true_beam: BeamParams, torque_constant_scale: float) -> bool | None:
    """Tune on the identified beam (the law, ``verify=False``), then the goal learning run of that law on the TRUE
    rig (its beam, friction included, its torque constant ``TORQUE_CONSTANT_SCALE``, realistic sensors), the
    controller configured from the identified model (its tip gains and input scales, not the true model's) with the
    friction compensation of the identified friction in commanded torque (the hub's friction over the identified
    ``torque_constant_scale`` and gear ratio; ``friction_comp.compensation_for`` with the "beam" standstill direction:
    k = ``deflection_gain_for`` the identified EI and length, dtau = 0.1 of the identified static friction): the verdict's ``converged``."""
    return converge_run(identified, true_beam, torque_constant_scale).metrics.converged


COMPENSATIONS = ("beam", "reference", "off")
"""``converge_run``'s friction compensation: the standstill sign from the beam or the reference, or none at all
(the must-fail case: the hub's dry friction left to the learned loop)."""


def converge_run(design: BeamParams, true_beam: BeamParams, torque_constant_scale: float,
                 standstill_direction: str = "beam") -> SimResult:
    """``tuned_converges_on_truth``'s learning run (``design``: the beam tuned on and the controller configured
    from; ``torque_constant_scale``: the delivered / commanded torque the compensation assumes;
    ``standstill_direction``: one of ``COMPENSATIONS``, the compensation's sign at hub standstill, "beam" or the
    earlier "reference", or "off": no compensation)."""
    from firmware_model.friction_comp import compensation_for, deflection_gain_for
    from hil.core.configure import controller_config_for
    from hil.core.plant import Plant
    from hil.studies.tune import VERIFY_DURATION_S, goal_plant_config, learning_run, tune_beam

    if standstill_direction not in COMPENSATIONS:
        raise ValueError(f"standstill_direction = {standstill_direction!r}; allowed: {', '.join(COMPENSATIONS)}")
    tuned = tune_beam(design, verify=False)
    length_m = design.length_m
    model_config = controller_config_for(Plant(goal_plant_config(length_m, tuned.gauges, design, realistic_sensors=True)))
    from_model = {name: getattr(model_config, name) for name in ("tip_gain_rad_per_count", "strain_offset_counts", "strain_scale_counts",
                                                                 "strain_rate_scale_counts_s")}
    per_command = 1.0 / (torque_constant_scale * design.gear_ratio)
    settings = tuned.settings | from_model
    if standstill_direction != "off":
        settings |= {"friction_compensation": compensation_for(
            design.coulomb_friction_nm * per_command, design.static_friction_nm * per_command, design.stribeck_velocity_rad_s,
            model_config.encoder_counts_per_rev,
            deflection_gain_for(design.flexural_rigidity_nm2, length_m) * per_command if standstill_direction == "beam" else None)}
    return learning_run(length_m, tuned.gauges, settings, VERIFY_DURATION_S, beam=true_beam,
                        torque_constant_scale=TORQUE_CONSTANT_SCALE)


def tail_figures(metrics: RunMetrics) -> dict[str, object]:
    """The tail the verdict judged (the last three complete steps): each dwell's tip peak-to-peak [mrad] and
    high-frequency torque RMS [N*m] (a step that left the band says by how much in ``verdict_reason``)."""
    steps = [s for s in metrics.steps if s.complete][-3:]
    return {"dwell_p2p_mrad": [None if s.dwell_peak_to_peak_rad is None else round(1e3 * s.dwell_peak_to_peak_rad, 3)
                               for s in steps],
            "dwell_torque_hf_rms_nm": [None if s.dwell_torque_hf_rms_nm is None else round(s.dwell_torque_hf_rms_nm, 4)
                                       for s in steps]}


def save_fit(fits_dir: str, seed: int, beam: BeamParams, torque_constant_scale: float) -> None:
    """The identified beam and torque-constant scale of ``seed`` as ``fits_dir/seed<N>.toml`` (``--converge-only``)."""
    dump_beam(beam, Path(fits_dir) / f"seed{seed}.toml", f"torque_constant_scale = {torque_constant_scale!r}")


def load_fit(fits_dir: str, seed: int) -> tuple[BeamParams, float]:
    """What ``save_fit`` wrote for ``seed``: (identified beam, torque-constant scale)."""
    path = Path(fits_dir) / f"seed{seed}.toml"
    header = path.read_text().splitlines()[0]
    if not header.startswith("# torque_constant_scale = "):
        raise ValueError(f"{path}: first line {header!r} is not '# torque_constant_scale = X' (written by --save-fits)")
    return load_beam(path), float(header.split("=", 1)[1])


DESIGNS = {"fit": "tuned_converged_on_truth", "truth": "tuned_on_true_beam_converged"}
"""``converge_seed``'s designs and their row key: tuned on the saved fit (the goal), tuned on the TRUE beam (the
controller's side)."""


def converge_seed(seed: int, fits_dir: str, standstill_direction: str = "beam",
                  designs: tuple[str, ...] = tuple(DESIGNS)) -> dict[str, object]:
    """``--converge-only``: the tune-and-converge of ``seed`` from its saved fit ("fit"), and the same tuned on the
    TRUE beam ("truth": its own torque constant: the controller's side of the failure, identification left out), the
    compensation ``standstill_direction`` (``COMPENSATIONS``). Per design ``<design>_converged``, ``<design>_why``
    (``verdict_reason``) and ``<design>_<tail_figures key>``; ``DESIGNS`` names the converged keys too."""
    config, _ = draw_rig(seed)
    rows: dict[str, object] = {}
    for name in designs:
        design, assumed = load_fit(fits_dir, seed) if name == "fit" else (config.beam, TORQUE_CONSTANT_SCALE)
        metrics = converge_run(design, config.beam, assumed, standstill_direction).metrics
        rows |= {DESIGNS[name]: metrics.converged, f"{name}_converged": metrics.converged, f"{name}_why": verdict_reason(metrics)}
        rows |= {f"{name}_{k}": v for k, v in tail_figures(metrics).items()}
    return {"seed": seed, "coulomb_pct_of_limit": 100.0 * config.beam.coulomb_friction_nm / TORQUE_LIMIT_NM,
            "modal_damping_1_pct": 100.0 * config.beam.modal_damping[0]} | rows


def run_seed(seed: int, duration_s: float, tune: bool = False, fits_dir: str | None = None) -> dict[str, object]:
    """One seed: experiment, fit (saved into ``fits_dir`` when given: ``save_fit``), errors against the truth."""
    config, truth = draw_rig(seed)
    guess = guess_beam()
    plan = design_excitation(guess, duration_s, torque_limit_nm=TORQUE_LIMIT_NM)
    capture = capture_in_process(config, plan)
    result = identify(capture, guess, replica=replica_of(config))
    if fits_dir is not None:
        save_fit(fits_dir, seed, result.beam, result.torque_constant_scale)
    true_f = build_model(config.beam).natural_frequencies_hz
    errors = {name: (e.value - truth[name]) / truth[name] if truth[name] else e.value - truth[name]
              for name, e in result.estimates.items()}
    covered = {name: e.covers(truth[name]) for name, e in result.estimates.items()}
    f_err = [(f.value - t) / t for f, t in zip(result.frequencies, true_f)]
    covered |= {f"f{i + 1}": f.covers(t) for i, (f, t) in enumerate(zip(result.frequencies, true_f))}
    half_widths = relative_half_widths(fitted_intervals(result))
    single = single_twin_intervals(result)
    true_values = truth | {f"f{i + 1}": float(t) for i, t in enumerate(true_f)}
    covered_single = {name: e.covers(true_values[name]) for name, e in single.items()}
    tip_ok = abs(errors["tip_mass_kg"]) <= 0.10 or abs(result.estimates["tip_mass_kg"].value - truth["tip_mass_kg"]) <= 0.005
    coulomb_abs = abs(result.estimates["coulomb_friction_nm"].value - truth["coulomb_friction_nm"])
    coulomb_ok = (truth["coulomb_friction_nm"] > 0 and abs(errors["coulomb_friction_nm"]) <= 0.10) or \
        coulomb_abs <= 0.002 * TORQUE_LIMIT_NM
    goals = {"f1_f2": all(abs(e) <= 0.02 for e in f_err[:2]), "hub_inertia": abs(errors["hub_inertia_kgm2"]) <= 0.10,
             "tip_mass": bool(tip_ok), "coulomb": bool(coulomb_ok), "fit_time": result.fit_cpu_s <= 60.0 * duration_s / 60.0}
    converged = (tuned_converges_on_truth(result.beam, config.beam, result.torque_constant_scale)
                 if tune and result.passed else None)
    return {"seed": seed, "tuned_converged_on_truth": converged, "errors": errors, "frequency_errors": f_err, "covered": covered,
            "coverage": float(np.mean(list(covered.values()))), "relative_half_widths": half_widths,
            "twins": len(next(iter(result.model_error_samples.values()), ())), "covered_single_twin": covered_single,
            "coverage_single_twin": float(np.mean(list(covered_single.values()))),
            "relative_half_widths_single_twin": relative_half_widths(single),
            "nrmse_validation": result.nrmse_validation,
            "passed_validation": result.passed, "fit_time_s": result.fit_time_s, "fit_cpu_s": result.fit_cpu_s,
            "goals": goals}


def fitted_intervals(result: FitResult) -> dict[str, Estimate]:
    """The fitted (not held) estimates and f1..fn by name."""
    return ({name: e for name, e in result.estimates.items() if not e.fixed}
            | {f"f{i + 1}": f for i, f in enumerate(result.frequencies)})


def relative_half_widths(intervals: dict[str, Estimate]) -> dict[str, float]:
    """Each interval's half-width over its estimate (absolute where the estimate is 0)."""
    return {name: e.half_width / abs(e.value) if e.value else e.half_width for name, e in intervals.items()}


def single_twin_intervals(result: FitResult) -> dict[str, Estimate]:
    """The previous round's intervals of the same fit (``fitted_intervals``' names): ``1.96 sigma`` (HAC) plus the
    first twin's shift (the twin at the fit) alone, added (no shift when no twin reached the fit window's end)."""
    return {name: Estimate(e.value, Z95 * result.noise_sigma[name] + abs((*result.model_error_samples[name], 0.0)[0]))
            for name, e in fitted_intervals(result).items()}


def timed_seed(seed: int, duration_s: float, tune: bool, fits_dir: str | None = None) -> dict[str, object]:
    """``run_seed`` with its wall time (``wall_s``)."""
    started = time.perf_counter()
    return run_seed(seed, duration_s, tune, fits_dir) | {"wall_s": time.perf_counter() - started}


def _print_row(row: dict[str, object], quiet: bool) -> None:
    """One seed's line on stderr when ``quiet`` (``--json``: stdout holds only the JSON), else on stdout."""
    e, g, seed = row["errors"], row["goals"], row["seed"]
    print(f"seed {seed:2d}: f1 {100 * row['frequency_errors'][0]:+6.2f} % f2 {100 * row['frequency_errors'][1]:+6.2f} % "
          f"J0 {100 * e['hub_inertia_kgm2']:+6.1f} % tip {100 * e['tip_mass_kg']:+6.1f} % "
          f"Tc {100 * e['coulomb_friction_nm']:+6.1f} % cover {row['coverage']:.2f} "
          f"({row['twins']} twins; single twin {row['coverage_single_twin']:.2f}) "
          f"NRMSE {row['nrmse_validation']} fit {row['fit_time_s']:.1f} s ({row['fit_cpu_s']:.1f} s CPU) goals {g} "
          f"not covered {[k for k, v in row['covered'].items() if not v]} tuned converged on truth "
          f"{row['tuned_converged_on_truth']}", file=sys.stderr if quiet else sys.stdout, flush=True)


def converge_main(seeds: range | list[int], fits_dir: str, jobs: int, standstill_direction: str = "beam",
                  designs: tuple[str, ...] = tuple(DESIGNS)) -> None:
    """``--converge-only``: one line per seed (stderr), then the counts and rows as JSON on stdout."""
    rows = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for done in as_completed([pool.submit(converge_seed, seed, fits_dir, standstill_direction, designs) for seed in seeds]):
            row = done.result()
            rows.append(row)
            parts = [f"tuned on the {'fit' if name == 'fit' else 'true beam'}: {row[f'{name}_converged']} ({row[f'{name}_why']}; "
                     f"dwell p2p {row.get(f'{name}_dwell_p2p_mrad')} mrad)" for name in designs]
            print(f"seed {row['seed']:2d}: Tc {row['coulomb_pct_of_limit']:.2f} % of the limit, zeta1 {row['modal_damping_1_pct']:.2f} %; "
                  + "; ".join(parts), file=sys.stderr, flush=True)
    rows.sort(key=lambda r: r["seed"])
    print(json.dumps({"seeds": len(rows), "compensation": standstill_direction,
                      **{DESIGNS[name]: sum(r[DESIGNS[name]] is True for r in rows) for name in designs}, "rows": rows}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--tune", action="store_true", help="also tune on the identified beam and run it on the true one")
    parser.add_argument("--jobs", type=int, default=1, help="seeds run in parallel processes (fit CPU time is per process)")
    parser.add_argument("--only", type=int, nargs="+", help="these seeds instead of --first-seed/--seeds")
    parser.add_argument("--save-fits", metavar="DIR", help="write each seed's identified beam to DIR/seed<N>.toml")
    parser.add_argument("--converge-only", metavar="DIR",
                        help="no experiment or fit: tune and converge from the fits --save-fits wrote into DIR")
    parser.add_argument("--standstill-direction", choices=COMPENSATIONS, default="beam",
                        help="the friction compensation's sign at hub standstill in the tune-and-converge runs (off: none)")
    parser.add_argument("--design", choices=(*DESIGNS, "both"), default="both",
                        help="--converge-only: tune on the saved fit, on the true beam, or both")
    args = parser.parse_args()
    rows = []
    seeds = args.only or range(args.first_seed, args.first_seed + args.seeds)
    if args.converge_only:
        missing = [seed for seed in seeds if not (Path(args.converge_only) / f"seed{seed}.toml").is_file()]
        if missing:
            parser.error(f"--converge-only {args.converge_only}: no saved fit seed<N>.toml for seeds {missing} "
                         "(write them with --save-fits DIR)")
        converge_main(seeds, args.converge_only, args.jobs, args.standstill_direction,
                      tuple(DESIGNS) if args.design == "both" else (args.design,))
        return
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for done in as_completed([pool.submit(timed_seed, seed, args.duration_s, args.tune, args.save_fits) for seed in seeds]):
            rows.append(done.result())
            _print_row(rows[-1], args.json)
    rows.sort(key=lambda r: r["seed"])
    goals = {name: sum(r["goals"][name] for r in rows) for name in rows[0]["goals"]}
    summary = {"seeds": len(rows), "goals_met": goals,
               "coverage": float(np.mean([r["coverage"] for r in rows])),
               "coverage_by_parameter": {name: float(np.mean([r["covered"][name] for r in rows])) for name in rows[0]["covered"]},
               "coverage_single_twin": float(np.mean([r["coverage_single_twin"] for r in rows])),
               "coverage_by_parameter_single_twin": {name: float(np.mean([r["covered_single_twin"][name] for r in rows]))
                                                     for name in rows[0]["covered_single_twin"]},
               "median_relative_half_width_single_twin": {
                   name: float(np.median([r["relative_half_widths_single_twin"][name] for r in rows]))
                   for name in rows[0]["relative_half_widths_single_twin"]},
               "twins_min": min(r["twins"] for r in rows), "twins_max": max(r["twins"] for r in rows),
               "median_relative_half_width": {name: float(np.median([r["relative_half_widths"][name] for r in rows]))
                                              for name in rows[0]["relative_half_widths"]},
               "mean_relative_half_width": {name: float(np.mean([r["relative_half_widths"][name] for r in rows]))
                                            for name in rows[0]["relative_half_widths"]},
               "fit_time_s_max": max(r["fit_time_s"] for r in rows), "fit_cpu_s_max": max(r["fit_cpu_s"] for r in rows),
               "rows": rows}
    if args.json:
        from _results import publish

        publish("bench_identify", summary)
    else:
        print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))


if __name__ == "__main__":
    main()
