"""One simulation entry point: settings in, in-process closed-loop run and its metrics out.

``simulate(SimSettings(...))`` prepares the plant, controller and reference
(``hil.core.settings.prepare``), runs the in-process closed loop against the reference and
scores the tip angle with ``hil.core.metrics.run_metrics``. The paper reproduction, the
accuracy reports and ``flexlink sim`` all go through here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.interface import Controller

from hil.core.metrics import run_metrics
from hil.core.settings import SimResult, SimSettings, prepare, verdict_basis
from hil.studies.closed_loop import ClosedLoop


def simulate(settings: SimSettings, on_step: Callable[[int, int], None] | None = None,
             controller_of: Callable[[ControllerConfig], Controller] | None = None) -> SimResult:
    """Run ``settings`` to the end; ``on_step(k, total)`` is called after each period; ``controller_of``: a controller
    of the prepared configuration instead of ``settings.controller``'s (a study's yardstick)."""
    parts = prepare(settings)
    if controller_of is not None:
        parts = dataclasses.replace(parts, controller=controller_of(parts.config))
    loop = ClosedLoop(parts.plant, parts.controller, parts.reference, encoder_zero_counts=settings.encoder_zero_counts)
    states = [parts.plant.state.copy()]

    def record(k: int, total: int) -> None:
        states.append(parts.plant.state.copy())
        if on_step is not None:
            on_step(k, total)

    trajectory = loop.run(settings.duration_s, record)
    metrics = run_metrics(
        trajectory.array("time_s"),
        trajectory.array("tip_rad"),
        trajectory.array("reference_rad"),
        trajectory.array("applied_torque_nm"),
        verdict_basis(parts.plant),
    )
    return SimResult(
        settings=settings,
        plant=parts.plant,
        controller_config=parts.config,
        controller=parts.controller,
        reference=parts.reference,
        trajectory=trajectory,
        plant_states=np.array(states[:-1]),
        metrics=metrics,
    )
