"""N closed loops advanced together: the float ANN closed loop of ``ClosedLoop`` as array operations.

``BatchedLoop`` runs N configurations (``BatchMember``: plant matrices, this member's strain gauges
with their noise streams, ``ControllerConfig``, initial weights) against one reference for one
duration. Every stage of a control period is one numpy operation over the batch — plant outputs,
encoder and ADC quantisation, the sensor front end and the three velocity estimators, the motion
envelope, dJ/dtau, backprop and the weight update, the 9-H-1 forward pass, Q15 quantisation, the
actuator's torque limit and the integrator's ``phi x + gamma u`` — with per-member coefficients.

Each member keeps exactly the operation order of the one-run loop (``ClosedLoop`` with a
``FloatController``): products and sums in the same order, matrix-vector products through
``np.matmul`` on stacked per-member matrices (one BLAS call per member, the same call
``phi @ x`` makes), the output ``tanh`` with ``math.tanh``. Nothing reduces across the batch, so a
member's trajectory is bit-identical whatever the batch size or the worker that runs it, and equal
to its one-run loop (``tests/studies/test_batched.py``).

Supported: the float controller (paper and extended cost, the Tustin, filtered and observer
velocity estimators, gauge or true tip, learning on or off, the motion envelope), RK4 or exact ZOH,
ideal or realistic strain gauges (noise drawn from each gauge's own stream,
``StrainGauge.draw_noise_v``). Not supported (``ValueError``): sensor or actuator faults, an actuator
with lag, resolution or delay, other controllers. The weight CRC-32 guard of ``FloatController`` is
not modelled: nothing but the learning rule writes the weights here.

A member whose hub angle leaves +-1e6 rad or whose strain leaves +-1 (where the one-run loop's
sensors raise ``ValueError``) is *frozen*: flagged, its state and weights zeroed, its torque held at
zero, its samples reported as NaN from then on — it cannot poison the batch (nothing crosses
members) nor slow it with non-finite arithmetic.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.config import NETWORK_INPUTS, ControllerConfig
from firmware_model.weights import Weights, initial_weights
from flexsim.sensors import StrainGauge
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig, plant_gauges
from hil.core.reference import Reference, parse_reference
from hil.core.metrics import RunMetrics
from hil.core.settings import SimSettings, verdict_basis
from hil.studies.batched_metrics import StreamingMetrics

Q15_ONE = 32768.0
HUB_RANGE_RAD = 1e6
"""|hub angle| beyond which the encoder model raises (``HubEncoder.read``): the member is frozen."""
STRAIN_RANGE = 1.0
"""|strain| beyond which the gauge model raises (``StrainGauge.read``): the member is frozen."""
NOISE_BLOCK_PERIODS = 512
"""Sensor noise is drawn this many periods ahead, per gauge, from the gauge's own stream."""
ESTIMATOR_CODES = {"tustin": 0, "filtered": 1, "observer": 2}


@dataclass(frozen=True)
class BatchMember:
    """One configuration of a batch: ``plant`` (model and integrator; its own sensors are not read),
    ``gauges`` (this member's strain gauges, whose noise streams it uses), ``config``, initial ``weights``."""

    plant: Plant
    gauges: tuple[StrainGauge, ...]
    config: ControllerConfig
    weights: Weights


@functools.lru_cache(maxsize=64)
def _template_plant(config: PlantConfig) -> Plant:
    """A plant for ``config`` with seed 0: model and integrator depend on everything but the seed."""
    return Plant(config)


