"""N closed loops advanced together: the float ANN closed loop of ``ClosedLoop`` as array operations.

``BatchedLoop`` runs N configurations (``BatchMember``: plant matrices, this member's strain gauges
with their noise streams, ``ControllerConfig``, initial weights) against one reference for one
duration. Every stage of a control period is one numpy operation over the batch — plant outputs,
encoder and ADC quantisation, the sensor front end and the three velocity estimators, the motion
envelope, dJ/dtau, backprop and the weight update, the 9-H-1 forward pass, Q15 quantisation, the
actuator's torque limit and the integrator's ``phi x + gamma u`` — with per-member coefficients.

Each member keeps exactly the operation order of the one-run loop (``ClosedLoop`` with a
``FloatController``): products and sums in the same order, the hidden layer's matrix-vector product through
``np.matmul`` on the stacked per-member weights (one BLAS ``dgemv`` per member, the call ``np.dot`` makes), the
hidden ``tanh`` with ``np.tanh`` and the output's with libm's ``tanh``, the function ``math.tanh`` calls
(``hil.studies.libm_tanh``). The other products are formed as BLAS forms them, each checked once per process
against the one-run loop's call (else one ``np.matmul`` per member): the dot products of the plant's outputs
and of the output neuron batch-last in ``ddot``'s order (``sequential_dot_is_blas``), the integrator's
``phi x`` as one ``dgemv`` per state row for the members sharing a plant matrix
(``shared_matrix_gemv_is_per_member``). Nothing reduces across the batch, so a member's trajectory is
bit-identical whatever the batch size or the worker that runs it, and equal to its one-run loop
(``tests/studies/test_batched.py``).

Layouts: what the per-member matrix products read is member-major (weights (N, H, 10), ``x_in`` (N, 10), the
state (N, n, 1)), the output matrix C stacked in the memory layout of the plant's own (its strided rows are
summed in another order); the element-wise work on the network's vectors is batch-last (inputs (10, N),
hidden activations (H + 1, N), gradients (H, 10, N): one contiguous row per entry, so each numpy
call is a few long loops rather than N short ones). The weights are updated batch-last and the hidden ones
copied member-major once a period (``_publish_weights``). Every stage writes into arrays allocated once.
The hub's sine and cosine are looked up by encoder count (``sin_cos_table``: the very ``math.sin`` /
``math.cos`` values of the one-run loop); the supervisor's weight norm is computed only when an upper
bound of it, grown at each update, nears the limit (``_grow_norm_bound``).

Supported: the float controller (paper and extended cost, the Tustin, filtered and observer
velocity estimators, gauge or true tip, learning on or off, the motion envelope), RK4 or exact ZOH,
ideal or realistic strain gauges (noise drawn from each gauge's own stream,
``StrainGauge.draw_noise_v``), the learning supervisor (``FloatSupervisor``: cost filter, weight norm,
freeze and fallback to the last good snapshot; ``supervisor_freezes`` per member — nothing corrupts
a snapshot here, so its CRC is not modelled either; not its fixed-gain fallback: ``ValueError``), plant changes
of the beam's linear fields (``PlantConfig.plant_changes``: tip mass, EI, viscous friction, modal damping; the
member's matrices rebuilt and its state carried across as ``Plant`` does, ``hil.core.plant.rebuilt``). Not supported (``ValueError``): sensor or actuator faults, an actuator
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
from firmware_model.fixed import Q15_ONE
from firmware_model.network import weight_norm
from firmware_model.supervisor import cost_alpha, snapshot_steps
from firmware_model.weights import Weights, initial_weights
from flexsim.sensors import StrainGauge
from hil.core.configure import controller_config_for
from flexsim.plant_change import PlantEvent, plant_events
from hil.core.plant import Plant, PlantConfig, change_initial_values, changed_beam, plant_gauges, rebuilt
from hil.core.reference import Reference, parse_reference
from hil.core.metrics import RunMetrics
from hil.core.settings import SimSettings, verdict_basis
from hil.studies.batched_metrics import StreamingMetrics
from hil.studies.libm_tanh import tanh_into

HUB_RANGE_RAD = 1e6
"""|hub angle| beyond which the encoder model raises (``HubEncoder.read``): the member is frozen."""
STRAIN_RANGE = 1.0
"""|strain| beyond which the gauge model raises (``StrainGauge.read``): the member is frozen."""
NOISE_BLOCK_PERIODS = 512
"""Sensor noise is drawn this many periods ahead, per gauge, from the gauge's own stream."""
ESTIMATOR_CODES = {"tustin": 0, "filtered": 1, "observer": 2}
TABLE_REACH_COUNTS = 1 << 16
"""The hub's sine and cosine are looked up for encoder counts within +-this (and the envelope's angle), computed
beyond (``_hub_sin_cos``)."""
NORM_SLACK = 1e-12
"""Relative slack of the weight-norm bound: covers the float rounding of the bound's own arithmetic and of the
norms it starts from (each a few times 1e-16 of the value)."""
NORM_DECIDED = 1e-9
"""A norm this far (relative) from its bound is decided by the vectorised norm; closer, by ``weight_norm`` itself."""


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
    if dict(settings.controller_settings).get("cost") == "full-state":
        raise ValueError("ControllerConfig.cost = 'full-state': the batched loop models the paper and extended costs only")
    for name in ("encoder_faults", "strain_faults", "actuator_faults"):
        if getattr(plant_config, name):
            raise ValueError(f"PlantConfig.{name} is set: the batched loop models no faults")
    for name in ("actuator_lag_s", "actuator_resolution_nm", "actuator_delay_periods"):
        if getattr(plant_config, name) != 0:
            raise ValueError(f"PlantConfig.{name} = {getattr(plant_config, name)!r}: the batched loop models an ideal actuator (0)")
    _refuse_bench_physics(plant_config)
    _refuse_nonlinear_changes(plant_config)
    plant = _template_plant(dataclasses.replace(plant_config, seed=0))
    config = controller_config_for(plant, **settings.controller_settings)
    weights = initial_weights(config) if settings.weights_path is None else Weights.load(settings.weights_path)
    if weights.hidden_units != config.hidden_units:
        raise ValueError(f"SimSettings.weights_path = {settings.weights_path!r} has {weights.hidden_units} hidden units; "
                         f"ControllerConfig.hidden_units = {config.hidden_units}")
    return BatchMember(plant, plant_gauges(plant_config), config, weights)


