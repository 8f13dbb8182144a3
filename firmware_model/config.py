"""The controller's configuration: everything the MCU knows, fixed before it runs.

The firmware never imports the plant model. Numbers it needs from the model (the gain
from strain to tip angle, the ADC offset) arrive here, filled in by the caller (``hil``).
Every field is validated on construction; an invalid value raises ``ValueError`` naming
the field, the value and the allowed range, before anything runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

NETWORK_INPUTS = 9
"""Inputs of the 9-8-1 network (see ``docs/controller.md`` for the list and scaling)."""

VelocityWeight = Literal["s", "2s/T"]
VelocityEstimator = Literal["tustin", "filtered", "observer"]
VELOCITY_ESTIMATORS = ("tustin", "filtered", "observer")
TipSource = Literal["gauge", "truth"]
Cost = Literal["paper", "extended", "full-state"]
COSTS = ("paper", "extended", "full-state")
FULL_STATE_MAX_STATES = 8
"""Most observer states of ``cost="full-state"`` (rigid angle and rate and up to three flexible modes):
they take the network's first inputs (docs/controller.md "Full-state cost")."""
SupervisorFallback = Literal["weights", "fixed_gain"]
SUPERVISOR_FALLBACKS = ("weights", "fixed_gain")

RUNTIME_PARAMETERS = ("q", "r", "s", "learning_rate", "c1b", "c2b", "tip_blend", "strain_rate_weight", "c3b")
"""The ``ControllerConfig`` fields a host may change while the controller runs (``with_parameter``)."""


ENVELOPE_ANGLE_MAX_RAD = 1e10
"""Largest ``envelope_hub_angle_rad`` [rad]: beyond any int32 encoder count at 4 counts/rev
(3.4e9 rad), so the largest value switches the angle check off."""
ENVELOPE_VELOCITY_MAX_RAD_S = 1e7
"""Largest ``envelope_hub_velocity_rad_s`` [rad/s]: beyond the fixed-point velocity range
(2**(31 - signal_frac_bits) rad/s <= 2**23 rad/s), so the largest value switches the check off
in fixed point."""
ENVELOPE_STRAIN_MAX_COUNTS = 65536
"""Largest ``envelope_strain_counts``: beyond any offset-removed int16 ADC reading (|s| <= 65535),
so it switches the strain check off (the default: the simulated gauges reach the ADC rails in
runs that converge, docs/controller.md "Motion envelope")."""
ENVELOPE_OFF = {
    "envelope_hub_angle_rad": ENVELOPE_ANGLE_MAX_RAD,
    "envelope_hub_velocity_rad_s": ENVELOPE_VELOCITY_MAX_RAD_S,
    "envelope_strain_counts": ENVELOPE_STRAIN_MAX_COUNTS,
}
"""``ControllerConfig`` settings that switch the motion envelope off (test drives with unphysical
random inputs, recordings that must not stop themselves)."""


SUPERVISOR_NORM_DEFAULT = 30.0
"""Default ``supervisor_weight_norm_max``: see docs/controller.md "Learning supervisor" (measured margins)."""
SUPERVISOR_NORM_MAX = 1e4
"""Largest ``supervisor_weight_norm_max``: beyond the norm of any forward weights (all 353 of H = 32 at
+-128: 2,405), so the largest value switches the norm check off."""
SUPERVISOR_COST_RISE_DEFAULT = 5.0
"""Default ``supervisor_cost_rise_max`` [units of J]: see docs/controller.md "Learning supervisor"."""
SUPERVISOR_COST_RISE_MAX = 1e8
"""Largest ``supervisor_cost_rise_max`` [units of J]: beyond any difference of two Q.S costs
(< 2**(32 - S) <= 2**24 at S = 8), so the largest value switches the cost check off."""


