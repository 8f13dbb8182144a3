"""Build a controller by name: the ANN in float or fixed point, its compiled C, the baseline, or the LQR
("pil", the firmware image in the emulator, is a node of its own: here its Python twin).

"lqr" is the in-process yardstick only (``hil.core.lqr``): it reads the plant's true state, so no
HIL node or replay can run it (``NODE_CONTROLLER_KINDS``). "observer-lqr" is the same gain on a Kalman estimate
from the encoder and the gauges (``hil.core.observer_lqr``), in process too: its design needs the plant model.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np

from firmware_model.baseline import BaselineController
from firmware_model.c_controller import CController, host_library
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Controller
from firmware_model.weights import Weights
from hil.core.baseline_design import design_baseline_gains
from hil.core.errors import ConfigError
from hil.core.lqr import LqrController, best_lqr_weight, lqr_gain
from hil.core.observer_lqr import observer_lqr_for
from hil.core.plant import Plant

NODE_CONTROLLER_KINDS = ("fixed", "float", "baseline", "c")
"""Controllers that run on sensor frames alone (HIL nodes, replay)."""
CONTROLLER_KINDS = NODE_CONTROLLER_KINDS + ("lqr", "observer-lqr")
MODEL_CONTROLLER_KINDS = ("baseline", "lqr", "observer-lqr")
"""Controllers without network weights."""
PIL_KIND = "pil"
"""The linked firmware image in the emulator as the controller node (``hil.nodes.pil_node``): HIL runs only. A
process that needs the controller object of a pil run (the plant's commissioning, the run configuration) gets
the image's bit-exact Python twin, ``fixed``."""
HIL_CONTROLLER_KINDS = NODE_CONTROLLER_KINDS + (PIL_KIND,)
"""Controllers a HIL run's controller node can be (``SimSettings.controller`` of a scenario)."""

FIXED_STEPS = ("auto", "c", "python")
"""How a node runs the ``fixed`` controller's step: ``c`` the compiled C (``CController``: the MCU's own code,
bit-exact with the Python model), ``python`` the Python model (``FixedController``), ``auto`` the C in a lock-step
run when a C compiler builds it (the Python model otherwise, and in real time)."""
C_BUILD_TOOLS = ("gcc", "make")
"""What ``firmware_model.c_bundle.build_host`` runs to build the C step for the host."""


def fixed_step_kind(kind: str, timing: str, step: str, config: ControllerConfig) -> tuple[str, str | None]:
    """The controller kind a node builds for a ``kind`` controller in a ``timing`` run with ``--fixed-step step``
    (``FIXED_STEPS``), and the one-line notice of an ``auto`` that fell back to the Python step (None: no notice).

    Only ``fixed`` has two steps; any other kind is returned as it is. The C step is built now for ``config``
    (``firmware_model.c_controller.host_library``: cached, a few ms once built); a forced ``c`` that cannot be
    built is a ``ConfigError``. Every logged number is the same with either step (the C is bit-exact).
    """
    if step not in FIXED_STEPS:
        raise ConfigError(f"--fixed-step {step!r} is not allowed; choose one of {', '.join(FIXED_STEPS)}")
    if kind != "fixed" or step == "python" or (step == "auto" and timing != "lockstep"):
        return kind, None
    missing = [tool for tool in C_BUILD_TOOLS if shutil.which(tool) is None]
    try:
        if missing:
            raise RuntimeError(f"{' and '.join(missing)} not found")
        host_library(config)
    except (OSError, RuntimeError) as err:
        reason = str(err).splitlines()[0]
        if step == "c":
            raise ConfigError(f"--fixed-step c: the C step cannot be built: {reason}") from err
        return kind, f"the C step cannot be built ({reason}): the Python fixed-point step runs (same numbers, slower)"
    return "c", None


def build_controller(kind: str, config: ControllerConfig, plant: Plant, weights: Weights | None = None) -> Controller:
    """A fresh controller of ``kind`` for ``plant``.

    The baseline's gains are designed on the plant model, with the filtered velocity estimator.
    The LQR's tip weight is the best of ``hil.core.lqr.best_lqr_weight`` on a 0.5 rad step.
    """
    if kind == "float":
        return FloatController(config, weights)
    if kind in ("fixed", PIL_KIND):
        return FixedController(config, weights)
    if kind == "c":
        return CController(config, weights)
    if kind == "baseline":
        # A fixed law cannot move the Tustin estimator's pole at z = -1: the baseline filters.
        config = dataclasses.replace(config, velocity_estimator="filtered")
        gains = design_baseline_gains(plant.model, config, plant.gauges[0].counts_per_strain)
        return BaselineController(config, gains)
    if kind == "lqr":
        return build_lqr(config, plant)
    if kind == "observer-lqr":
        return observer_lqr_for(config, plant, lqr_design_gain(config, plant))
    raise ValueError(f"controller = {kind!r} is not allowed; choose one of {', '.join(CONTROLLER_KINDS + (PIL_KIND,))}")


def lqr_design_gain(config: ControllerConfig, plant: Plant) -> np.ndarray:
    """The LQR gain ``K`` of ``plant``'s design model with the best tip weight on a 0.5 rad step."""
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    tip = ss.c[ss.output_index("tip_angle_rad")]
    duration_s = 40.0 if plant.config.beam.length_m > 1.4 else 20.0
    best = best_lqr_weight(phi, gamma, tip, config.torque_limit_nm, config.period_s, duration_s=duration_s)
    return lqr_gain(phi, gamma, tip, best.tip_weight)


def build_lqr(config: ControllerConfig, plant: Plant) -> LqrController:
    """The saturating full-state LQR for ``plant`` (best tip weight on a 0.5 rad step), reading ``plant.state``."""
    return LqrController(config, lqr_design_gain(config, plant), lambda: plant.state)