def member_of(settings: SimSettings) -> BatchMember:
    """The batch member for ``settings`` (as ``hil.core.settings.prepare`` builds the one-run loop).

    ``ValueError`` naming the setting when the batched loop does not model it.
    """
    plant_config = settings.plant
    if settings.controller != "float":
        raise ValueError(f"SimSettings.controller = {settings.controller!r}: the batched loop runs the float ANN only")
    for name in ("encoder_faults", "strain_faults", "actuator_faults"):
        if getattr(plant_config, name):
            raise ValueError(f"PlantConfig.{name} is set: the batched loop models no faults")
    for name in ("actuator_lag_s", "actuator_resolution_nm", "actuator_delay_periods"):
        if getattr(plant_config, name) != 0:
            raise ValueError(f"PlantConfig.{name} = {getattr(plant_config, name)!r}: the batched loop models an ideal actuator (0)")
    plant = _template_plant(dataclasses.replace(plant_config, seed=0))
    config = controller_config_for(plant, **settings.controller_settings)
    weights = initial_weights(config) if settings.weights_path is None else Weights.load(settings.weights_path)
    if weights.hidden_units != config.hidden_units:
        raise ValueError(f"SimSettings.weights_path = {settings.weights_path!r} has {weights.hidden_units} hidden units; "
                         f"ControllerConfig.hidden_units = {config.hidden_units}")
    return BatchMember(plant, plant_gauges(plant_config), config, weights)


@dataclass
class BatchedTrajectory:
    """What a batched run records on request: one row per period, one column per member.

    time_s, reference_rad: (K,); tip_rad, hub_rad, applied_torque_nm: (K, N); torque_q15,
    encoder_counts: (K, N) integers as float64; strain_adc: (K, N, gauges).
    """

    time_s: np.ndarray
    reference_rad: np.ndarray
    tip_rad: np.ndarray
    hub_rad: np.ndarray
    torque_q15: np.ndarray
    applied_torque_nm: np.ndarray
    encoder_counts: np.ndarray
    strain_adc: np.ndarray


def _stack(values: Sequence[float]) -> np.ndarray:
    return np.array(values, dtype=np.float64)