BENCH_DEFAULTS = {"torque_constant_scale": 1.0, "gauge_gain_scale": 1.0, "gauge_offset_drift_counts_s": 0.0,
                  "encoder_on_motor": False}
"""``PlantConfig`` fields of a bench's physics the batched loop does not model, at their exact defaults."""


def _refuse_bench_physics(plant_config: PlantConfig) -> None:
    """``ValueError`` naming the field when the plant has physics the batched loop leaves out: dry hub
    friction (it moves the state with the linear integrator), a torque-constant or gauge error, a motor
    encoder. Gear ratio and rotor inertia live in the model matrices and are modelled."""
    beam = plant_config.beam
    if beam.has_dry_friction:
        raise ValueError(f"BeamParams.coulomb_friction_nm = {beam.coulomb_friction_nm!r}, static_friction_nm = "
                         f"{beam.static_friction_nm!r}: the batched loop models viscous hub friction only (0)")
    for name, exact in BENCH_DEFAULTS.items():
        if getattr(plant_config, name) != exact:
            raise ValueError(f"PlantConfig.{name} = {getattr(plant_config, name)!r}: the batched loop models "
                             f"only {exact!r}")


LINEAR_CHANGE_FIELDS = ("tip_mass_kg", "youngs_modulus_pa", "hub_friction_nms", "modal_damping")
"""The plant-change fields the batched loop models (they live in the model matrices)."""


def _refuse_nonlinear_changes(plant_config: PlantConfig) -> None:
    """``ValueError`` naming the field of a plant change the batched loop does not model."""
    for change in plant_config.plant_changes:
        for name, _ in change.values:
            if name not in LINEAR_CHANGE_FIELDS:
                raise ValueError(f"PlantConfig.plant_changes sets {name}: the batched loop models changes of "
                                 f"{', '.join(LINEAR_CHANGE_FIELDS)} only")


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


@functools.lru_cache(maxsize=16)
def sin_cos_table(rad_per_count: float, reach_counts: int) -> np.ndarray:
    """(2, 2 reach + 1): ``math.sin`` and ``math.cos`` of ``c * rad_per_count`` [rad] for the encoder counts
    c = -reach .. reach — the values ``FloatController`` computes for a hub angle of c counts (read-only)."""
    angles = [c * rad_per_count for c in range(-reach_counts, reach_counts + 1)]
    table = np.array([[math.sin(a) for a in angles], [math.cos(a) for a in angles]])
    table.setflags(write=False)
    return table


SEQUENTIAL_DOT_PROBES = 256
"""Random dot products ``sequential_dot_is_blas`` compares (any other summation order or a fused multiply-add
differs in a quarter of them or more)."""


