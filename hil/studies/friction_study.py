"""Does the learned loop stick or limit-cycle on a hub with dry friction, and what does the compensation change?

One run: the shipped tuned settings of a length on a plant whose hub has the realistic bench's dry friction
(``flexsim.bench.realistic_bench``: Coulomb 3 % of the torque limit, static 1.3 x that, Stribeck velocity
0.05 rad/s), the fixed-point controller from its tuned initial weights, the default square reference; the
compensation off, or on with the bench's friction times ``scale`` (1: the true friction; 0.8 / 1.2: the
model 20 % low / high), the error deadband of ``friction_comp.compensation_for`` (8 encoder counts) and the
default velocity deadband; the beam has ``MODAL_DAMPING`` per mode. Per step the settled half of the dwell (the last half
of each half period of the square) is scored:

- ``offset_rad``: mean tip error there (a hub that sticks short of the reference);
- ``hub_p2p_rad``: hub peak-to-peak there: the limit-cycle criterion — a hub that still moves back and
  forth in the settled half of every one of the last ``LAST_STEPS`` steps, by more than
  ``LIMIT_CYCLE_HUB_P2P`` of the step, is limit-cycling (stick-slip hunting);
- ``tip_p2p_rad``: tip peak-to-peak there (the beam ringing on a stuck hub, or the hunting).

``benchmarks/bench_friction_comp.py`` prints the table (docs/controller.md "Friction compensation").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from firmware_model.friction_comp import compensation_for
from flexsim.bench import realistic_bench
from hil.core.plant import PlantConfig
from hil.core.reference import parse_reference
from hil.core.settings import SimSettings
from hil.core.tuning_table import with_tuned
from hil.studies.simulate import simulate

LAST_STEPS = 3
"""Steps scored at the end of a run (the verdict's three)."""
LIMIT_CYCLE_HUB_P2P = 0.005
"""Hub peak-to-peak in the settled half of the dwell, as a fraction of the step, above which the hub is hunting
(0.5 %: 2.5 mrad, 6.5 counts of the 14-bit encoder, on a 0.5-rad step)."""
MODAL_DAMPING = 0.005
"""Modal damping of the study's beam per mode [-] (the identification's guess; a real beam has some: on an undamped
one the ringing left on a stuck hub never decays, and the dwell's peak-to-peak fails whatever the hub does)."""
SCALES = (None, 0.8, 1.0, 1.2)
"""The cases of the study: compensation off (None), and on with the bench's friction times 0.8, 1.0, 1.2."""


@dataclass(frozen=True)
class FrictionRun:
    """One run's figures over its last ``LAST_STEPS`` steps (settled halves of the dwells).

    length_m: beam length [m]. scale: the compensation's friction / the plant's (None: off).
    offset_rad: largest |mean tip error| [rad]. hub_p2p_rad: smallest hub peak-to-peak [rad] (the hub hunts in
    every one of the steps by at least this). tip_p2p_rad: largest tip peak-to-peak [rad].
    step_rad: the reference step [rad]. converged: the run's verdict.
    """

    length_m: float
    scale: float | None
    offset_rad: float
    hub_p2p_rad: float
    tip_p2p_rad: float
    step_rad: float
    converged: bool | None

    @property
    def limit_cycle(self) -> bool:
        """The hub hunts in every one of the last steps (``LIMIT_CYCLE_HUB_P2P`` of the step)."""
        return self.hub_p2p_rad > LIMIT_CYCLE_HUB_P2P * self.step_rad


def bench_settings(length_m: float, scale: float | None, duration_s: float, controller: str = "fixed",
                   modal_damping: float = MODAL_DAMPING) -> SimSettings:
    """The run of the study: tuned settings of ``length_m`` on the bench's hub friction and a beam of ``modal_damping``
    per mode, compensation off (``scale`` None) or at ``scale`` times the true friction with the error deadband of
    ``friction_comp.compensation_for`` (8 encoder counts)."""
    preset = realistic_bench(PlantConfig.torque_limit_nm)
    beam = dataclasses.replace(PlantConfig().beam, length_m=length_m, modal_damping=modal_damping)
    plant = PlantConfig(beam=preset.beam(beam))
    plant, gains, _ = with_tuned(plant, {})
    if scale is not None:
        gains = gains | {"friction_compensation": compensation_for(
            scale * preset.coulomb_friction_nm, scale * preset.static_friction_nm, preset.stribeck_velocity_rad_s,
            plant.encoder_counts_per_rev)}
    return SimSettings(plant=plant, controller=controller, controller_settings=gains, duration_s=duration_s)


def friction_run(length_m: float, scale: float | None, duration_s: float, controller: str = "fixed",
                 modal_damping: float = MODAL_DAMPING) -> FrictionRun:
    """Simulate ``bench_settings`` and score its last steps."""
    settings = bench_settings(length_m, scale, duration_s, controller, modal_damping)
    result = simulate(settings)
    reference = parse_reference(settings.reference)
    tr = result.trajectory
    t, tip, hub, ref = (tr.array(name) for name in ("time_s", "tip_rad", "hub_rad", "reference_rad"))
    half = reference.period_s / 2.0
    steps = int(t[-1] // half + 1e-9)
    offsets, hub_p2p, tip_p2p = [], [], []
    for k in range(steps - LAST_STEPS, steps):
        settled = (t >= k * half + half / 2.0) & (t < (k + 1) * half)
        offsets.append(abs(float(np.mean(tip[settled] - ref[settled]))))
        hub_p2p.append(float(np.ptp(hub[settled])))
        tip_p2p.append(float(np.ptp(tip[settled])))
    return FrictionRun(length_m, scale, max(offsets), min(hub_p2p), max(tip_p2p), reference.step_amplitude_rad,
                       result.metrics.converged)