class BatchedLoop:
    """N float-ANN closed loops against one reference (``run`` for a duration; see the module docstring).

    After ``run``: ``frozen`` (N,) bool,
    ``frozen_at_s`` (N,) [s] (NaN when not frozen), ``faulted`` (N,) the controller latched
    FAULT(ENVELOPE), ``trajectory`` when ``record`` was set, ``w_hidden`` / ``w_output`` the
    learned weights.
    """

    def __init__(self, members: Sequence[BatchMember], reference: Reference | str, record: bool = False) -> None:
        if not members:
            raise ValueError("BatchedLoop: no members")
        self.members = tuple(members)
        self.reference = parse_reference(reference) if isinstance(reference, str) else reference
        self.record = record
        first = self.members[0]
        self.period_s = first.plant.config.period_s
        self.gauge_count = first.config.gauge_count
        self.hidden_units = first.config.hidden_units
        self.n_states = first.plant.model.ss.n_states
        for i, m in enumerate(self.members):
            for what, value, expected in (("period_s", m.plant.config.period_s, self.period_s),
                                          ("gauges", m.config.gauge_count, self.gauge_count),
                                          ("hidden_units", m.config.hidden_units, self.hidden_units),
                                          ("states", m.plant.model.ss.n_states, self.n_states)):
                if value != expected:
                    raise ValueError(f"BatchedLoop: member {i} has {what} = {value!r}; the batch has {expected!r}")
            if m.config.period_s != self.period_s:
                raise ValueError(f"BatchedLoop: member {i} ControllerConfig.period_s differs from its plant's")
        self._build_plant()
        self._build_controller()
        self.trajectory: BatchedTrajectory | None = None
        self.metrics: StreamingMetrics | None = None

    # -- construction -------------------------------------------------------------------------
    def _build_plant(self) -> None:
        ms = self.members
        n = len(ms)
        ss_rows = []
        for m in ms:
            ss = m.plant.model.ss
            ss_rows.append((ss.c[ss.output_index("hub_angle_rad")], ss.c[ss.output_index("tip_angle_rad")],
                            ss.c[[ss.output_index(f"strain_{i}") for i in range(self.gauge_count)]]))
        self.phi = np.array([m.plant.integrator.phi for m in ms])
        self.gamma = np.array([m.plant.integrator.gamma for m in ms])
        self.hub_row = np.array([r[0] for r in ss_rows])[:, None, :].copy()
        self.tip_row = np.array([r[1] for r in ss_rows])[:, None, :].copy()
        self.strain_rows = np.array([r[2] for r in ss_rows])
        self._x_buffers = (np.zeros((n, self.n_states, 1)), np.zeros((n, self.n_states, 1)))
        self.x = self._x_buffers[0][:, :, 0]
        self.encoder_rad_per_count = _stack([2.0 * math.pi / m.plant.config.encoder_counts_per_rev for m in ms])
        self.plant_limit_nm = _stack([float(m.plant.config.torque_limit_nm) for m in ms])
        g = [[gauge for gauge in m.gauges] for m in ms]
        self.bridge_v_per_strain = np.array([[gg.excitation_v * gg.gauge_factor for gg in row] for row in g])
        self.amp_gain = np.array([[gg.amplifier_gain for gg in row] for row in g])
        self.amp_offset_v = np.array([[gg.amplifier_offset_v for gg in row] for row in g])
        self.lsb_v = np.array([[gg.lsb_v for gg in row] for row in g])
        self.code_min = np.array([[float(gg.code_min) for gg in row] for row in g])
        self.code_max = np.array([[float(gg.code_max) for gg in row] for row in g])
        self.noisy = any(gg.noise_std_v > 0.0 for row in g for gg in row)

    def _build_controller(self) -> None:
        cs = [m.config for m in self.members]
        n = len(cs)
        self.cpr = _stack([float(c.encoder_counts_per_rev) for c in cs])
        self.rad_per_count = _stack([c.rad_per_count for c in cs])
        self.offsets = np.array([[float(o) for o in c.strain_offset_counts] for c in cs])
        self.tip_gains = np.array([list(c.tip_gain_rad_per_count) for c in cs])
        self.truth_tip = np.array([c.tip_source == "truth" for c in cs])
        self.extended = np.array([c.extended_cost for c in cs])
        self.blend = _stack([c.tip_blend for c in cs])
        self.one_minus_blend = _stack([1.0 - c.tip_blend for c in cs])
        self.q_c2b = _stack([-c.q * c.c2b for c in cs])
        self.r = _stack([c.r for c in cs])
        self.s_c1b = _stack([c.velocity_gain * c.s * c.c1b for c in cs])
        self.w_c3b = _stack([c.strain_rate_weight * c.c3b for c in cs])
        self.limit_nm = _stack([c.torque_limit_nm for c in cs])
        self.learning_rate = _stack([c.learning_rate for c in cs])
        self.learning_enabled = np.array([c.learning_enabled for c in cs])
        self.scales = np.array([[c.velocity_scale_rad_s, c.strain_scale_counts, c.strain_rate_scale_counts_s,
                                 c.error_scale_rad] for c in cs])
        self.env_angle = _stack([c.envelope_hub_angle_rad for c in cs])
        self.env_velocity = _stack([c.envelope_hub_velocity_rad_s for c in cs])
        self.env_strain = _stack([float(c.envelope_strain_counts) for c in cs])
        self.estimator = np.array([ESTIMATOR_CODES[c.velocity_estimator] for c in cs])
        r = [math.exp(-2.0 * math.pi * c.velocity_observer_hz * c.period_s) for c in cs]
        self.obs_g1 = _stack([2.0 * (1.0 - ri) for ri in r])
        self.obs_g2_over_t = _stack([(1.0 - ri) ** 2 / c.period_s for ri, c in zip(r, cs)])
        self.filter_alpha = _stack([1.0 - math.exp(-2.0 * math.pi * c.velocity_filter_hz * c.period_s) for c in cs])
        h = self.hidden_units
        self.w_hidden = np.array([m.weights.hidden for m in self.members])
        self.w_output = np.array([m.weights.output for m in self.members])
        self.x_in = np.zeros((n, NETWORK_INPUTS + 1))
        self.x_in[:, NETWORK_INPUTS] = 1.0
        self.x_prev = self.x_in.copy()
        self.h_aug = np.zeros((n, h + 1))
        self.h_aug[:, h] = 1.0
        self.h_prev = self.h_aug.copy()
        self.o_prev = np.zeros(n)
        self.tau_prev_nm = np.zeros(n)
        self.faulted = np.zeros(n, dtype=bool)
        self.prev_ran = np.zeros(n, dtype=bool)
        self.frozen = np.zeros(n, dtype=bool)
        self.frozen_at_s = np.full(n, np.nan)
        # estimator states (docs/controller.md step 2), all three kept for every member
        self.tustin_state = np.zeros(n)
        self.obs_position = np.zeros(n)
        self.obs_velocity = np.zeros(n)
        self.filt_previous = np.zeros(n)
        self.filt_velocity = np.zeros(n)
        self.strain_previous = np.zeros(n)
        self._estimators = {c.velocity_estimator for c in cs}
        self._any_extended = bool(self.extended.any())
        self._any_truth_tip = bool(self.truth_tip.any())
        # work arrays of the matrix products and the weight update (allocated once)
        self._w_hidden_flat = self.w_hidden.reshape(n, -1)
        self._grad_hidden = np.empty_like(self.w_hidden)
        self._pre_out = np.empty((n, h, 1))
        self._dot_out = np.empty((n, 1, 1))
        self._hub_out = np.empty((n, 1, 1))
        self._tip_out = np.empty((n, 1, 1))
        self._strain_out = np.empty((n, self.gauge_count, 1))

    # -- running ---------------------------------------------------------------------------------
    def run(self, duration_s: float, on_step: Callable[[int, int], None] | None = None) -> list[RunMetrics]:
        """Enable every controller, run ``duration_s`` [s] (as ``ClosedLoop.run``) and give each member's verdict.

        The verdict is ``run_metrics`` of the true tip against the reference and the applied torque
        (as ``simulate``), streamed (``StreamingMetrics``); ``on_step(k, total)`` reports progress.
        """
        if not 0.0 < duration_s <= 1e5:
            raise ValueError(f"duration_s = {duration_s!r} is out of range; allowed 0 < duration_s <= 1e5")
        total = round(duration_s / self.period_s)
        time_s = np.array([k * self.period_s for k in range(total)])
        reference_rad = np.array([self.reference.angle_rad(t) for t in time_s])
        n = len(self.members)
        if self.record:
            self.trajectory = BatchedTrajectory(
                time_s, reference_rad, *(np.empty((total, n)) for _ in range(5)),
                np.empty((total, n, self.gauge_count)))
        self.metrics = StreamingMetrics(time_s, reference_rad, [verdict_basis(m.plant) for m in self.members])
        noise = np.zeros((n, self.gauge_count, 0))
        for k in range(total):
            if k % NOISE_BLOCK_PERIODS == 0 and self.noisy:
                noise = self._draw_noise(min(NOISE_BLOCK_PERIODS, total - k))
            self._step(k, float(time_s[k]), float(reference_rad[k]),
                       noise[:, :, k % NOISE_BLOCK_PERIODS] if self.noisy else None)
            if on_step is not None:
                on_step(k + 1, total)
        return self.metrics.results()

    def _draw_noise(self, count: int) -> np.ndarray:
        """(N, gauges, count) input-referred noise [V], each gauge from its own stream."""
        return np.array([[g.draw_noise_v(count) for g in m.gauges] for m in self.members])

    def _freeze(self, bad: np.ndarray, time_s: float) -> None:
        """Freeze the members ``bad`` (see the module docstring)."""
        self.frozen |= bad
        self.frozen_at_s[bad] = time_s
        self.faulted |= bad
        for array in (self.x, self.w_hidden, self.w_output, self.x_prev, self.h_prev, self.o_prev, self.tau_prev_nm,
                      self.tustin_state, self.obs_position, self.obs_velocity, self.filt_previous,
                      self.filt_velocity, self.strain_previous):
            array[bad] = 0.0

    def _step(self, k: int, time_s: float, reference_rad: float, noise_v: np.ndarray | None) -> None:
        """One control period for every member (``ClosedLoop.step`` with ``FloatController.step``)."""
        x3 = self.x[:, :, None]
        # plant.sample(): truth and sensors
        hub = np.matmul(self.hub_row, x3, out=self._hub_out)[:, 0, 0]
        tip = np.matmul(self.tip_row, x3, out=self._tip_out)[:, 0, 0]
        strain = np.matmul(self.strain_rows, x3, out=self._strain_out)[:, :, 0]
        if not (np.max(np.abs(hub)) <= HUB_RANGE_RAD and np.max(np.abs(strain)) <= STRAIN_RANGE):
            bad = ~(np.abs(hub) <= HUB_RANGE_RAD) | ~np.all(np.abs(strain) <= STRAIN_RANGE, axis=1)
            self._freeze(bad, time_s)
            hub[bad] = tip[bad] = strain[bad] = 0.0
        encoder = np.floor(hub / self.encoder_rad_per_count)
        bridge_v = self.bridge_v_per_strain * strain / 4.0
        if noise_v is not None:
            bridge_v += noise_v
        adc = np.floor((self.amp_gain * bridge_v + self.amp_offset_v) / self.lsb_v + 0.5)
        np.maximum(adc, self.code_min, out=adc)
        np.minimum(adc, self.code_max, out=adc)
        setpoint = np.floor(reference_rad * self.cpr / (2.0 * math.pi) + 0.5)
        # controller.step(): front end (steps 1-3)
        hub_c = encoder * self.rad_per_count
        strains = adc - self.offsets
        strain0 = strains[:, 0].copy()
        tip_c = hub_c
        for i in range(self.gauge_count):
            tip_c = tip_c + self.tip_gains[:, i] * strains[:, i]
        if self._any_truth_tip:
            truth = np.floor(tip * self.cpr / (2.0 * math.pi) + 0.5) * self.rad_per_count
            tip_c = np.where(self.truth_tip, truth, tip_c)
        desired = setpoint * self.rad_per_count
        e_tip = desired - tip_c
        v_hub = self._velocity(k, hub_c)
        strain_rate = np.zeros_like(hub_c) if k == 0 else (strain0 - self.strain_previous) / self.period_s
        self.strain_previous = strain0
        outside = np.abs(hub_c) > self.env_angle
        outside |= np.abs(v_hub) > self.env_velocity
        outside |= np.any(np.abs(strains) > self.env_strain[:, None], axis=1)
        self.faulted |= outside
        run = ~self.faulted
        learn = run & self.prev_ran & self.learning_enabled
        if learn.any():
            self._learn(learn, e_tip, desired - hub_c, v_hub, strain_rate)
        # step 5: inputs; forward pass
        xin = self.x_in
        raw = (np.sin(desired), np.cos(desired), np.sin(hub_c), np.cos(hub_c), v_hub / self.scales[:, 0],
               strain0 / self.scales[:, 1], strain_rate / self.scales[:, 2], e_tip / self.scales[:, 3],
               self.tau_prev_nm / self.limit_nm)
        for i, value in enumerate(raw):
            xin[:, i] = value
        inputs = xin[:, :NETWORK_INPUTS]
        np.clip(inputs, -1.0, 1.0, out=inputs)
        h = self.hidden_units
        self.h_aug[:, :h] = np.tanh(np.matmul(self.w_hidden, xin[:, :, None], out=self._pre_out)[:, :, 0])
        dot = np.matmul(self.w_output[:, None, :], self.h_aug[:, :, None], out=self._dot_out)[:, 0, 0]
        o = np.fromiter(map(math.tanh, dot.tolist()), float, count=len(dot))  # math.tanh, as FloatController
        q15 = np.floor(o * Q15_ONE + 0.5)
        np.maximum(q15, -Q15_ONE, out=q15)
        np.minimum(q15, Q15_ONE - 1.0, out=q15)
        if not run.all():
            q15[~run] = 0.0
        self.tau_prev_nm = q15 / Q15_ONE * self.limit_nm
        self.prev_ran = run
        self.x_in, self.x_prev = self.x_prev, self.x_in
        self.h_aug, self.h_prev = self.h_prev, self.h_aug
        self.o_prev = o
        # torque -> actuator (ideal: the limit) -> integrator
        applied = q15 / Q15_ONE * self.plant_limit_nm
        np.maximum(applied, -self.plant_limit_nm, out=applied)
        np.minimum(applied, self.plant_limit_nm, out=applied)
        self._x_buffers = self._x_buffers[::-1]
        x_next = np.matmul(self.phi, x3, out=self._x_buffers[0])[:, :, 0]
        x_next += self.gamma * applied[:, None]
        self.x = x_next
        tip_seen = np.where(self.frozen, np.nan, tip) if self.frozen.any() else tip
        self.metrics.add(k, tip_seen, applied)
        if self.trajectory is not None:
            t = self.trajectory
            t.tip_rad[k], t.hub_rad[k], t.torque_q15[k], t.applied_torque_nm[k] = tip_seen, hub, q15, applied
            t.encoder_counts[k], t.strain_adc[k] = encoder, adc

    def _velocity(self, k: int, hub: np.ndarray) -> np.ndarray:
        """Hub-velocity estimate [rad/s] of each member's estimator (``firmware_model.estimators``)."""
        t = self.period_s
        estimates = {}
        if "tustin" in self._estimators:  # Eq. 5
            two_over_t = 2.0 / t
            x_t = hub / t if k == 0 else self.tustin_state
            self.tustin_state = -x_t + two_over_t * hub
            estimates["tustin"] = -2.0 * x_t + two_over_t * hub
        if "filtered" in self._estimators:  # backward difference, first-order low-pass
            raw = np.zeros_like(hub) if k == 0 else (hub - self.filt_previous) / t
            self.filt_previous = hub
            self.filt_velocity = self.filt_velocity + self.filter_alpha * (raw - self.filt_velocity)
            estimates["filtered"] = self.filt_velocity
        if "observer" in self._estimators:  # tracking observer
            if k == 0:
                self.obs_position = hub.copy()
            e = hub - self.obs_position
            self.obs_position = self.obs_position + (t * self.obs_velocity + self.obs_g1 * e)
            self.obs_velocity = self.obs_velocity + self.obs_g2_over_t * e
            estimates["observer"] = self.obs_velocity
        if len(estimates) == 1:
            return next(iter(estimates.values()))
        v = np.empty_like(hub)
        for name, estimate in estimates.items():
            np.copyto(v, estimate, where=self.estimator == ESTIMATOR_CODES[name])
        return v

    def _learn(self, learn: np.ndarray, e_tip: np.ndarray, e_hub: np.ndarray, v_hub: np.ndarray,
               strain_rate: np.ndarray) -> None:
        """Eq. 9 and one backprop step on the previous step's inputs, for the members ``learn``."""
        e = np.where(self.extended, self.blend * e_tip + self.one_minus_blend * e_hub, e_tip)
        dj = self.q_c2b * e + self.r * self.tau_prev_nm + self.s_c1b * v_hub
        if self._any_extended:
            dj = np.where(self.extended, dj + self.w_c3b * (strain_rate / self.scales[:, 2]), dj)
        o = self.o_prev
        d_o = dj * self.limit_nm * (1.0 - o * o)
        if not learn.all():
            d_o[~learn] = 0.0
        h = self.hidden_units
        hidden = self.h_prev[:, :h]
        delta = hidden * hidden
        np.subtract(1.0, delta, out=delta)
        delta *= self.w_output[:, :h]
        delta *= d_o[:, None]
        grad_output = self.h_prev * d_o[:, None]
        grad = self._grad_hidden
        np.multiply(delta[:, :, None], self.x_prev[:, None, :], out=grad)
        flat = grad.reshape(len(learn), -1)
        flat *= self.learning_rate[:, None]
        self._w_hidden_flat -= flat
        grad_output *= self.learning_rate[:, None]
        self.w_output -= grad_output
