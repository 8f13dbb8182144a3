"""Tip-angle prediction from strain gauges: the gains a controller uses, and the paper's Fig. 9 check.

The estimate is linear: ``tip ~ hub + sum_i g_i * strain_i``. Both the tip deflection
``tip - hub`` and every strain are linear in the modal coordinates, so ``k`` gauges can reproduce
the deflection exactly for ``k`` mode shapes. ``tip_gains`` picks the ``k`` lowest flexible modes
of the model (modal matching; with one gauge this is the first-mode ratio of tip deflection to
strain, the quasi-static gain). It is chosen over a least-squares fit to one simulated run because
it is a property of the model alone — no excitation, duration or sampling to pick — and it is
exact whenever only the lowest ``k`` modes move, so its error measures exactly what the paper's
Fig. 9 shows: the higher modes a single gauge cannot see. (On the Fig. 9 run its RMS error is
within 20 % of the run's own least-squares optimum; see ``tests/flexsim/test_gauge.py``.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsim.integrate import ZohIntegrator
from flexsim.model import Fidelity, FlexibleLinkModel, build_model
from flexsim.params import BeamParams

NEGATIVE_PULSE_S = 5.0
"""Start of the negative torque pulse in the Fig. 9 run [s] (the positive one starts at 0)."""

_CONDITION_LIMIT = 1e10
"""Largest condition number of the gauge-by-mode strain matrix accepted by ``tip_gains``."""


def _strain_indices(model: FlexibleLinkModel) -> list[int]:
    """Output rows of the strain gauges, in gauge order."""
    return [i for i, name in enumerate(model.ss.output_names) if name.startswith("strain_")]


def tip_gains(model: FlexibleLinkModel) -> np.ndarray:
    """Gains ``g`` [rad per unit strain], one per gauge: ``tip ~ hub + sum_i g_i strain_i``.

    Matches the ``k`` lowest flexible modes exactly (``k`` = number of gauges). ``ValueError``
    when the model has fewer flexible modes than gauges, or the gauges cannot tell the modes apart
    (e.g. a gauge at the free end, where the curvature is zero).
    """
    ss = model.ss
    size = ss.n_states // 2
    strain_rows = ss.c[_strain_indices(model), :size]
    deflection_row = ss.c[ss.output_index("tip_angle_rad"), :size] - ss.c[ss.output_index("hub_angle_rad"), :size]
    gauges = strain_rows.shape[0]
    if gauges > size - 1:
        raise ValueError(f"tip_gains: {gauges} gauges but only {size - 1} flexible modes; allowed gauges <= modes")
    eigenvalues, shapes = np.linalg.eig(-ss.a[size:, :size])  # omega^2 and mode shapes in q
    order = np.argsort(eigenvalues.real)
    lowest = shapes.real[:, order[1 : 1 + gauges]]  # order[0] is the rigid-body mode (omega = 0)
    strain_by_mode = strain_rows @ lowest
    if np.linalg.cond(strain_by_mode) > _CONDITION_LIMIT:
        raise ValueError(
            f"tip_gains: gauges at xi = {model.gauge_xi} cannot distinguish the lowest {gauges} modes "
            f"(condition number {np.linalg.cond(strain_by_mode):.3g} > {_CONDITION_LIMIT:.0e}); move a gauge"
        )
    return np.linalg.solve(strain_by_mode.T, deflection_row @ lowest)


@dataclass(frozen=True)
class GaugePrediction:
    """The Fig. 9 run: true tip angle vs the gauge estimate (angles in rad, time in s).

    gains: ``tip_gains`` of the model [rad per unit strain]. deflection_rms_rad: RMS of the true
    ``tip - hub`` deflection, the scale against which the errors are judged.
    """

    time_s: np.ndarray
    tip_true_rad: np.ndarray
    tip_predicted_rad: np.ndarray
    rms_error_rad: float
    max_error_rad: float
    deflection_rms_rad: float
    gains: np.ndarray


def pulse_torques_nm(duration_s: float, sample_period_s: float, pulse_torque_nm: float, pulse_width_s: float) -> np.ndarray:
    """Per-sample torque [N*m]: ``+pulse_torque_nm`` from 0 and ``-pulse_torque_nm`` from 5 s, each ``pulse_width_s`` long."""
    time_s = np.arange(round(duration_s / sample_period_s)) * sample_period_s
    torques = np.zeros_like(time_s)
    torques[time_s < pulse_width_s - 1e-12] = pulse_torque_nm
    torques[(time_s >= NEGATIVE_PULSE_S - 1e-12) & (time_s < NEGATIVE_PULSE_S + pulse_width_s - 1e-12)] = -pulse_torque_nm
    return torques


def gauge_prediction(
    params: BeamParams,
    gauge_xi: tuple[float, ...] = (0.05,),
    fidelity: Fidelity = "exact",
    duration_s: float = 10.0,
    pulse_torque_nm: float = 0.1,
    pulse_width_s: float = 0.1,
    sample_period_s: float = 0.001,
) -> GaugePrediction:
    """Open-loop Fig. 9 run of ``params`` from rest and the gauge estimate of the tip angle.

    A ``pulse_torque_nm`` [N*m] pulse of ``pulse_width_s`` [s] at t = 0 and its negative at
    t = 5 s; exact (ZOH) integration sampled every ``sample_period_s`` [s] for ``duration_s`` [s].
    """
    if not 0.0 < pulse_width_s <= 1.0:
        raise ValueError(f"gauge_prediction: pulse_width_s = {pulse_width_s!r} is out of range; allowed 0 < pulse_width_s <= 1")
    shortest_s = NEGATIVE_PULSE_S + pulse_width_s
    if not shortest_s < duration_s <= 600.0:
        raise ValueError(f"gauge_prediction: duration_s = {duration_s!r} is out of range; allowed {shortest_s} < duration_s <= 600")
    model = build_model(params, fidelity=fidelity, gauge_xi=gauge_xi)
    gains = tip_gains(model)
    integrator = ZohIntegrator(model.ss, sample_period_s)
    states = integrator.simulate(np.zeros(model.ss.n_states), pulse_torques_nm(duration_s, sample_period_s, pulse_torque_nm, pulse_width_s))
    outputs = states @ model.ss.c.T
    hub = outputs[:, model.ss.output_index("hub_angle_rad")]
    tip = outputs[:, model.ss.output_index("tip_angle_rad")]
    predicted = hub + outputs[:, _strain_indices(model)] @ gains
    error = predicted - tip
    return GaugePrediction(
        time_s=np.arange(len(tip)) * sample_period_s,
        tip_true_rad=tip,
        tip_predicted_rad=predicted,
        rms_error_rad=float(np.sqrt(np.mean(error**2))),
        max_error_rad=float(np.max(np.abs(error))),
        deflection_rms_rad=float(np.sqrt(np.mean((tip - hub) ** 2))),
        gains=gains,
    )