def _ordered_sum(products: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``0.0 + products[0] + products[1] + ...`` added in that order into ``out`` (products: (length, ...))."""
    np.add(products[0], 0.0, out=out)
    for row in products[1:]:
        out += row
    return out


@functools.lru_cache(maxsize=8)
def sequential_dot_is_blas(length: int) -> bool:
    """Whether ``row @ x`` of two float64 vectors of ``length`` (what ``Plant.sample`` computes: numpy's dot, BLAS
    ``ddot``) is ``0.0 + row[0] x[0] + row[1] x[1] + ...`` added in that order, each product rounded, on this
    machine's BLAS — as OpenBLAS's x86-64 ``ddot`` sums fewer than 16 elements. Checked on
    ``SEQUENTIAL_DOT_PROBES`` random pairs of widely spread magnitudes, summed batch-last by ``_ordered_sum`` as the
    batch sums them; when False the batch calls ``np.matmul`` per member instead."""
    rng = np.random.default_rng(length)
    shape = (length, SEQUENTIAL_DOT_PROBES)
    rows, x = (rng.standard_normal(shape) * np.exp(rng.uniform(-20.0, 20.0, shape)) for _ in range(2))
    total = _ordered_sum(rows * x, np.empty(SEQUENTIAL_DOT_PROBES))
    blas = [float(np.ascontiguousarray(rows[:, j]) @ np.ascontiguousarray(x[:, j]))
            for j in range(SEQUENTIAL_DOT_PROBES)]
    return total.tolist() == blas


MAX_SHARED_PLANTS = 32
"""A batch of at most this many distinct plant matrices advances with one matrix product per state and plant
(``shared_matrix_gemv_is_per_member``); more: one per member."""
SHARED_GEMV_PROBES = 8
"""Random plant matrices ``shared_matrix_gemv_is_per_member`` tries at each probe size."""


@functools.lru_cache(maxsize=64)
def shared_matrix_gemv_is_per_member(n_states: int, rows: int) -> bool:
    """Whether ``X @ phi[j]`` (X (rows, n_states), rows >= 2: the states of the members sharing ``phi``; one BLAS
    ``dgemv`` for all of them) is each member's ``(phi @ x)[j]`` (``Integrator.step``: one ``dgemv`` per member)
    bit for bit. OpenBLAS's ``dgemv_t`` forms every output from the same lanes of products and one fused
    multiply-add whichever side holds the matrix (products commute, and so do a fused multiply-add's factors).
    Checked on random matrices and states at ``rows`` and at 7 and 261 rows (the kernels of 4, 2 and 1 outputs);
    when False the batch calls ``np.matmul`` per member."""
    rng = np.random.default_rng(n_states)

    def spread(shape: tuple[int, int]) -> np.ndarray:
        return rng.standard_normal(shape) * np.exp(rng.uniform(-8.0, 8.0, shape))

    probes = ((rows, -(-SHARED_GEMV_PROBES * 32 // rows)), (7, SHARED_GEMV_PROBES), (261, SHARED_GEMV_PROBES))
    for size, tries in probes:
        for _ in range(tries):
            phi, x = spread((n_states, n_states)), spread((size, n_states))
            shared = np.array([x @ phi[j] for j in range(n_states)]).T
            if shared.tobytes() != np.array([phi @ row for row in x]).tobytes():
                return False
    return True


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
        self.phi = np.array([m.plant.integrator.phi for m in ms])
        self.gamma = np.array([m.plant.integrator.gamma for m in ms])
        self._build_output_rows(n)
        self._sequential_outputs = (self._c_contiguous and self.gauge_count == 1
                                    and sequential_dot_is_blas(self.n_states))
        if self._sequential_outputs:
            self._output_rows_t = np.ascontiguousarray(
                np.concatenate([self.hub_row, self.tip_row, self.strain_rows], axis=1).transpose(2, 1, 0))
            self._outputs_t = np.empty((3, n))
            self._products_t = np.empty((self.n_states, 3, n))
            self._x_t = np.empty((self.n_states, n))
        self._x_buffers = (np.zeros((n, self.n_states, 1)), np.zeros((n, self.n_states, 1)))
        self._y_t = np.empty((self.n_states, n))
        self._group_plants()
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
        self._events: list[list[PlantEvent]] = [list(plant_events(m.plant.config.plant_changes,
                                                                  change_initial_values(m.plant.config))) for m in ms]
        self._models = [m.plant.model for m in ms]
        self._next_event_s = min((e[0].time_s for e in self._events if e), default=math.inf)

    def _build_output_rows(self, n: int) -> None:
        """Each member's output matrix C in the memory layout of its plant's (``Plant.sample``'s hub and tip rows
        are views of it: contiguous when C is C-ordered (one gauge), strided when F-ordered (more gauges), and BLAS
        sums a strided dot in another order), the hub and tip rows (N, 1, states) as views of the stack; the
        strain rows (N, gauges, states) contiguous, as ``Plant`` takes them."""
        ms = self.members
        self._c_contiguous = bool(ms[0].plant.model.ss.c.flags.c_contiguous)
        for i, m in enumerate(ms):
            if bool(m.plant.model.ss.c.flags.c_contiguous) != self._c_contiguous:
                raise ValueError(f"BatchedLoop: member {i}'s output matrix has another memory layout than member 0's")
        ss = ms[0].plant.model.ss
        outputs = ss.c.shape[0]
        self._c_stack = (np.empty((n, outputs, self.n_states)) if self._c_contiguous
                         else np.empty((n, self.n_states, outputs)).transpose(0, 2, 1))
        for i, m in enumerate(ms):
            self._c_stack[i] = m.plant.model.ss.c
        hub, tip = ss.output_index("hub_angle_rad"), ss.output_index("tip_angle_rad")
        self._strain_index = [ss.output_index(f"strain_{i}") for i in range(self.gauge_count)]
        self.hub_row = self._c_stack[:, hub:hub + 1]
        self.tip_row = self._c_stack[:, tip:tip + 1]
        self.strain_rows = np.ascontiguousarray(self._c_stack[:, self._strain_index])

    def _group_plants(self) -> None:
        """``_plant_groups``: (the members, None for all, and their ``phi``) per distinct plant matrix, for
        ``_advance``; None (one product per member) beyond ``MAX_SHARED_PLANTS`` or where the shared product is
        not the per-member one (``shared_matrix_gemv_is_per_member``)."""
        groups: dict[bytes, list[int]] = {}
        for i, phi in enumerate(self.phi):
            groups.setdefault(phi.tobytes(), []).append(i)
        if len(groups) > MAX_SHARED_PLANTS or not all(shared_matrix_gemv_is_per_member(self.n_states, len(m))
                                                      for m in groups.values() if len(m) > 1):
            self._plant_groups = None
            return
        n = len(self.phi)
        self._plant_groups = [(None if len(m) == n > 1 else np.array(m), self.phi[m[0]].copy())
                              for m in groups.values()]

    def _apply_changes(self, time_s: float) -> None:
        """Each member's plant-change events due at ``time_s`` (``Plant.sample`` does the same for one plant)."""
        for i, events in enumerate(self._events):
            while events and events[0].time_s <= time_s + 1e-9:
                event = events.pop(0)
                beam = changed_beam(self._models[i].params, event)
                model, integrator, self.x[i] = rebuilt(self.members[i].plant.config, self._models[i], beam, self.x[i])
                ss = model.ss
                self.phi[i], self.gamma[i] = integrator.phi, integrator.gamma
                self._c_stack[i] = ss.c
                self.strain_rows[i] = ss.c[self._strain_index]
                if self._sequential_outputs:
                    self._output_rows_t[:, :, i] = np.concatenate([self.hub_row[i], self.tip_row[i],
                                                                   self.strain_rows[i]]).T
                self._models[i] = model
        self._group_plants()
        self._next_event_s = min((e[0].time_s for e in self._events if e), default=math.inf)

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
        self._build_hub_table(cs)
        r = [math.exp(-2.0 * math.pi * c.velocity_observer_hz * c.period_s) for c in cs]
        self.obs_g1 = _stack([2.0 * (1.0 - ri) for ri in r])
        self.obs_g2_over_t = _stack([(1.0 - ri) ** 2 / c.period_s for ri, c in zip(r, cs)])
        self.filter_alpha = _stack([1.0 - math.exp(-2.0 * math.pi * c.velocity_filter_hz * c.period_s) for c in cs])
        h = self.hidden_units
        self.w_hidden = np.array([m.weights.hidden for m in self.members])
        self.w_output = np.array([m.weights.output for m in self.members])
        self.faulted = np.zeros(n, dtype=bool)
        self.prev_ran = np.zeros(n, dtype=bool)
        self.frozen = np.zeros(n, dtype=bool)
        self.frozen_at_s = np.full(n, np.nan)
        self._any_frozen = False
        # estimator states (docs/controller.md step 2), all three kept for every member
        self.tustin_state = np.zeros(n)
        self.obs_position = np.zeros(n)
        self.obs_velocity = np.zeros(n)
        self.filt_previous = np.zeros(n)
        self.filt_velocity = np.zeros(n)
        self.strain_previous = np.zeros(n)
        self.o_prev = np.zeros(n)
        self.tau_prev_nm = np.zeros(n)
        self._estimators = {c.velocity_estimator for c in cs}
        self._estimator_masks = {name: self.estimator == code for name, code in ESTIMATOR_CODES.items()}
        self._extended_mode = "all" if self.extended.all() else "mixed" if self.extended.any() else "none"
        self._any_truth_tip = bool(self.truth_tip.any())
        self._build_network_buffers(n, h)
        self._build_work(n)
        self._build_supervisor(cs)

    def _build_hub_table(self, cs: list[ControllerConfig]) -> None:
        """The hub's sine and cosine by encoder count: one ``sin_cos_table`` per resolution, side by side
        (2, tables x (2 reach + 1)); each member's column offset, as float64 (``_hub_sin_cos``)."""
        self._table_reach = min(TABLE_REACH_COUNTS,
                                max(math.ceil(c.envelope_hub_angle_rad / c.rad_per_count) for c in cs))
        resolutions = sorted({c.rad_per_count for c in cs})
        width = 2 * self._table_reach + 1
        self._hub_table = np.concatenate([sin_cos_table(r, self._table_reach) for r in resolutions], axis=1)
        self._table_offset = _stack([resolutions.index(c.rad_per_count) * width + self._table_reach for c in cs])
        self._table_index = np.empty(len(cs), dtype=np.intp)

    def _build_supervisor(self, cs: list[ControllerConfig]) -> None:
        """``FloatSupervisor`` per member: the cost terms' factors, the filter, the bounds, the snapshot."""
        n = len(cs)
        if any(c.supervisor_enabled and c.supervisor_fallback == "fixed_gain" for c in cs):
            raise ValueError("ControllerConfig.supervisor_fallback = 'fixed_gain' is not supported by the batched "
                             "loop; allowed 'weights' (or supervisor_enabled = false)")
        self.sup_enabled = np.array([c.supervisor_enabled for c in cs])
        self.half_q, self.half_r = _stack([0.5 * c.q for c in cs]), _stack([0.5 * c.r for c in cs])
        self.half_s, self.half_w = _stack([0.5 * c.s for c in cs]), _stack([0.5 * c.strain_rate_weight for c in cs])
        self.sup_alpha = _stack([cost_alpha(c) for c in cs])
        self.sup_norm_max = _stack([c.supervisor_weight_norm_max for c in cs])
        self.sup_rise_max = _stack([c.supervisor_cost_rise_max for c in cs])
        self.sup_steps = np.array([snapshot_steps(c) for c in cs])
        self.sup_since = np.zeros(n, dtype=np.int64)
        self.cost_filtered, self.cost_snapshot = np.zeros(n), np.zeros(n)
        self._snap_hidden_t, self._snap_output_t = self._w_hidden_t.copy(), self._w_output_t.copy()
        self.supervisor_freezes = np.zeros(n, dtype=np.int64)
        self._norm_sure_below = self.sup_norm_max * (1.0 - NORM_DECIDED)
        self._norm_bound = self._weight_norms() * (1.0 + NORM_SLACK)
        self._snap_norm_bound = self._norm_bound.copy()
        self._not_beyond = np.zeros(n, dtype=bool)

    def _build_network_buffers(self, n: int, h: int) -> None:
        """The network's vectors in two layouts: member-major for the matrix products (``x_in`` (N, 10),
        ``h_aug`` (N, H + 1), bias entries 1.0) and batch-last for the element-wise work (inputs (10, N),
        hidden (H + 1, N): one contiguous row per entry, this period's and the previous one's)."""
        self.x_in = np.ones((n, NETWORK_INPUTS + 1))
        self.h_aug = np.ones((n, h + 1))
        self.inputs_t, self.inputs_prev_t = np.ones((NETWORK_INPUTS + 1, n)), np.zeros((NETWORK_INPUTS + 1, n))
        self.hidden_t, self.hidden_prev_t = np.ones((h + 1, n)), np.zeros((h + 1, n))
        self.inputs_prev_t[NETWORK_INPUTS] = self.hidden_prev_t[h] = 1.0
        self._w_output_row = self.w_output[:, None, :]
        self._w_hidden_t = np.ascontiguousarray(self.w_hidden.transpose(1, 2, 0))
        self._w_output_t = np.ascontiguousarray(self.w_output.T)
        self._grad_hidden_t = np.empty((h, NETWORK_INPUTS + 1, n))
        self._grad_output_t = np.empty((h + 1, n))
        self._delta_t = np.empty((h, n))
        self._dot_out = np.empty((n, 1, 1))
        self._sequential_output_dot = sequential_dot_is_blas(h + 1)
        self._output_products_t = np.empty((h + 1, n))

    def _build_work(self, n: int) -> None:
        """Work arrays of one period (allocated once; every stage writes into them with ``out=``)."""
        g = self.gauge_count
        self._hub_out = np.empty((n, 1, 1))
        self._tip_out = np.empty((n, 1, 1))
        self._strain_out = np.empty((n, g, 1))
        self._state_term = np.empty((n, self.n_states))
        self._tip_gain_columns = [np.ascontiguousarray(self.tip_gains[:, i]) for i in range(g)]
        self._scale_columns = [np.ascontiguousarray(self.scales[:, i]) for i in range(self.scales.shape[1])]
        self._neg_plant_limit_nm = -self.plant_limit_nm
        self._env_strain_column = self.env_strain[:, None].copy()
        for name in ("_abs", "_encoder", "_hub_c", "_tip_c", "_e_tip", "_e_hub", "_v_mixed", "_strain_rate_out",
                     "_tmp", "_tmp2", "_tmp3", "_error", "_cost_j", "_dj", "_d_o", "_q15", "_applied", "_tip_truth", "_tustin_out",
                     "_filter_raw", "_observer_error", "_observer_step"):
            setattr(self, name, np.empty(n))
        for name in ("_outside", "_outside2", "_run", "_learn_mask", "_watch", "_trip", "_due", "_unsure"):
            setattr(self, name, np.empty(n, dtype=bool))
        self._bridge_v = np.empty((n, g))
        self._adc = np.empty((n, g))
        self._strains = np.empty((n, g))
        self._abs_strains = np.empty((n, g))
        self._strain_outside = np.empty((n, g), dtype=bool)
        self._desired_of: tuple[float, np.ndarray, np.ndarray] | None = None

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
        np.copyto(self.w_output, self._w_output_t.T)
        return self.metrics.results()

    def _draw_noise(self, count: int) -> np.ndarray:
        """(N, gauges, count) input-referred noise [V], each gauge from its own stream."""
        return np.array([[g.draw_noise_v(count) for g in m.gauges] for m in self.members])

    def _freeze(self, bad: np.ndarray, time_s: float) -> None:
        """Freeze the members ``bad`` (see the module docstring)."""
        self.frozen |= bad
        self._any_frozen = True
        self.frozen_at_s[bad] = time_s
        self.faulted |= bad
        for array in (self.x, self.w_hidden, self.w_output, self.o_prev, self.tau_prev_nm,
                      self.tustin_state, self.obs_position, self.obs_velocity, self.filt_previous,
                      self.filt_velocity, self.strain_previous):
            array[bad] = 0.0
        self.inputs_prev_t[:, bad] = self.hidden_prev_t[:, bad] = 0.0
        self._w_hidden_t[:, :, bad] = self._w_output_t[:, bad] = self._norm_bound[bad] = 0.0

    def _step(self, k: int, time_s: float, reference_rad: float, noise_v: np.ndarray | None) -> None:
        """One control period for every member (``ClosedLoop.step`` with ``FloatController.step``)."""
        if time_s >= self._next_event_s - 1e-9:
            self._apply_changes(time_s)
        hub, tip, strain = self._sample(time_s)
        encoder, adc = self._quantise(hub, strain, noise_v)
        hub_c, strains, desired, e_tip = self._front_end(encoder, adc, tip, reference_rad)
        v_hub = self._velocity(k, hub_c)
        strain_rate = self._strain_rate(k, strains[:, 0])
        run = self._envelope(hub_c, v_hub, strains)
        learn = np.logical_and(run, self.prev_ran, out=self._learn_mask)
        learn &= self.learning_enabled
        if learn.any():
            e = self._cost_error(e_tip, np.subtract(desired, hub_c, out=self._e_hub))
            self._learn(learn, e, v_hub, strain_rate)
            self._supervise(learn, e, v_hub, strain_rate)
            self._publish_weights()
        self._fill_inputs(hub_c, v_hub, strains[:, 0], strain_rate, e_tip)
        q15 = self._forward(run)
        applied = self._torque(q15)
        self.prev_ran, self._run = run, self.prev_ran
        self.inputs_t, self.inputs_prev_t = self.inputs_prev_t, self.inputs_t
        self.hidden_t, self.hidden_prev_t = self.hidden_prev_t, self.hidden_t
        self._advance(applied)
        tip_seen = np.where(self.frozen, np.nan, tip) if self._any_frozen else tip
        self.metrics.add(k, tip_seen, applied)
        if self.trajectory is not None:
            t = self.trajectory
            t.tip_rad[k], t.hub_rad[k], t.torque_q15[k], t.applied_torque_nm[k] = tip_seen, hub, q15, applied
            t.encoder_counts[k], t.strain_adc[k] = encoder, adc

    def _sample(self, time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``plant.sample()``'s truth: hub and tip [rad] (N,), strain (N, gauges); out-of-range members frozen."""
        if self._sequential_outputs:
            hub, tip, strain = self._sequential_sample()
        else:
            x3 = self.x[:, :, None]
            hub = np.matmul(self.hub_row, x3, out=self._hub_out)[:, 0, 0]
            tip = np.matmul(self.tip_row, x3, out=self._tip_out)[:, 0, 0]
            strain = np.matmul(self.strain_rows, x3, out=self._strain_out)[:, :, 0]
        if not (np.abs(hub, out=self._abs).max() <= HUB_RANGE_RAD
                and np.abs(strain, out=self._abs_strains).max() <= STRAIN_RANGE):
            bad = ~(np.abs(hub) <= HUB_RANGE_RAD) | ~np.all(np.abs(strain) <= STRAIN_RANGE, axis=1)
            self._freeze(bad, time_s)
            hub[bad] = tip[bad] = strain[bad] = 0.0
        return hub, tip, strain

    def _sequential_sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hub, tip and the one gauge's strain as three batch-last dot products summed in ``np.dot``'s order
        (``0.0 + p0 + p1 + ...``, ``sequential_dot_is_blas``): (N,), (N,), (N, 1) views."""
        x_t = self._x_t
        np.copyto(x_t, self.x.T)
        products = np.multiply(self._output_rows_t, x_t[:, None, :], out=self._products_t)
        total = _ordered_sum(products, self._outputs_t)
        return total[0], total[1], total[2:3].T

    def _quantise(self, hub: np.ndarray, strain: np.ndarray, noise_v: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Encoder counts (N,) and ADC codes (N, gauges), integers as float64 (``HubEncoder`` / ``StrainGauge.read``)."""
        encoder = np.divide(hub, self.encoder_rad_per_count, out=self._encoder)
        np.floor(encoder, out=encoder)
        bridge_v = np.multiply(self.bridge_v_per_strain, strain, out=self._bridge_v)
        bridge_v /= 4.0
        if noise_v is not None:
            bridge_v += noise_v
        adc = np.multiply(self.amp_gain, bridge_v, out=self._adc)
        adc += self.amp_offset_v
        adc /= self.lsb_v
        adc += 0.5
        np.floor(adc, out=adc)
        np.maximum(adc, self.code_min, out=adc)
        np.minimum(adc, self.code_max, out=adc)
        return encoder, adc

    def _front_end(self, encoder: np.ndarray, adc: np.ndarray, tip: np.ndarray,
                   reference_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Steps 1 and 3: hub [rad], offset-free strains [counts] (N, gauges), desired tip and tip error [rad]."""
        hub_c = np.multiply(encoder, self.rad_per_count, out=self._hub_c)
        strains = np.subtract(adc, self.offsets, out=self._strains)
        tip_c = np.add(hub_c, np.multiply(self._tip_gain_columns[0], strains[:, 0], out=self._tmp), out=self._tip_c)
        for i, gain in enumerate(self._tip_gain_columns[1:], 1):
            tip_c += np.multiply(gain, strains[:, i], out=self._tmp)
        if self._any_truth_tip:
            truth = np.multiply(tip, self.cpr, out=self._tip_truth)
            truth /= 2.0 * math.pi
            truth += 0.5
            np.floor(truth, out=truth)
            truth *= self.rad_per_count
            np.copyto(tip_c, truth, where=self.truth_tip)
        desired = self._desired(reference_rad)[0]
        return hub_c, strains, desired, np.subtract(desired, tip_c, out=self._e_tip)

    def _desired(self, reference_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Each member's desired tip [rad] (the reference as whole encoder counts) (N,) and its sine and cosine
        (2, N), computed again only when the reference moves."""
        if self._desired_of is None or self._desired_of[0] != reference_rad:
            setpoint = np.floor(reference_rad * self.cpr / (2.0 * math.pi) + 0.5)
            desired = setpoint * self.rad_per_count
            self._desired_of = (reference_rad, desired, np.stack([np.sin(desired), np.cos(desired)]))
        return self._desired_of[1], self._desired_of[2]

    def _strain_rate(self, k: int, strain0: np.ndarray) -> np.ndarray:
        """Backward difference of gauge 0 [counts/s] (0 on the first period)."""
        rate = self._strain_rate_out
        if k == 0:
            rate.fill(0.0)
        else:
            np.subtract(strain0, self.strain_previous, out=rate)
            rate /= self.period_s
        np.copyto(self.strain_previous, strain0)
        return rate

    def _envelope(self, hub_c: np.ndarray, v_hub: np.ndarray, strains: np.ndarray) -> np.ndarray:
        """Latch FAULT(ENVELOPE) on the members outside the motion envelope; (N,) bool: the members in RUN."""
        outside = np.greater(np.abs(hub_c, out=self._abs), self.env_angle, out=self._outside)
        outside |= np.greater(np.abs(v_hub, out=self._abs), self.env_velocity, out=self._outside2)
        np.greater(np.abs(strains, out=self._abs_strains), self._env_strain_column, out=self._strain_outside)
        for i in range(self.gauge_count):
            outside |= self._strain_outside[:, i]
        self.faulted |= outside
        return np.logical_not(self.faulted, out=self._run)

    def _velocity(self, k: int, hub: np.ndarray) -> np.ndarray:
        """Hub-velocity estimate [rad/s] (N,) of each member's estimator (``firmware_model.estimators``)."""
        estimates = {name: getattr(self, f"_{name}_velocity")(k, hub) for name in self._estimators}
        if len(estimates) == 1:
            return next(iter(estimates.values()))
        v = self._v_mixed
        for name, estimate in estimates.items():
            np.copyto(v, estimate, where=self._estimator_masks[name])
        return v

    def _tustin_velocity(self, k: int, hub: np.ndarray) -> np.ndarray:
        """Eq. 5: ``v = -2 x + (2/T) y``, ``x <- -x + (2/T) y`` (``x = y / T`` on the first period)."""
        t = self.period_s
        if k == 0:
            np.divide(hub, t, out=self.tustin_state)
        x_t = self.tustin_state
        scaled = np.multiply(hub, 2.0 / t, out=self._tmp2)
        v = np.multiply(x_t, -2.0, out=self._tustin_out)
        v += scaled
        np.subtract(scaled, x_t, out=x_t)
        return v

    def _filtered_velocity(self, k: int, hub: np.ndarray) -> np.ndarray:
        """Backward difference (0 on the first period), then the first-order low-pass."""
        raw = self._filter_raw
        if k == 0:
            raw.fill(0.0)
        else:
            np.subtract(hub, self.filt_previous, out=raw)
            raw /= self.period_s
        np.copyto(self.filt_previous, hub)
        raw -= self.filt_velocity
        raw *= self.filter_alpha
        self.filt_velocity += raw
        return self.filt_velocity

    def _observer_velocity(self, k: int, hub: np.ndarray) -> np.ndarray:
        """Tracking observer: ``e = y - p``, ``p <- p + (T v + g1 e)``, ``v <- v + (g2 / T) e`` (``p = y`` first)."""
        if k == 0:
            np.copyto(self.obs_position, hub)
        e = np.subtract(hub, self.obs_position, out=self._observer_error)
        step = np.multiply(self.obs_velocity, self.period_s, out=self._observer_step)
        step += np.multiply(self.obs_g1, e, out=self._tmp2)
        self.obs_position += step
        self.obs_velocity += np.multiply(self.obs_g2_over_t, e, out=self._tmp2)
        return self.obs_velocity

    def _learn(self, learn: np.ndarray, e: np.ndarray, v_hub: np.ndarray, strain_rate: np.ndarray) -> None:
        """Eq. 9 and one backprop step on the previous period's inputs, for the members ``learn`` (N,) bool
        (``e``: the cost's error [rad], ``_cost_error``)."""
        d_o = self._output_delta(learn, e, v_hub, strain_rate)
        h = self.hidden_units
        hidden = self.hidden_prev_t[:h]
        delta = np.multiply(hidden, hidden, out=self._delta_t)
        np.subtract(1.0, delta, out=delta)
        delta *= self._w_output_t[:h]
        delta *= d_o
        grad_output = np.multiply(self.hidden_prev_t, d_o, out=self._grad_output_t)
        grad_hidden = np.multiply(delta[:, None, :], self.inputs_prev_t[None, :, :], out=self._grad_hidden_t)
        grad_hidden *= self.learning_rate
        self._w_hidden_t -= grad_hidden
        grad_output *= self.learning_rate
        self._w_output_t -= grad_output
        self._grow_norm_bound(d_o)

    def _grow_norm_bound(self, d_o: np.ndarray) -> None:
        """Keep ``_norm_bound`` >= each member's weight norm through this update (the supervisor needs the norm
        only near its bound): the update's norm is ``lr |d_o| (|W2| |x| + |h|)`` at most (the gradients are
        outer products; |x| <= sqrt(10) and |h| <= sqrt(H + 1): clipped inputs, tanh, bias 1; |W2| <= the
        bound), the triangle inequality adds it, ``NORM_SLACK`` covers the rounding of both."""
        step = np.multiply(self.learning_rate, d_o, out=self._tmp3)
        np.abs(step, out=step)
        reach = np.multiply(self._norm_bound, math.sqrt(NETWORK_INPUTS + 1), out=self._tmp2)
        reach += math.sqrt(self.hidden_units + 1)
        step *= reach
        self._norm_bound += step
        self._norm_bound *= 1.0 + NORM_SLACK

    def _publish_weights(self) -> None:
        """Copy the weights the learning rule updates (batch-last: hidden (H, 10, N), output (H + 1, N)) into the
        member-major ``w_hidden`` (N, H, 10) the forward pass's products read, and ``w_output`` (N, H + 1) when
        its dot products are per member (else ``run`` copies it at the end: ``_output_dot`` reads it batch-last)."""
        np.copyto(self.w_hidden, self._w_hidden_t.transpose(2, 0, 1))
        if not self._sequential_output_dot:
            np.copyto(self.w_output, self._w_output_t.T)

    def _cost_error(self, e_tip: np.ndarray, e_hub: np.ndarray) -> np.ndarray:
        """The error the cost weights [rad] (N,): ``e_tip`` or ``e_blend`` (``network.cost_error_rad``)."""
        if self._extended_mode == "none":
            return e_tip
        blended = np.multiply(self.blend, e_tip, out=self._error)
        blended += np.multiply(self.one_minus_blend, e_hub, out=self._tmp)
        return blended if self._extended_mode == "all" else np.where(self.extended, blended, e_tip)

    def _supervise(self, learn: np.ndarray, e: np.ndarray, v_hub: np.ndarray, strain_rate: np.ndarray) -> None:
        """``FloatSupervisor.after_learn`` for the members ``learn`` with the supervisor on: the same float64
        operations in the same order (J as ``FloatController``'s four cost terms, ``J_f += a (J - J_f)``)."""
        watch = np.logical_and(learn, self.sup_enabled, out=self._watch)
        if not watch.any():
            return
        jf = self.cost_filtered
        change = np.subtract(self._cost(e, v_hub, strain_rate), jf, out=self._tmp)
        change *= self.sup_alpha
        np.putmask(jf, watch, np.add(jf, change, out=change))
        trip = np.greater(np.subtract(jf, self.cost_snapshot, out=self._tmp), self.sup_rise_max, out=self._trip)
        trip |= self._norm_beyond(watch)
        trip &= watch
        if trip.any():
            self.learning_enabled[trip] = False
            self.supervisor_freezes[trip] += 1
            self.cost_filtered[trip] = self.cost_snapshot[trip]
            np.copyto(self._w_hidden_t, self._snap_hidden_t, where=trip)
            np.copyto(self._w_output_t, self._snap_output_t, where=trip)
            np.copyto(self._norm_bound, self._snap_norm_bound, where=trip)
            self.sup_since[trip] = 0
        keep = np.logical_and(watch, np.logical_not(trip, out=trip), out=watch)
        np.add(self.sup_since, 1, out=self.sup_since, where=keep)
        due = np.logical_and(keep, np.greater_equal(self.sup_since, self.sup_steps, out=self._due), out=keep)
        if due.any():
            np.copyto(self._snap_hidden_t, self._w_hidden_t, where=due)
            np.copyto(self._snap_output_t, self._w_output_t, where=due)
            np.copyto(self._snap_norm_bound, self._norm_bound, where=due)
            self.cost_snapshot[due] = self.cost_filtered[due]
            self.sup_since[due] = 0

    def _cost(self, e: np.ndarray, v_hub: np.ndarray, strain_rate: np.ndarray) -> np.ndarray:
        """J [cost units] (N,): ``FloatController``'s four cost terms, each ``(0.5 k) x x``, summed in order."""
        j = np.multiply(self.half_q, e, out=self._cost_j)
        j *= e
        for half, value in ((self.half_r, self.tau_prev_nm), (self.half_s, v_hub)):
            term = np.multiply(half, value, out=self._tmp2)
            term *= value
            j += term
        if self._extended_mode != "none":
            rate_n = np.divide(strain_rate, self._scale_columns[2], out=self._tmp3)
            term = np.multiply(self.half_w, rate_n, out=self._tmp2)
            term *= rate_n
            self._add_where_extended(j, term)
        return j

    def _add_where_extended(self, total: np.ndarray, term: np.ndarray) -> None:
        """``total += term`` (N,) for the members with the extended cost (``term`` is overwritten)."""
        if self._extended_mode == "all":
            total += term
        else:
            np.putmask(total, self.extended, np.add(total, term, out=term))

    def _norm_beyond(self, watch: np.ndarray) -> np.ndarray:
        """Members whose weight norm exceeds ``supervisor_weight_norm_max``: decided as ``weight_norm`` decides.
        None while every watched member's ``_norm_bound`` is ``NORM_DECIDED`` below its limit; else the norms
        (which renew the bounds), then ``weight_norm`` itself for a member within ``NORM_DECIDED`` of its limit."""
        unsure = np.less(self._norm_bound, self._norm_sure_below, out=self._unsure)  # sure for now
        np.logical_not(unsure, out=unsure)  # a NaN bound is unsure
        unsure &= watch
        if not unsure.any():
            return self._not_beyond
        norm = self._weight_norms()
        np.multiply(norm, 1.0 + NORM_SLACK, out=self._norm_bound)
        beyond = norm > self.sup_norm_max
        for i in np.flatnonzero(watch & (np.abs(norm - self.sup_norm_max) <= NORM_DECIDED * self.sup_norm_max)):
            weights = Weights(np.ascontiguousarray(self._w_hidden_t[:, :, i]), np.ascontiguousarray(self._w_output_t[:, i]))
            beyond[i] = weight_norm(weights) > self.sup_norm_max[i]
        return beyond

    def _weight_norms(self) -> np.ndarray:
        """(N,) each member's weight norm, vectorised (within a few 1e-16 of ``weight_norm``)."""
        w_hidden, w_output = self._w_hidden_t, self._w_output_t
        return np.sqrt(np.einsum("ijn,ijn->n", w_hidden, w_hidden) + np.einsum("in,in->n", w_output, w_output))

    def _output_delta(self, learn: np.ndarray, e: np.ndarray, v_hub: np.ndarray, strain_rate: np.ndarray) -> np.ndarray:
        """``d_o = dJ/dtau * limit * (1 - o^2)`` (N,) of the previous output, 0 where not ``learn``."""
        dj = np.multiply(self.q_c2b, e, out=self._dj)
        dj += np.multiply(self.r, self.tau_prev_nm, out=self._tmp)
        dj += np.multiply(self.s_c1b, v_hub, out=self._tmp)
        if self._extended_mode != "none":
            rate_term = np.divide(strain_rate, self._scale_columns[2], out=self._tmp)
            rate_term *= self.w_c3b
            self._add_where_extended(dj, rate_term)
        d_o = np.multiply(dj, self.limit_nm, out=self._d_o)
        one_minus = np.multiply(self.o_prev, self.o_prev, out=self._tmp)
        np.subtract(1.0, one_minus, out=one_minus)
        d_o *= one_minus
        if not learn.all():
            d_o[~learn] = 0.0
        return d_o

    def _fill_inputs(self, hub_c: np.ndarray, v_hub: np.ndarray, strain0: np.ndarray, strain_rate: np.ndarray,
                     e_tip: np.ndarray) -> None:
        """Step 5: the nine inputs of this period, each clipped to [-1, 1], into ``inputs_t`` and ``x_in``."""
        raw = self.inputs_t
        raw[0:2] = self._desired_of[2]
        self._hub_sin_cos(hub_c, raw[2], raw[3])
        scales = self._scale_columns
        np.divide(v_hub, scales[0], out=raw[4])
        np.divide(strain0, scales[1], out=raw[5])
        np.divide(strain_rate, scales[2], out=raw[6])
        np.divide(e_tip, scales[3], out=raw[7])
        np.divide(self.tau_prev_nm, self.limit_nm, out=raw[8])
        inputs = raw[:NETWORK_INPUTS]
        np.maximum(inputs, -1.0, out=inputs)
        np.minimum(inputs, 1.0, out=inputs)
        self.x_in[:, :NETWORK_INPUTS] = inputs.T

    def _hub_sin_cos(self, hub_c: np.ndarray, sin_out: np.ndarray, cos_out: np.ndarray) -> None:
        """``math.sin`` and ``math.cos`` of the hub angle [rad] (N,): looked up by encoder count, computed for a
        member beyond the table."""
        counts = self._encoder
        index = np.add(counts, self._table_offset, out=self._tmp)
        np.copyto(self._table_index, index, casting="unsafe")
        np.take(self._hub_table[0], self._table_index, out=sin_out, mode="clip")
        np.take(self._hub_table[1], self._table_index, out=cos_out, mode="clip")
        if np.abs(counts, out=self._tmp).max() > self._table_reach:
            for i in np.flatnonzero(~(np.abs(counts) <= self._table_reach)):
                sin_out[i], cos_out[i] = math.sin(hub_c[i]), math.cos(hub_c[i])

    def _forward(self, run: np.ndarray) -> np.ndarray:
        """The forward pass and step 6: Q15 torque (N,), integers as float64 (0 outside RUN); keeps ``o`` and
        ``tau_prev_nm`` for the next period."""
        h = self.hidden_units
        np.matmul(self.w_hidden, self.x_in[:, :, None], out=self.h_aug[:, :h, None])
        hidden = np.tanh(self.h_aug[:, :h], out=self.h_aug[:, :h])
        self.hidden_t[:h] = hidden.T
        dot = self._output_dot()
        o = tanh_into(dot, self.o_prev)  # math.tanh's bits, as FloatController
        q15 = np.multiply(o, Q15_ONE, out=self._q15)
        q15 += 0.5
        np.floor(q15, out=q15)
        np.maximum(q15, -Q15_ONE, out=q15)
        np.minimum(q15, Q15_ONE - 1.0, out=q15)
        if not run.all():
            q15[~run] = 0.0
        return q15

    def _output_dot(self) -> np.ndarray:
        """The output neuron's input ``W2 . h_aug`` (N,): batch-last, summed as ``np.dot`` sums it where
        ``sequential_dot_is_blas``, else one ``np.matmul`` per member on the published ``w_output``."""
        if not self._sequential_output_dot:
            return np.matmul(self._w_output_row, self.h_aug[:, :, None], out=self._dot_out)[:, 0, 0]
        products = np.multiply(self._w_output_t, self.hidden_t, out=self._output_products_t)
        return _ordered_sum(products, self._dot_out[:, 0, 0])

    def _torque(self, q15: np.ndarray) -> np.ndarray:
        """The commanded torque kept as ``tau_prev_nm`` and the actuator's applied torque [N*m] (N,)."""
        fraction = np.divide(q15, Q15_ONE, out=self._tmp)
        np.multiply(fraction, self.limit_nm, out=self.tau_prev_nm)
        applied = np.multiply(fraction, self.plant_limit_nm, out=self._applied)
        np.maximum(applied, self._neg_plant_limit_nm, out=applied)
        np.minimum(applied, self.plant_limit_nm, out=applied)
        return applied

    def _advance(self, applied: np.ndarray) -> None:
        """The integrator's ``x <- phi x + gamma u`` for every member (``u``: ``applied`` [N*m])."""
        term = np.multiply(self.gamma, applied[:, None], out=self._state_term)
        if self._plant_groups is None:
            x3 = self.x[:, :, None]
            self._x_buffers = self._x_buffers[::-1]
            x_next = np.matmul(self.phi, x3, out=self._x_buffers[0])[:, :, 0]
            x_next += term
        else:
            y_t = self._y_t
            for members, phi in self._plant_groups:
                if members is None:
                    for j in range(self.n_states):
                        np.matmul(self.x, phi[j], out=y_t[j])
                elif len(members) == 1:  # a (1, n) @ (n,) product would be a dot product, not dgemv's sum
                    y_t[:, members[0]] = phi @ self.x[members[0]]
                else:
                    states = self.x[members]
                    for j in range(self.n_states):
                        y_t[j, members] = states @ phi[j]
            self._x_buffers = self._x_buffers[::-1]
            x_next = np.add(y_t.T, term, out=self._x_buffers[0][:, :, 0])
        self.x = x_next