def check_range(owner: str, name: str, value: float, low: float, high: float) -> None:
    """Raise ``ValueError`` unless ``low <= value <= high`` (and finite)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} = {value!r} is not a finite number; allowed {low} <= {name} <= {high}")
    if not low <= value <= high:
        raise ValueError(f"{owner}.{name} = {value!r} is out of range; allowed {low} <= {name} <= {high}")


def check_choice(owner: str, name: str, value: str, choices: tuple[str, ...]) -> None:
    """Raise ``ValueError`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{owner}.{name} = {value!r} is not allowed; choose one of {', '.join(choices)}")


@dataclass(frozen=True)
class FixedFormats:
    """Fixed-point formats of the firmware (fractional bits; see ``docs/fixed-point.md``).

    activation_frac_bits: inputs, hidden and output activations (int16 Q15; must be 15,
        the torque command and the tables are Q15).
    weight_frac_bits: weights used by the forward pass (int32, Q(31-n).n; 24: +-128).
    master_frac_bits: wide master weights that accumulate the learning updates (int64,
        Q(63-n).n, clamped to the forward range), at least ``weight_frac_bits`` and at most
        ``weight_frac_bits + 31`` so sub-LSB updates are not lost.
    signal_frac_bits: physical signals and learning deltas — tip error [rad], hub velocity
        [rad/s], torque [N*m], cost terms, dJ/dtau, d_o, d_h (int32, Q(31-n).n; 20: +-2048).
    preact_frac_bits: pre-activations, the tanh table input (int32, Q(31-n).n; 16: the
        table's 2**20 inputs on [-8, 8] are measured exhaustively).
    """

    activation_frac_bits: int = 15
    weight_frac_bits: int = 24
    master_frac_bits: int = 40
    signal_frac_bits: int = 20
    preact_frac_bits: int = 16

    def __post_init__(self) -> None:
        check_range("FixedFormats", "activation_frac_bits", self.activation_frac_bits, 15, 15)
        check_range("FixedFormats", "weight_frac_bits", self.weight_frac_bits, 6, 28)
        check_range(
            "FixedFormats", "master_frac_bits", self.master_frac_bits, self.weight_frac_bits, self.weight_frac_bits + 31
        )
        check_range("FixedFormats", "signal_frac_bits", self.signal_frac_bits, 8, 28)
        check_range("FixedFormats", "preact_frac_bits", self.preact_frac_bits, 8, min(24, self.weight_frac_bits + 14))


FRICTION_NM_MAX = 1e3
"""Largest Coulomb / static friction a ``FrictionCompensation`` takes [N*m] (``flexsim.friction.HubFriction``'s)."""

STANDSTILL_DIRECTIONS = ("reference", "beam")
"""``FrictionCompensation.standstill_direction`` values: the sign at hub standstill from the reference or the beam."""


@dataclass(frozen=True)
class FrictionCompensation:
    """The hub-friction feed-forward (``firmware_model/friction_comp.py``, docs/controller.md "Friction
    compensation"), from an identified Coulomb/Stribeck model; off by default (``enabled = False``).

    coulomb_nm: Coulomb (sliding) friction Tc [N*m], 0 <= Tc <= static_nm.
    static_nm: static (breakaway) friction Ts [N*m], Tc <= Ts <= the torque limit.
    stribeck_velocity_rad_s: Stribeck velocity ws [rad/s]: magnitude Tc + (Ts - Tc) exp(-(v/ws)^2).
    velocity_deadband_rad_s: dv [rad/s]: |v_hub| <= dv gives no velocity sign (the estimate's noise at
        standstill), the sign ramps linearly to +-1 at 2 dv.
    error_deadband_rad: de [rad]: with ``standstill_direction = "reference"``, below dv the reference's
        direction (sign of setpoint - hub angle) takes over, 0 for |e_hub| <= de, ramping to +-1 at 2 de (no
        push once the hub is within de of it).
    standstill_direction: where the sign comes from below dv: "reference" (setpoint - hub angle, the
        default of the dataclass) or "beam" (from the learned torque and the beam's deflection: d = learned
        torque + k (tip - hub angle), deadband dtau; ``friction_comp.compensation_for`` with a beam).
    deflection_gain_nm_per_rad: k [N*m/rad], d's weight on the tip-minus-hub angle, 0 <= k <= 1e6 ("beam"
        mode only; ``friction_comp.deflection_gain_for``: 400 x the beam's pull 3 EI / L).
    torque_deadband_nm: dtau [N*m], "beam" mode: 0 for |d| <= dtau, ramping to +-1 at 2 dtau (the tuned
        value: 0.1 static_nm), 1e-6 <= dtau <= 1e3.
    """

    enabled: bool = False
    coulomb_nm: float = 0.0
    static_nm: float = 0.0
    stribeck_velocity_rad_s: float = 0.05
    velocity_deadband_rad_s: float = 0.02
    error_deadband_rad: float = 0.01
    standstill_direction: str = "reference"
    deflection_gain_nm_per_rad: float = 0.0
    torque_deadband_nm: float = 1e-3

    def __post_init__(self) -> None:
        owner = "FrictionCompensation"
        if not isinstance(self.enabled, bool):
            raise ValueError(f"{owner}.enabled = {self.enabled!r} must be true or false")
        check_range(owner, "coulomb_nm", self.coulomb_nm, 0.0, FRICTION_NM_MAX)
        check_range(owner, "static_nm", self.static_nm, self.coulomb_nm, FRICTION_NM_MAX)
        check_range(owner, "stribeck_velocity_rad_s", self.stribeck_velocity_rad_s, 1e-3, 1e3)
        check_range(owner, "velocity_deadband_rad_s", self.velocity_deadband_rad_s, 1e-4, 1e3)
        check_range(owner, "error_deadband_rad", self.error_deadband_rad, 1e-4, 10.0)
        check_choice(owner, "standstill_direction", self.standstill_direction, STANDSTILL_DIRECTIONS)
        check_range(owner, "deflection_gain_nm_per_rad", self.deflection_gain_nm_per_rad, 0.0, 1e6)
        check_range(owner, "torque_deadband_nm", self.torque_deadband_nm, 1e-6, FRICTION_NM_MAX)


@dataclass(frozen=True)
class ControllerConfig:
    """Configuration of the ANN tip controller (SI units; see ``docs/controller.md``).

    Plant interface
      period_s: control period T (the paper: 8 ms).
      torque_limit_nm: |torque| limit; the network output tanh(.) in [-1, 1] is scaled by it.
      encoder_counts_per_rev: hub encoder resolution (after quadrature decoding).
      tip_gain_rad_per_count: per gauge, tip angle = hub angle + sum(gain_i * (adc_i - offset_i)).
      strain_offset_counts: per gauge, ADC reading at zero strain.
    Cost (Eq. 4, 9)
      q, r, s: weights on tip error^2, previous torque^2, hub velocity^2 (torque in N*m,
        angles in rad, velocity in rad/s).
      c1b, c2b: plant gains torque->hub and torque->tip in the cost derivative (1: unknown plant).
      velocity_weight: "s" weights the hub-velocity term of dJ/dtau by S; "2s/T" by (2/T)*S
        as printed in Eq. 9.
      cost: "paper" (Eq. 4: J = 0.5 (Q e_tip^2 + R tau_prev^2 + S v^2)) or "extended"
        (J = 0.5 (Q e_blend^2 + R tau_prev^2 + S v^2 + W sdot_n^2), docs/controller.md).
      tip_blend: alpha in [0, 1], e_blend = alpha e_tip + (1 - alpha) e_hub [rad] ("extended").
      strain_rate_weight: W >= 0 on the normalised strain rate sdot_n^2 ("extended").
      c3b: plant gain torque -> normalised strain rate in dJ/dtau ("extended"; 1: unknown plant).
    Full-state cost (``cost="full-state"``: J = 0.5 (R tau_prev^2 + sum_i W_i z_i^2), docs/controller.md
      "Full-state cost"; n = len(state_weights) states, 2 <= n <= FULL_STATE_MAX_STATES, m = 1 + gauges
      measurements y = [hub - desired [rad], strain_i [ADC counts, offset removed]])
      state_observer_a: n x n, the assumed plant's discrete transition over one period (state 0 is
        the rigid angle [rad]: column 0 is e_0 and the rigid angle is the hub's, C e_0 = [1, 0, ...]).
      state_observer_b: n, its torque column [state unit per N*m]: the plant gains dz_i/dtau in dJ/dtau.
      state_observer_c: m x n, the measurement rows (hub [rad], strain_i [counts] per state unit).
      state_observer_l: n x m, the current-estimate observer gain:
        z_k = (I - L C)(A z_{k-1} + B tau_{k-1}) + L y_k.
      state_observer_l_encoder: n, the encoder-only observer gain, used on a sample where a gauge reads at
        its ADC rail (int16 -32768 or 32767): z_k = (I - l_e c_0)(A z_{k-1} + B tau_{k-1}) + l_e y_hub.
      state_weights: W_i [N*m^2 ... per state unit^2; any sign] on z_i^2; dJ/dtau = R tau_prev + sum W_i b_i z_i.
      state_scales: network input i = z_i / state_scales[i] (clipped to [-1, 1]).
    Estimators
      velocity_estimator: "observer" (2nd-order tracking observer, critically damped at
        velocity_observer_hz; the default), "tustin" (Eq. 5, pole at z = -1, the paper's) or
        "filtered" (backward difference and a first-order low-pass at velocity_filter_hz).
      velocity_observer_hz: bandwidth f_o [Hz] of the observer: double pole at z = exp(-2 pi f_o T).
      tip_source: "gauge" (strain estimate, as a drive must) or "truth" (simulation only).
    Network and learning
      hidden_units, learning_rate, learning_enabled, weight_seed, init_weight_scale.
      Input normalisation (input = value / scale, so each is about +-1):
      velocity_scale_rad_s, strain_scale_counts, strain_rate_scale_counts_s, error_scale_rad,
      torque input = previous torque / torque_limit_nm.
    Safety
      sensor_timeout_s: no sensor sample for this long -> FAULT (enforced by the caller's
        receive path through ``Controller.on_sensor_timeout``).
      envelope_hub_angle_rad: |hub angle| [rad] (encoder counts from zero) beyond this ->
        latched FAULT(ENVELOPE), torque zero.
      envelope_hub_velocity_rad_s: |estimated hub velocity| [rad/s] beyond this -> FAULT(ENVELOPE).
      envelope_strain_counts: |strain| [ADC counts, offset removed] of any gauge beyond this
        -> FAULT(ENVELOPE).
    Friction
      friction_compensation: the hub-friction feed-forward added to the learned torque
        (``FrictionCompensation``; off by default).
    Learning supervisor (``firmware_model/supervisor.py``, docs/controller.md "Learning supervisor")
      supervisor_enabled: watch every learning step; on a trip freeze learning and fall back to the
        last good weights.
      supervisor_weight_norm_max: trip when the Euclidean norm of all forward weights and biases
        (dimensionless) exceeds this.
      supervisor_cost_rise_max: trip when the filtered cost J_f exceeds its value at the last good
        snapshot by more than this (units of the cost J).
      supervisor_cost_tau_s: time constant [s] of the first-order cost filter (per learning step).
      supervisor_snapshot_s: learning time [s] between good-weight snapshots.
      supervisor_fallback: "weights" (after a trip the network runs on the restored good weights) or
        "fixed_gain" (the weights are restored too, but the fixed-gain law
        ``tau = kp e_tip - kd v_hub - ks sdot`` commands the torque until learning is switched on again).
      fallback_kp_nm_per_rad, fallback_kd_nm_s_per_rad, fallback_ks_nm_s_per_count: its gains (the
        ``BaselineGains`` of ``firmware_model/baseline.py``: tip error [rad], hub velocity [rad/s], strain
        rate of gauge 0 [counts/s] to N*m).
    """

    period_s: float = 0.008
    torque_limit_nm: float = 2.0
    encoder_counts_per_rev: int = 16384
    tip_gain_rad_per_count: tuple[float, ...] = (0.0,)
    strain_offset_counts: tuple[int, ...] = (0,)
    q: float = 1.0
    r: float = 1.0
    s: float = 0.2
    c1b: float = 1.0
    c2b: float = 1.0
    velocity_weight: VelocityWeight = "s"
    cost: Cost = "extended"
    tip_blend: float = 1.0
    strain_rate_weight: float = 0.0
    c3b: float = 1.0
    velocity_estimator: VelocityEstimator = "observer"
    velocity_filter_hz: float = 20.0
    velocity_observer_hz: float = 20.0
    tip_source: TipSource = "gauge"
    hidden_units: int = 8
    learning_rate: float = 0.1
    learning_enabled: bool = True
    weight_seed: int = 0
    init_weight_scale: float = 0.5
    velocity_scale_rad_s: float = 5.0
    strain_scale_counts: float = 2048.0
    strain_rate_scale_counts_s: float = 2.0e5
    error_scale_rad: float = 1.0
    sensor_timeout_s: float = 0.05
    envelope_hub_angle_rad: float = 4.0 * math.pi
    envelope_hub_velocity_rad_s: float = 50.0
    envelope_strain_counts: int = ENVELOPE_STRAIN_MAX_COUNTS
    supervisor_enabled: bool = True
    supervisor_weight_norm_max: float = SUPERVISOR_NORM_DEFAULT
    supervisor_cost_rise_max: float = SUPERVISOR_COST_RISE_DEFAULT
    supervisor_cost_tau_s: float = 1.0
    supervisor_snapshot_s: float = 2.0
    supervisor_fallback: SupervisorFallback = "weights"
    fallback_kp_nm_per_rad: float = 0.0
    fallback_kd_nm_s_per_rad: float = 0.0
    fallback_ks_nm_s_per_count: float = 0.0
    state_observer_a: tuple[tuple[float, ...], ...] = ()
    state_observer_b: tuple[float, ...] = ()
    state_observer_c: tuple[tuple[float, ...], ...] = ()
    state_observer_l: tuple[tuple[float, ...], ...] = ()
    state_observer_l_encoder: tuple[float, ...] = ()
    state_weights: tuple[float, ...] = ()
    state_scales: tuple[float, ...] = ()
    formats: FixedFormats = field(default_factory=FixedFormats)
    friction_compensation: FrictionCompensation = field(default_factory=FrictionCompensation)

    def __post_init__(self) -> None:
        owner = "ControllerConfig"
        check_range(owner, "period_s", self.period_s, 1e-4, 1.0)
        check_range(owner, "torque_limit_nm", self.torque_limit_nm, 1e-4, 1e3)
        check_range(owner, "encoder_counts_per_rev", self.encoder_counts_per_rev, 4, 2**24)
        if not 1 <= len(self.tip_gain_rad_per_count) <= 4:
            raise ValueError(f"{owner}.tip_gain_rad_per_count has {len(self.tip_gain_rad_per_count)} gauges; allowed 1..4")
        if len(self.strain_offset_counts) != len(self.tip_gain_rad_per_count):
            raise ValueError(
                f"{owner}.strain_offset_counts has {len(self.strain_offset_counts)} entries; "
                f"must equal the number of gauges ({len(self.tip_gain_rad_per_count)})"
            )
        for gain in self.tip_gain_rad_per_count:
            check_range(owner, "tip_gain_rad_per_count[i]", gain, -1.0, 1.0)
        for offset in self.strain_offset_counts:
            check_range(owner, "strain_offset_counts[i]", offset, -32768, 32767)
        for name in ("q", "r", "s"):
            check_range(owner, name, getattr(self, name), 0.0, 1e6)
        for name in ("c1b", "c2b", "c3b"):
            check_range(owner, name, getattr(self, name), -1e6, 1e6)
        check_choice(owner, "velocity_weight", self.velocity_weight, ("s", "2s/T"))
        check_choice(owner, "cost", self.cost, COSTS)
        check_range(owner, "tip_blend", self.tip_blend, 0.0, 1.0)
        check_range(owner, "strain_rate_weight", self.strain_rate_weight, 0.0, 1e6)
        check_choice(owner, "velocity_estimator", self.velocity_estimator, VELOCITY_ESTIMATORS)
        check_range(owner, "velocity_filter_hz", self.velocity_filter_hz, 0.01, 0.5 / self.period_s)
        check_range(owner, "velocity_observer_hz", self.velocity_observer_hz, 0.01, 0.5 / self.period_s)
        check_choice(owner, "tip_source", self.tip_source, ("gauge", "truth"))
        check_range(owner, "hidden_units", self.hidden_units, 1, 32)
        check_range(owner, "learning_rate", self.learning_rate, 1e-9, 100.0)
        check_range(owner, "weight_seed", self.weight_seed, 0, 2**32 - 1)
        check_range(owner, "init_weight_scale", self.init_weight_scale, 0.0, 4.0)
        for name in ("velocity_scale_rad_s", "strain_scale_counts", "strain_rate_scale_counts_s", "error_scale_rad"):
            check_range(owner, name, getattr(self, name), 1e-9, 1e9)
        check_range(owner, "sensor_timeout_s", self.sensor_timeout_s, self.period_s, 10.0)
        check_range(owner, "envelope_hub_angle_rad", self.envelope_hub_angle_rad, 1e-3, ENVELOPE_ANGLE_MAX_RAD)
        check_range(owner, "envelope_hub_velocity_rad_s", self.envelope_hub_velocity_rad_s, 1e-3, ENVELOPE_VELOCITY_MAX_RAD_S)
        check_range(owner, "envelope_strain_counts", self.envelope_strain_counts, 1, ENVELOPE_STRAIN_MAX_COUNTS)
        if isinstance(self.envelope_strain_counts, float):
            raise ValueError(f"{owner}.envelope_strain_counts = {self.envelope_strain_counts!r} must be an int (ADC counts)")
        if not isinstance(self.friction_compensation, FrictionCompensation):
            raise ValueError(f"{owner}.friction_compensation = {self.friction_compensation!r} must be a FrictionCompensation")
        check_range(owner, "friction_compensation.static_nm", self.friction_compensation.static_nm, 0.0, self.torque_limit_nm)
        if not isinstance(self.supervisor_enabled, bool):
            raise ValueError(f"{owner}.supervisor_enabled = {self.supervisor_enabled!r} is not allowed; allowed true or false")
        check_range(owner, "supervisor_weight_norm_max", self.supervisor_weight_norm_max, 1e-3, SUPERVISOR_NORM_MAX)
        check_range(owner, "supervisor_cost_rise_max", self.supervisor_cost_rise_max, 1e-6, SUPERVISOR_COST_RISE_MAX)
        check_range(owner, "supervisor_cost_tau_s", self.supervisor_cost_tau_s, self.period_s, 1e3)
        check_range(owner, "supervisor_snapshot_s", self.supervisor_snapshot_s, self.period_s, 1e4)
        check_choice(owner, "supervisor_fallback", self.supervisor_fallback, SUPERVISOR_FALLBACKS)
        check_range(owner, "fallback_kp_nm_per_rad", self.fallback_kp_nm_per_rad, 0.0, 1e6)
        check_range(owner, "fallback_kd_nm_s_per_rad", self.fallback_kd_nm_s_per_rad, 0.0, 1e6)
        check_range(owner, "fallback_ks_nm_s_per_count", self.fallback_ks_nm_s_per_count, -1e6, 1e6)
        if self.supervisor_fallback == "fixed_gain" and self.fallback_kp_nm_per_rad <= 0.0:
            raise ValueError(f"{owner}.fallback_kp_nm_per_rad = {self.fallback_kp_nm_per_rad!r} is not allowed with "
                             "supervisor_fallback = 'fixed_gain'; allowed 0 < fallback_kp_nm_per_rad <= 1000000.0")

        if self.cost == "full-state":
            self._check_full_state()

    def _check_full_state(self) -> None:
        """Shapes and ranges of the full-state cost's observer and weights (``ValueError`` naming the field)."""
        owner = "ControllerConfig"
        n, m = len(self.state_weights), 1 + self.gauge_count
        if not 2 <= n <= FULL_STATE_MAX_STATES:
            raise ValueError(f"{owner}.state_weights has {n} states; allowed 2..{FULL_STATE_MAX_STATES} with cost = 'full-state'")
        shapes = {
            "state_observer_a": (self.state_observer_a, n, n),
            "state_observer_c": (self.state_observer_c, m, n),
            "state_observer_l": (self.state_observer_l, n, m),
        }
        for name, (matrix, rows, cols) in shapes.items():
            if len(matrix) != rows or any(len(row) != cols for row in matrix):
                raise ValueError(f"{owner}.{name} must be {rows} x {cols} (states n = {n}, measurements 1 + gauges = {m})")
            for row in matrix:
                for value in row:
                    check_range(owner, f"{name}[i][j]", value, -1e9, 1e9)
        for name in ("state_observer_b", "state_observer_l_encoder", "state_weights", "state_scales"):
            values = getattr(self, name)
            if len(values) != n:
                raise ValueError(f"{owner}.{name} has {len(values)} entries; must equal the number of states ({n})")
            for value in values:
                check_range(owner, f"{name}[i]", value, -1e9, 1e9)
        for value in self.state_scales:
            check_range(owner, "state_scales[i]", value, 1e-9, 1e9)
        rigid_column = [row[0] for row in self.state_observer_a]
        if rigid_column != [1.0] + [0.0] * (n - 1) or [row[0] for row in self.state_observer_c] != [1.0] + [0.0] * (m - 1):
            raise ValueError(f"{owner}.state_observer_a / state_observer_c: state 0 must be the rigid angle "
                             "(column 0 of A = e_0, column 0 of C = [1, 0, ...])")

    @property
    def gauge_count(self) -> int:
        """Number of strain gauges the controller reads."""
        return len(self.tip_gain_rad_per_count)

    @property
    def rad_per_count(self) -> float:
        """Hub encoder resolution in rad per count."""
        return 2.0 * math.pi / self.encoder_counts_per_rev

    @property
    def extended_cost(self) -> bool:
        """True for ``cost="extended"`` (tip blend and strain-rate term), False for the paper's Eq. 4."""
        return self.cost == "extended"

    @property
    def full_state_cost(self) -> bool:
        """True for ``cost="full-state"`` (observer states as inputs and in the cost)."""
        return self.cost == "full-state"

    @property
    def state_count(self) -> int:
        """Observer states of the full-state cost (0 for the other costs)."""
        return len(self.state_weights) if self.full_state_cost else 0

    @property
    def velocity_gain(self) -> float:
        """Factor on S in the hub-velocity term of dJ/dtau: 1 ("s") or 2/T ("2s/T")."""
        return 1.0 if self.velocity_weight == "s" else 2.0 / self.period_s

    def with_parameter(self, name: str, value: float) -> ControllerConfig:
        """A copy with run-time parameter ``name`` (one of ``RUNTIME_PARAMETERS``) set to ``value``.

        ``ValueError`` for another name, or naming the field and its range when ``value`` is
        outside what ``__post_init__`` allows (nothing is changed then: the config is frozen).
        """
        if name not in RUNTIME_PARAMETERS:
            raise ValueError(f"ControllerConfig.{name} is not a run-time parameter; choose one of {', '.join(RUNTIME_PARAMETERS)}")
        return replace(self, **{name: value})
