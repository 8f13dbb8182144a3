"""Hub-velocity estimators against the plant's true hub velocity on the paper's closed loops.

For each setup of Figs. 5-8 (``hil.studies.paper_cases.PAPER_CASES``) and each encoder resolution, one
closed-loop run (``hil.studies.simulate.simulate``, fixed-point controller with the paper's Tustin
estimator and cost, RK4 plant) records the encoder counts the controller received and the true
hub velocity ``theta_rate_rad_s`` of the plant state at each sample instant. The same encoder
sequence is then fed to a fixed-point controller per estimator (``tustin``, ``filtered``,
``observer``; estimators run in every state, so READY is enough) and its ``v_hub_rad_s`` is
compared with the truth:

    rel. RMS error = RMS(estimate - true) / RMS(true),   corr = Pearson correlation.

The first ``--skip-s`` seconds (start-up transient of the estimators) are left out.

    .venv/bin/python benchmarks/bench_estimators.py [--duration-s 100] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from firmware_model.config import ENVELOPE_OFF
from firmware_model.fixed_controller import FixedController
from firmware_model.interface import Measurement
from hil.studies.paper_cases import PAPER_CASES
from hil.studies.simulate import simulate

ESTIMATORS = ("tustin", "filtered", "observer")
ENCODER_BITS = (14, 20)


def figure_cases():
    """The cases with a figure in the paper (Figs. 5-8)."""
    return [case for case in PAPER_CASES if case.figure]


def record(case, encoder_bits: int, duration_s: float):
    """One closed-loop run: (config, encoder counts, setpoints, strain readings, true hub velocity [rad/s])."""
    settings = case.sim_settings(controller="fixed", duration_s=duration_s)
    settings = dataclasses.replace(
        settings,
        plant=dataclasses.replace(settings.plant, encoder_counts_per_rev=2**encoder_bits),
        controller_settings=settings.controller_settings | {"velocity_estimator": "tustin", "cost": "paper"} | ENVELOPE_OFF,  # must not stop itself
    )
    sim = simulate(settings)
    names = sim.plant.model.ss.state_names
    true_v = sim.plant_states[:, names.index("theta_rate_rad_s")]
    t = sim.trajectory
    return sim.controller_config, t.array("encoder_counts"), t.array("reference_rad"), t.strain_adc, true_v


def estimate(config, encoder, strain_adc, estimator: str, observer_hz: float | None) -> np.ndarray:
    """``v_hub_rad_s`` of a fixed-point controller with ``estimator`` fed ``encoder`` (READY, no torque)."""
    changes = {"velocity_estimator": estimator}
    if observer_hz is not None:
        changes["velocity_observer_hz"] = observer_hz
    controller = FixedController(dataclasses.replace(config, **changes))
    controller.arm()
    out = np.empty(len(encoder))
    for k, (counts, adc) in enumerate(zip(encoder, strain_adc)):
        controller.step(Measurement(int(counts), tuple(int(a) for a in adc), 0))
        out[k] = controller.telemetry()["v_hub_rad_s"]
    return out


def score(est: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Relative RMS error, correlation and the RMS values [rad/s]."""
    err = est - true
    rms_true = math.sqrt(float(np.mean(true**2)))
    return {
        "rms_error_rad_s": math.sqrt(float(np.mean(err**2))),
        "rms_true_rad_s": rms_true,
        "rel_rms_error": math.sqrt(float(np.mean(err**2))) / rms_true,
        "correlation": float(np.corrcoef(est, true)[0, 1]),
        "peak_estimate_rad_s": float(np.max(np.abs(est))),
    }


def run(duration_s: float, skip_s: float, observer_hz: float | None) -> list[dict]:
    """Every (case, encoder bits, estimator) row."""
    rows = []
    for case in figure_cases():
        for bits in ENCODER_BITS:
            config, encoder, _, strain_adc, true_v = record(case, bits, duration_s)
            skip = int(round(skip_s / config.period_s))
            for name in ESTIMATORS:
                v = estimate(config, encoder, strain_adc, name, observer_hz)
                rows.append({"case": case.name, "figure": case.figure, "encoder_bits": bits, "estimator": name,
                             **score(v[skip:], true_v[skip:])})
    return rows


def table(rows: list[dict]) -> str:
    """Markdown table: one line per case and encoder, rel. RMS error / correlation per estimator."""
    head = "| setup | encoder | " + " | ".join(f"{e} rel. RMS err / corr" for e in ESTIMATORS) + " | true RMS [rad/s] |"
    lines = [head, "|" + "---|" * (3 + len(ESTIMATORS))]
    keyed = {(r["case"], r["encoder_bits"], r["estimator"]): r for r in rows}
    for case in dict.fromkeys(r["case"] for r in rows):
        for bits in ENCODER_BITS:
            cells = [f"{keyed[case, bits, e]['rel_rms_error']:.3f} / {keyed[case, bits, e]['correlation']:+.3f}" for e in ESTIMATORS]
            fig = keyed[case, bits, ESTIMATORS[0]]["figure"]
            lines.append(f"| {fig} ({case}) | {bits} bit | " + " | ".join(cells) + f" | {keyed[case, bits, ESTIMATORS[0]]['rms_true_rad_s']:.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=100.0, help="closed-loop run length [s] (the paper's: 100)")
    parser.add_argument("--skip-s", type=float, default=1.0, help="start-up left out of the scores [s]")
    parser.add_argument("--observer-hz", type=float, default=None, help="observer bandwidth [Hz] (default: the config's)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    args = parser.parse_args()
    rows = run(args.duration_s, args.skip_s, args.observer_hz)
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_estimators.json
        publish("bench_estimators", rows, indent=2)
    else:
        print(table(rows))


if __name__ == "__main__":
    main()
