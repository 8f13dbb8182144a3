"""Build a controller by name: the ANN in float or fixed point, its compiled C, or the baseline."""

from __future__ import annotations

import dataclasses

from firmware_model.baseline import BaselineController
from firmware_model.c_controller import CController
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Controller
from firmware_model.weights import Weights
from hil.core.baseline_design import design_baseline_gains
from hil.core.plant import Plant

CONTROLLER_KINDS = ("fixed", "float", "baseline", "c")


def build_controller(kind: str, config: ControllerConfig, plant: Plant, weights: Weights | None = None) -> Controller:
    """A fresh controller of ``kind`` for ``plant``.

    The baseline's gains are designed on the plant model, with the filtered velocity estimator.
    """
    if kind == "float":
        return FloatController(config, weights)
    if kind == "fixed":
        return FixedController(config, weights)
    if kind == "c":
        return CController(config, weights)
    if kind == "baseline":
        # A fixed law cannot move the Tustin estimator's pole at z = -1: the baseline filters.
        config = dataclasses.replace(config, velocity_estimator="filtered")
        gains = design_baseline_gains(plant.model, config, plant.gauges[0].counts_per_strain)
        return BaselineController(config, gains)
    raise ValueError(f"controller = {kind!r} is not allowed; choose one of {', '.join(CONTROLLER_KINDS)}")
