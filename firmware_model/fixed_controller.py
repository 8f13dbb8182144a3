"""The fixed-point firmware controller: ``docs/controller.md`` in integers, as the C port runs it.

``FixedController`` implements the ``Controller`` protocol like ``FloatController`` but with
no float anywhere inside ``step()``: every quantity is an int with a declared format
(``docs/fixed-point.md``), every constant comes from ``FixedParams`` (built once from the
config; it becomes the C parameters header), all state is preallocated in the constructor
and every rounding/saturation goes through ``firmware_model.fixed``.

Format suffixes of the state: ``_q15`` Q15 (int16), ``_qw`` forward weights
Q(31-W).W (int32), ``_qm`` master weights Q(63-M).M (int64), ``_qs`` signals Q(31-S).S
(int32), ``_qv`` velocities in counts/s Q(63-8).8 (int64: Tustin state, observer velocity),
``_qp`` observer position in counts Q(47-16).16 wrapped to 48 bits (int64); W, M, S from
``FixedFormats``.
"""

from __future__ import annotations

import math
import operator
import struct
import zlib
from dataclasses import dataclass

from firmware_model.c_contract import telemetry
from firmware_model.config import NETWORK_INPUTS, VELOCITY_ESTIMATORS, ControllerConfig
from firmware_model.estimators import observer_gains
from firmware_model.fixed import (
    INT16_MAX,
    INT16_MIN,
    INT32_MAX,
    INT32_MIN,
    FixedGain,
    SatCounter,
    add64_sat,
    make_gain,
    mul_gain,
    rshift_round,
    sat16,
    sat32,
    sat_abs,
    to_fixed,
    to_float,
    wrap_signed,
)
from firmware_model.friction_comp import FrictionParams, add_feedforward_q15, feedforward_q15
from firmware_model.observer import FixedObserverParams, FixedStateObserver, strain_at_rail
from firmware_model.interface import Command, ControllerState, FaultCode, Measurement
from firmware_model.safety import SafetyCommands, SafetyMonitor
from firmware_model.supervisor import FixedSupervisor
from firmware_model.tables import TABLE_FRAC_BITS, Crc32, TanhTable, TrigTable, dtanh_q15
from firmware_model.weights import Weights, initial_weights

VELOCITY_COUNTS_FRAC_BITS = 8
"""Fractional bits of the Tustin state, observer velocity and raw velocity in counts/s (int64)."""

TUSTIN_STATE_LOG2 = 60
"""|Tustin state x| <= 2**60 counts/s Q.8 (saturated, counted): ``-2 x + 2k y`` stays below 2**62."""

OBSERVER_POSITION_FRAC_BITS = 16
"""Fractional bits of the observer's position estimate in encoder counts."""
OBSERVER_POSITION_BITS = 32 + OBSERVER_POSITION_FRAC_BITS
"""The observer position wraps like an int32 encoder count: 48 bits in Q.16."""
OBSERVER_ERROR_LOG2 = 39
"""|observer error| <= 2**39 Q.16 = 2**23 counts (saturated, counted); bounds the gain products."""

UPDATE_LOG2 = 47
"""|lr * delta| is clamped to 2**47 (master LSB) so that ``lr * delta * x_q15`` fits int64 (2**62)."""

Q15_SHIFT = 15
Q15_HALF = 1 << (Q15_SHIFT - 1)
"""Rounding constant of ``rshift_round(x, 15)``: ``(x + Q15_HALF) >> 15``."""
VELOCITY_TUSTIN, VELOCITY_FILTERED, VELOCITY_OBSERVER = (VELOCITY_ESTIMATORS.index(n) for n in ("tustin", "filtered", "observer"))
"""``FixedParams.velocity_estimator`` codes (C: ``FLEXCTL_VELOCITY_*``)."""
INPUT_COUNT = NETWORK_INPUTS
COLUMNS = NETWORK_INPUTS + 1
"""Hidden-weight row length: 9 inputs and the bias."""


@dataclass(frozen=True)
class FixedParams:
    """Every integer constant ``step()`` needs, derived once from a ``ControllerConfig``.

    Gains are ``FixedGain(mant, shift)`` with ``y = rshift_round(x * mant, shift)``; their
    input and output formats are given per field. Counts are Q0; ``S`` is
    ``signal_frac_bits``, ``W`` ``weight_frac_bits``, ``M`` ``master_frac_bits``,
    ``P`` ``preact_frac_bits``.
    """

    hidden_units: int
    gauge_count: int
    tip_from_truth: int
    velocity_estimator: int        # index in VELOCITY_ESTIMATORS: 0 tustin, 1 filtered, 2 observer
    extended_cost: int             # 1: cost = "extended" (e_blend, strain-rate term); 0: "paper"
    counts_per_rev: int
    signal_frac_bits: int
    weight_frac_bits: int
    master_frac_bits: int
    preact_frac_bits: int
    preact_shift: int              # Q(W+15) accumulator -> Q.P pre-activation
    master_shift: int              # Q.M master -> Q.W forward weight (M - W)
    master_limit_qm: int           # |master| <= INT32_MAX << (M - W): the forward range
    update_limit_qm: int           # |lr * delta| <= 2**47
    rad_per_count: FixedGain       # counts (|x| <= 2**32) -> rad Q.S
    tip_gain: tuple[FixedGain, ...]  # strain counts (|x| <= 2**16) -> rad Q.S, per gauge
    inv_period_qv: int             # round(2**8 / T): Tustin 2/T = 2 * inv_period_qv, Q.8
    tustin_state_limit_qv: int     # |Tustin state| <= 2**60, counts/s Q.8
    velocity_counts_limit_qv: int  # |v| in counts/s Q.8 before the rad/s conversion
    rad_per_count_v: FixedGain     # counts/s Q.8 -> rad/s Q.S
    rad_per_count_dt: FixedGain    # count difference (|x| <= 2**32) -> rad/s Q.S (filtered)
    velocity_alpha: FixedGain      # a = 1 - exp(-2 pi f_c T), Q.S -> Q.S (|x| <= 2**32)
    observer_error_limit_qp: int   # |e| <= 2**39 counts Q.16
    observer_period: FixedGain     # T: counts/s Q.8 -> counts Q.16 (|x| <= velocity_counts_limit_qv)
    observer_g1: FixedGain         # g1 = 2 (1 - r): counts Q.16 -> Q.16 (|x| <= 2**39)
    observer_g2: FixedGain         # g2 / T = (1 - r)**2 / T: counts Q.16 -> counts/s Q.8
    strain_rate_norm: FixedGain    # count difference -> Q.S, 1 / (T strain_rate_scale_counts_s)
    envelope_counts: int           # |encoder| > this -> FAULT(ENVELOPE), floor(envelope_hub_angle_rad / rad_per_count)
    envelope_velocity_qs: int      # |v_hub| > this (rad/s Q.S) -> FAULT(ENVELOPE)
    envelope_strain_counts: int    # |strain_i| > this -> FAULT(ENVELOPE)
    in_velocity: FixedGain         # rad/s Q.S -> Q15, 1 / velocity_scale_rad_s
    in_strain: FixedGain           # counts -> Q15, 1 / strain_scale_counts
    in_strain_rate: FixedGain      # count difference -> Q15, 1 / (T strain_rate_scale_counts_s)
    in_error: FixedGain            # rad Q.S -> Q15, 1 / error_scale_rad
    torque_nm: FixedGain           # Q15 fraction -> N*m Q.S, torque_limit_nm
    half_q: FixedGain              # Q.S -> Q.S, 0.5 Q (cost term of e^2)
    half_r: FixedGain              # 0.5 R
    half_s: FixedGain              # 0.5 S
    grad_e: FixedGain              # Q.S -> Q.S, -Q C2B
    grad_tau: FixedGain            # Q.S -> Q.S, R
    grad_v: FixedGain              # Q.S -> Q.S, kappa S C1B
    blend_tip: FixedGain           # Q.S -> Q.S, alpha (tip_blend)
    blend_hub: FixedGain           # Q.S -> Q.S, 1 - alpha
    half_w: FixedGain              # Q.S -> Q.S, 0.5 W (strain_rate_weight)
    grad_w: FixedGain              # Q.S -> Q.S, W C3B
    delta_limit: FixedGain         # Q.S -> Q.S, torque_limit_nm (d_o = dJ/dtau * limit * (1 - o^2))
    learning_rate: FixedGain       # Q.S -> Q.M

    @classmethod
    def from_config(cls, config: ControllerConfig) -> FixedParams:
        """Quantise the config; ``ValueError`` naming the constant if one does not fit its format."""
        f = config.formats
        s, w, m, p = f.signal_frac_bits, f.weight_frac_bits, f.master_frac_bits, f.preact_frac_bits
        v = VELOCITY_COUNTS_FRAC_BITS
        rpc = config.rad_per_count
        t = config.period_s
        inv_period_qv = to_fixed(1.0 / t, v, 1, INT32_MAX, "1 / period_s")
        counts_limit = math.ceil(2.0 ** (31 - s) / rpc * 2.0**v)
        pf = OBSERVER_POSITION_FRAC_BITS
        g1, g2 = observer_gains(t, config.velocity_observer_hz)
        strain_rate_per_count = 1.0 / (t * config.strain_rate_scale_counts_s)

        return cls(
            hidden_units=config.hidden_units,
            gauge_count=config.gauge_count,
            tip_from_truth=int(config.tip_source == "truth"),
            velocity_estimator=VELOCITY_ESTIMATORS.index(config.velocity_estimator),
            extended_cost=int(config.extended_cost),
            counts_per_rev=config.encoder_counts_per_rev,
            signal_frac_bits=s,
            weight_frac_bits=w,
            master_frac_bits=m,
            preact_frac_bits=p,
            preact_shift=w + Q15_SHIFT - p,
            master_shift=m - w,
            master_limit_qm=INT32_MAX << (m - w),
            update_limit_qm=2**UPDATE_LOG2,
            rad_per_count=make_gain(rpc, 0, s, 2**32, "rad_per_count"),
            tip_gain=tuple(make_gain(g, 0, s, 2**16, "tip_gain_rad_per_count[i]") for g in config.tip_gain_rad_per_count),
            inv_period_qv=inv_period_qv,
            tustin_state_limit_qv=2**TUSTIN_STATE_LOG2,
            velocity_counts_limit_qv=counts_limit,
            rad_per_count_v=make_gain(rpc, v, s, counts_limit, "rad_per_count"),
            rad_per_count_dt=make_gain(rpc / t, 0, s, 2**32, "rad_per_count / period_s"),
            velocity_alpha=make_gain(
                1.0 - math.exp(-2.0 * math.pi * config.velocity_filter_hz * t), s, s, 2**32, "velocity filter alpha"
            ),
            observer_error_limit_qp=2**OBSERVER_ERROR_LOG2,
            observer_period=make_gain(t, v, pf, counts_limit, "period_s (observer)"),
            observer_g1=make_gain(g1, pf, pf, 2**OBSERVER_ERROR_LOG2, "observer g1"),
            observer_g2=make_gain(g2 / t, pf, v, 2**OBSERVER_ERROR_LOG2, "observer g2 / period_s"),
            strain_rate_norm=make_gain(strain_rate_per_count, 0, s, 2**17, "1 / (period_s * strain_rate_scale_counts_s)"),
            envelope_counts=math.floor(config.envelope_hub_angle_rad / rpc),
            envelope_velocity_qs=to_fixed(config.envelope_hub_velocity_rad_s, s, 1, 2**62, "envelope_hub_velocity_rad_s"),
            envelope_strain_counts=config.envelope_strain_counts,
            in_velocity=make_gain(1.0 / config.velocity_scale_rad_s, s, Q15_SHIFT, 2**31, "1 / velocity_scale_rad_s"),
            in_strain=make_gain(1.0 / config.strain_scale_counts, 0, Q15_SHIFT, 2**16, "1 / strain_scale_counts"),
            in_strain_rate=make_gain(
                strain_rate_per_count, 0, Q15_SHIFT, 2**17, "1 / (period_s * strain_rate_scale_counts_s)"
            ),
            in_error=make_gain(1.0 / config.error_scale_rad, s, Q15_SHIFT, 2**31, "1 / error_scale_rad"),
            torque_nm=make_gain(config.torque_limit_nm, Q15_SHIFT, s, 2**15, "torque_limit_nm"),
            half_q=make_gain(0.5 * config.q, s, s, 2**31, "0.5 q"),
            half_r=make_gain(0.5 * config.r, s, s, 2**31, "0.5 r"),
            half_s=make_gain(0.5 * config.s, s, s, 2**31, "0.5 s"),
            grad_e=make_gain(-config.q * config.c2b, s, s, 2**31, "q * c2b"),
            grad_tau=make_gain(config.r, s, s, 2**31, "r"),
            grad_v=make_gain(config.velocity_gain * config.s * config.c1b, s, s, 2**31, "velocity_gain * s * c1b"),
            blend_tip=make_gain(config.tip_blend, s, s, 2**31, "tip_blend"),
            blend_hub=make_gain(1.0 - config.tip_blend, s, s, 2**31, "1 - tip_blend"),
            half_w=make_gain(0.5 * config.strain_rate_weight, s, s, 2**31, "0.5 strain_rate_weight"),
            grad_w=make_gain(config.strain_rate_weight * config.c3b, s, s, 2**31, "strain_rate_weight * c3b"),
            delta_limit=make_gain(config.torque_limit_nm, s, s, 2**31, "torque_limit_nm"),
            learning_rate=make_gain(config.learning_rate, s, m, 2**31, "learning_rate"),
        )


class FixedController(SafetyCommands):
    """Online-learning 9-H-1 tanh controller in fixed point (the firmware; C mirrors it).

    Inspectable integer state after each ``step`` (formats in the module docstring):
      w_hidden_qw / m_hidden_qm: hidden weights, row-major ``[j * 10 + i]``, column 9 the bias;
      w_output_qw / m_output_qm: output weights, element H the bias;
      x_q15, h_q15, o_q15 (this step) and x_prev_q15, h_prev_q15, o_prev_q15 (learned from);
      tustin_x_qv, observer_p_qp, observer_v_qv, v_hub_qs, encoder_prev, strain0_counts,
      strain_diff, first_sample (estimators);
      e_tip_qs, e_cost_qs (the error the cost weights: e_tip or e_blend), strain_rate_n_qs,
      tau_prev_qs, torque_prev_q15, dj_dtau_qs, cost_tip_qs, cost_torque_qs, cost_velocity_qs,
      cost_strain_rate_qs; weight_crc32, learn_steps, learning_enabled, prev_ran; safety.
    """

    def __init__(self, config: ControllerConfig, weights: Weights | None = None) -> None:
        self.config = config
        self.params = FixedParams.from_config(config)
        self.friction = FrictionParams.from_config(config)
        self.friction_enabled = self.friction.enabled
        h = config.hidden_units
        self.tanh = TanhTable(config.formats.preact_frac_bits)
        self.trig = TrigTable(config.encoder_counts_per_rev)
        self.crc = Crc32()
        weight_count = h * COLUMNS + h + 1
        self._crc_layout = struct.Struct(f"<{weight_count}i{weight_count}q")
        self._crc_bytes = bytearray(self._crc_layout.size)
        self._crc_split = 4 * weight_count  # bytes of the forward weights, then the masters
        self.safety = SafetyMonitor()
        self.sat = SatCounter()
        self.clamp = SatCounter()
        self.w_hidden_qw = [0] * (h * COLUMNS)
        self.w_output_qw = [0] * (h + 1)
        self.m_hidden_qm = [0] * (h * COLUMNS)
        self.m_output_qm = [0] * (h + 1)
        self.x_q15 = [0] * INPUT_COUNT
        self.x_prev_q15 = [0] * INPUT_COUNT
        self.h_q15 = [0] * h
        self.h_prev_q15 = [0] * h
        self.d_hidden_qs = [0] * h
        self.o_q15 = self.o_prev_q15 = 0
        self.learning_enabled = int(config.learning_enabled)
        self.learn_steps = 0
        self.weight_crc32 = 0
        self.forward_crc32 = self.master_crc32 = 0  # the image's two parts (``_weights_intact``)
        self.e_tip_qs = self.e_cost_qs = self.strain_rate_n_qs = self.dj_dtau_qs = 0
        self.cost_tip_qs = self.cost_torque_qs = self.cost_velocity_qs = self.cost_strain_rate_qs = 0
        full_state = FixedObserverParams.from_config(config) if config.full_state_cost else None
        self.observer = FixedStateObserver(full_state) if full_state is not None else None
        self._clear_estimators()
        self._clear_history()
        self.supervisor = FixedSupervisor(config)
        self.set_weights(initial_weights(config) if weights is None else weights)
        self.initial_masters = (list(self.m_hidden_qm), list(self.m_output_qm))  # the reset_weights target

    # -- weights (outside step) ----------------------------------------------------------
    def set_weights(self, weights: Weights) -> None:
        """Quantise float ``weights`` into the master (round half up) and load them (``restore_masters``)."""
        p = self.params
        if weights.hidden_units != p.hidden_units:
            raise ValueError(f"weights have {weights.hidden_units} hidden units; config.hidden_units = {p.hidden_units}")
        lim = p.master_limit_qm
        hidden = [to_fixed(float(weights.hidden[j, i]), p.master_frac_bits, -lim, lim, f"Weights.hidden[{j},{i}]")
                  for j in range(p.hidden_units) for i in range(COLUMNS)]
        output = [to_fixed(float(weights.output[j]), p.master_frac_bits, -lim, lim, f"Weights.output[{j}]")
                  for j in range(p.hidden_units + 1)]
        self.restore_masters(hidden, output)

    def restore_masters(self, hidden_qm: list[int], output_qm: list[int]) -> None:
        """Load master weights (Q.M, within the forward range), re-derive the forward weights, store
        the CRC; the supervisor takes them as its good snapshot (C ``flexctl_restore_weights``)."""
        shift = self.params.master_shift
        self.m_hidden_qm[:] = hidden_qm
        self.m_output_qm[:] = output_qm
        self.w_hidden_qw[:] = [rshift_round(m, shift) for m in self.m_hidden_qm]
        self.w_output_qw[:] = [rshift_round(m, shift) for m in self.m_output_qm]
        self._seal()
        self.supervisor.snapshot(self)

    @property
    def weights(self) -> Weights:
        """The master weights as float ``Weights`` (a new object; for saving and comparison)."""
        p = self.params
        hidden = [[to_float(self.m_hidden_qm[j * COLUMNS + i], p.master_frac_bits) for i in range(COLUMNS)] for j in range(p.hidden_units)]
        output = [to_float(m, p.master_frac_bits) for m in self.m_output_qm]
        return Weights(hidden, output)

    # -- Controller protocol -------------------------------------------------------------
    def step(self, measurement: Measurement) -> Command:
        """One control period (docs/controller.md steps 1-8), integers only."""
        safety = self.safety
        if safety.state != ControllerState.FAULT:
            learns = safety.state == ControllerState.RUN and self.prev_ran and self.learning_enabled
            if not self._weights_intact(bool(learns)):
                safety.fault(FaultCode.WEIGHT_CHECKSUM)
        self._front_end(measurement)
        if self._outside_envelope(measurement):
            safety.fault(FaultCode.ENVELOPE)
        self._cost_terms()
        run = safety.state == ControllerState.RUN
        if run and self.prev_ran and self.learning_enabled:
            self._learn()
            self.supervisor.after_learn(self)
        self._fill_inputs(measurement)
        self._forward()
        if run:
            learned_q15 = self.supervisor.law_q15(self) if self.supervisor.law_active else self.o_q15
            q15, clipped = self._compensate_friction(measurement, learned_q15)
            if self.clamp.count or clipped:
                safety.count_clamp()
        else:
            learned_q15 = q15 = 0
        self.clamp.count = 0
        self.torque_prev_q15 = learned_q15
        self.tau_prev_qs = sat32(mul_gain(learned_q15, self.params.torque_nm), self.sat)
        self.prev_ran = int(run)
        self.x_q15, self.x_prev_q15 = self.x_prev_q15, self.x_q15
        self.h_q15, self.h_prev_q15 = self.h_prev_q15, self.h_q15
        self.o_prev_q15 = self.o_q15
        if self.sat.count:
            safety.count_saturations(self.sat.count)
            self.sat.count = 0
        return Command(q15, safety.state)

    def reset(self) -> None:
        """Clear a FAULT, the estimators and the previous-step memory; back to READY. Weights kept."""
        self.safety.reset()
        self._clear_estimators()
        self._clear_history()

    def set_learning(self, enabled: bool) -> None:
        """Freeze (False) or resume (True) online learning (resuming ends a supervisor's fixed-gain fallback)."""
        self.learning_enabled = int(bool(enabled))
        if enabled:
            self.supervisor.resume()

    def status(self) -> dict[str, int]:
        """The integers of ``flexctl_status_t`` (``c_contract.STATUS_FIELDS``), by field name."""
        return {
            **self.safety.counters(),
            "learning_enabled": self.learning_enabled,
            "signal_frac_bits": self.params.signal_frac_bits,
            "weight_crc32": self.weight_crc32,
            "learn_steps": self.learn_steps,
            "cost_tip_qs": self.cost_tip_qs,
            "cost_torque_qs": self.cost_torque_qs,
            "cost_velocity_qs": self.cost_velocity_qs,
            "cost_strain_rate_qs": self.cost_strain_rate_qs,
            "e_tip_qs": self.e_tip_qs,
            "v_hub_qs": self.v_hub_qs,
            "dj_dtau_qs": self.dj_dtau_qs,
            "tau_prev_qs": self.tau_prev_qs,
            "torque_q15": self.torque_prev_q15,
            **self.supervisor.status(),
        }

    def telemetry(self) -> dict[str, float | int]:
        """Float twin's keys (cost J and terms, e_tip, v_hub, torque, weight norm) plus the status
        integers with their formats (``*_qs``: Q.S): ``c_contract.telemetry``."""
        w = self.params.weight_frac_bits
        norm = math.sqrt(sum(to_float(x, w) ** 2 for x in self.w_hidden_qw + self.w_output_qw))
        return telemetry(self.status(), norm)

    # -- step internals -------------------------------------------------------------------
    def _checksum(self) -> int:
        """CRC-32 of the forward weights (int32 LE, hidden then output) and the masters (int64 LE).

        The words are packed into the preallocated ``_crc_bytes`` and run through
        ``zlib.crc32``: the same CRC-32 as the table-driven ``self.crc`` (``Crc32``, the
        algorithm the C runs), at a fraction of the CPython cost.
        """
        self._crc_layout.pack_into(self._crc_bytes, 0, *self.w_hidden_qw, *self.w_output_qw,
                                   *self.m_hidden_qm, *self.m_output_qm)
        return zlib.crc32(self._crc_bytes)

    def _part_crcs(self) -> tuple[int, int]:
        """CRC-32 of the forward part and of the master part of the image (C: their two CRC registers)."""
        self._checksum()
        view = memoryview(self._crc_bytes)
        return zlib.crc32(view[:self._crc_split]), zlib.crc32(view[self._crc_split:])

    def _seal(self) -> None:
        """Store the image CRC and its two parts for the weights as they are (after a restore or a learning step)."""
        self.forward_crc32, self.master_crc32 = self._part_crcs()
        self.weight_crc32 = zlib.crc32(memoryview(self._crc_bytes)[self._crc_split:], self.forward_crc32)

    def _weights_intact(self, learns: bool) -> bool:
        """The check before a weight is used (C ``weights_intact``, docs/firmware-cost.md "Weight integrity"):
        a learning step uses the masters and the output forward weights and re-derives every forward
        weight, so it checks the masters' CRC and that each output weight is its master rounded; any
        other step uses only the forward weights and checks their CRC."""
        forward_crc, master_crc = self._part_crcs()
        if not learns:
            return forward_crc == self.forward_crc32
        shift = self.params.master_shift
        derived = all(w == rshift_round(m, shift) for w, m in zip(self.w_output_qw, self.m_output_qm))
        return master_crc == self.master_crc32 and derived

    def _front_end(self, m: Measurement) -> None:
        """Steps 1-3: tip error and cost error (Q.S), hub velocity (Q.S), strain of gauge 0, its
        difference and (extended cost) its normalised rate (Q.S)."""
        p = self.params
        sat = self.sat
        adc = m.strain_adc
        if len(adc) != p.gauge_count:
            raise ValueError(f"Measurement.strain_adc has {len(adc)} readings; the configuration has {p.gauge_count} gauges")
        check_int("Measurement.encoder_counts", m.encoder_counts, INT32_MIN, INT32_MAX)
        check_int("Measurement.setpoint_counts", m.setpoint_counts, INT32_MIN, INT32_MAX)
        offsets = self.config.strain_offset_counts
        correction = 0
        for i in range(p.gauge_count):
            check_int("Measurement.strain_adc[i]", adc[i], INT16_MIN, INT16_MAX)
            correction += mul_gain(adc[i] - offsets[i], p.tip_gain[i])
        strain0 = adc[0] - offsets[0]
        if p.tip_from_truth:
            if m.tip_truth_counts is None:
                raise ValueError("Measurement.tip_truth_counts is None; tip_source='truth' needs it")
            check_int("Measurement.tip_truth_counts", m.tip_truth_counts, INT32_MIN, INT32_MAX)
            e = mul_gain(m.setpoint_counts - m.tip_truth_counts, p.rad_per_count)
        else:
            e = mul_gain(m.setpoint_counts - m.encoder_counts, p.rad_per_count) - correction
        self.e_tip_qs = sat32(e, sat)
        if self.first_sample:
            self._start_estimators(m.encoder_counts, strain0)
        self.strain_diff = strain0 - self.strain0_counts
        self.strain0_counts = strain0
        if p.velocity_estimator == VELOCITY_TUSTIN:
            self.v_hub_qs = self._tustin(m.encoder_counts)
        elif p.velocity_estimator == VELOCITY_FILTERED:
            self.v_hub_qs = self._filtered(m.encoder_counts)
        else:
            self.v_hub_qs = self._observer(m.encoder_counts)
        self.encoder_prev = m.encoder_counts
        if self.observer is not None:
            self._observe(m)
        elif p.extended_cost:
            e_hub = sat32(mul_gain(m.setpoint_counts - m.encoder_counts, p.rad_per_count), sat)
            self.e_cost_qs = sat32(mul_gain(self.e_tip_qs, p.blend_tip) + mul_gain(e_hub, p.blend_hub), sat)
            self.strain_rate_n_qs = sat32(mul_gain(self.strain_diff, p.strain_rate_norm), sat)
        else:
            self.e_cost_qs = self.e_tip_qs
            self.strain_rate_n_qs = 0

    def _observe(self, m: Measurement) -> None:
        """Full-state cost: the observer step (``firmware_model.observer``) on y = [hub - desired (rad Q.S),
        offset-removed strains (counts)] and the previous learned torque (N*m Q.S); a gauge at its ADC rail: the
        encoder-only correction."""
        p = self.params
        sat = self.sat
        observer = self.observer
        delta_qs = sat32(mul_gain(observer.desired_delta(m.setpoint_counts), p.rad_per_count), sat)
        hub_error_qs = sat32(mul_gain(m.encoder_counts - m.setpoint_counts, p.rad_per_count), sat)
        offsets = self.config.strain_offset_counts
        strains = [m.strain_adc[i] - offsets[i] for i in range(p.gauge_count)]
        observer.update(delta_qs, hub_error_qs, strains, self.tau_prev_qs, sat, strain_at_rail(m.strain_adc))

    def _compensate_friction(self, m: Measurement, learned_q15: int) -> tuple[int, bool]:
        """Step 7 with ``friction_compensation`` on: learned torque + the friction feed-forward at v_hub,
        e_hub = setpoint - encoder and tip - hub = e_hub - e_tip (rad Q.S, clamped uncounted), saturated after the
        sum; else the learned torque."""
        if not self.friction_enabled:
            return learned_q15, False
        e_hub = sat32(mul_gain(m.setpoint_counts - m.encoder_counts, self.params.rad_per_count), None)
        deflection = sat32(e_hub - self.e_tip_qs, None)
        return add_feedforward_q15(learned_q15, feedforward_q15(self.friction, self.v_hub_qs, e_hub, learned_q15, deflection))

    def _outside_envelope(self, m: Measurement) -> bool:
        """|encoder| [counts], |v_hub| [Q.S] or any |strain| [counts] beyond the envelope."""
        p = self.params
        if abs(m.encoder_counts) > p.envelope_counts or abs(self.v_hub_qs) > p.envelope_velocity_qs:
            return True
        offsets = self.config.strain_offset_counts
        return any(abs(m.strain_adc[i] - offsets[i]) > p.envelope_strain_counts for i in range(p.gauge_count))

    def _start_estimators(self, encoder_counts: int, strain0: int) -> None:
        """First sample: Tustin state y/T (constant angle -> v = 0), observer at y with v = 0,
        previous samples = this one."""
        self.tustin_x_qv = self.params.inv_period_qv * encoder_counts
        self.observer_p_qp = encoder_counts * (1 << OBSERVER_POSITION_FRAC_BITS)
        self.observer_v_qv = 0
        self.encoder_prev = encoder_counts
        self.strain0_counts = strain0
        self.first_sample = 0

    def _tustin(self, y_counts: int) -> int:
        """Eq. 5 in counts/s Q.8 (exact when 1/T * 2**8 is an integer); returns v in rad/s Q.S.

        The state is saturated at +-2**60 (counted): only an encoder alternating between far
        extremes at Nyquist gets there, and ``-2 x + 2k y`` then still fits int64.
        """
        p = self.params
        two_over_t_y = 2 * p.inv_period_qv * y_counts
        x = self.tustin_x_qv
        v_qv = -2 * x + two_over_t_y
        self.tustin_x_qv = sat_abs(-x + two_over_t_y, p.tustin_state_limit_qv, self.sat)
        v_qv = sat_abs(v_qv, p.velocity_counts_limit_qv, self.sat)
        return sat32(mul_gain(v_qv, p.rad_per_count_v), self.sat)

    def _observer(self, y_counts: int) -> int:
        """Tracking observer in counts: ``e = wrap(y - p)``, ``p += T v + g1 e``, ``v += (g2/T) e``.

        Position Q.16 counts wrapped to 48 bits (the encoder's int32 circle), error saturated
        at 2**23 counts, velocity counts/s Q.8 saturated like Tustin's; returns v in rad/s Q.S.
        """
        p = self.params
        sat = self.sat
        e = wrap_signed(y_counts * (1 << OBSERVER_POSITION_FRAC_BITS) - self.observer_p_qp, OBSERVER_POSITION_BITS)
        e = sat_abs(e, p.observer_error_limit_qp, sat)
        v_qv = self.observer_v_qv
        position = self.observer_p_qp + mul_gain(v_qv, p.observer_period) + mul_gain(e, p.observer_g1)
        self.observer_p_qp = wrap_signed(position, OBSERVER_POSITION_BITS)
        v_qv = sat_abs(v_qv + mul_gain(e, p.observer_g2), p.velocity_counts_limit_qv, sat)
        self.observer_v_qv = v_qv
        return sat32(mul_gain(v_qv, p.rad_per_count_v), sat)

    def _filtered(self, y_counts: int) -> int:
        """Backward difference [rad/s Q.S] and first-order low-pass ``v += a (v_raw - v)``."""
        p = self.params
        raw = sat32(mul_gain(y_counts - self.encoder_prev, p.rad_per_count_dt), self.sat)
        v = self.v_hub_qs
        return sat32(v + mul_gain(raw - v, p.velocity_alpha), self.sat)

    def _cost_terms(self) -> None:
        """Cost terms 0.5 Q e^2, 0.5 R tau_prev^2, 0.5 S v^2 (and extended: 0.5 W sdot_n^2) in Q.S."""
        p = self.params
        sat = self.sat
        s = p.signal_frac_bits
        if self.observer is not None:
            self._full_state_cost_terms()
            return
        self.cost_tip_qs = weighted_square_qs(self.e_cost_qs, p.half_q, s, sat)
        self.cost_torque_qs = weighted_square_qs(self.tau_prev_qs, p.half_r, s, sat)
        self.cost_velocity_qs = weighted_square_qs(self.v_hub_qs, p.half_s, s, sat)
        self.cost_strain_rate_qs = weighted_square_qs(self.strain_rate_n_qs, p.half_w, s, sat) if p.extended_cost else 0

    def _full_state_cost_terms(self) -> None:
        """Full-state cost: the state terms ``sum 0.5 W_i z_i^2`` (saturating sum; reported as cost_tip_qs)
        and 0.5 R tau_prev^2, in Q.S; the velocity and strain-rate terms are 0."""
        p = self.params
        sat = self.sat
        s = p.signal_frac_bits
        total = 0
        for z, half_w in zip(self.observer.z_qs, self.observer.params.half_w):
            total = sat32(total + weighted_square_qs(z, half_w, s, sat), sat)
        self.cost_tip_qs = total
        self.cost_torque_qs = weighted_square_qs(self.tau_prev_qs, p.half_r, s, sat)
        self.cost_velocity_qs = self.cost_strain_rate_qs = 0

    def _cost_derivative_qs(self) -> int:
        """dJ/dtau in Q.S: Eq. 9 (``-Q C2B e + R tau + kappa S C1B v`` [+ W C3B sdot_n]) or, full-state,
        ``R tau + sum_i (W_i b_i) z_i + (W_0 b_0) shift`` (``firmware_model.observer``); saturating int64 sum in that
        order, then int32."""
        p = self.params
        sat = self.sat
        observer = self.observer
        if observer is not None:
            dj = mul_gain(self.tau_prev_qs, p.grad_tau)
            for z, grad in zip(observer.z_qs, observer.params.grad):
                dj = add64_sat(dj, mul_gain(z, grad), sat)
            return sat32(add64_sat(dj, mul_gain(observer.shift_qs, observer.params.grad[0]), sat), sat)
        dj = add64_sat(mul_gain(self.e_cost_qs, p.grad_e), mul_gain(self.tau_prev_qs, p.grad_tau), sat)
        dj = add64_sat(dj, mul_gain(self.v_hub_qs, p.grad_v), sat)
        if p.extended_cost:
            dj = add64_sat(dj, mul_gain(self.strain_rate_n_qs, p.grad_w), sat)
        return sat32(dj, sat)

    def _learn(self) -> None:
        """Step 4: Eq. 9 output error, deltas with the old W2, master updates, forward re-derived."""
        p = self.params
        sat = self.sat
        dj = self._cost_derivative_qs()
        self.dj_dtau_qs = dj
        scaled = sat32(mul_gain(dj, p.delta_limit), sat)
        d_o = sat32(rshift_round(scaled * dtanh_q15(self.o_prev_q15), Q15_SHIFT), sat)
        h_prev = self.h_prev_q15
        d_hidden = self.d_hidden_qs
        w_output = self.w_output_qw
        for j in range(p.hidden_units):
            back = sat32(rshift_round(d_o * w_output[j], p.weight_frac_bits), sat)
            d_hidden[j] = sat32(rshift_round(back * dtanh_q15(h_prev[j]), Q15_SHIFT), sat)
        step_o = sat_abs(mul_gain(d_o, p.learning_rate), p.update_limit_qm, sat)
        self._descend(self.m_output_qm, w_output, 0, step_o, h_prev)
        x_prev = self.x_prev_q15
        for j, d in enumerate(d_hidden):
            step_h = sat_abs(mul_gain(d, p.learning_rate), p.update_limit_qm, sat)
            self._descend(self.m_hidden_qm, self.w_hidden_qw, j * COLUMNS, step_h, x_prev)
        self._seal()
        self.learn_steps += 1

    def _descend(self, master: list[int], forward: list[int], start: int, step_qm: int, inputs: list[int]) -> None:
        """One neuron: weights ``k = start + i`` for each Q15 input ``inputs[i]``, then its bias.

        ``master[k] -= rshift_round(step * x_i, 15)`` (Q.M; the bias input is exactly 1.0, so
        ``master[bias] -= step``), clamped to the forward range (counted in ``sat``); then
        ``forward[k] = rshift_round(master[k], M - W)``. The clamp keeps that inside int32, so
        no second saturation. Rounding shifts are written ``(x + half) >> s``, equal to
        ``rshift_round`` for every int (Python ints do not overflow).
        """
        p = self.params
        limit = p.master_limit_qm
        shift = p.master_shift
        half = (1 << shift) >> 1
        sat = self.sat
        k = start
        for x in inputs:
            m = master[k] - ((step_qm * x + Q15_HALF) >> Q15_SHIFT)
            if m > limit or m < -limit:
                m = sat_abs(m, limit, sat)
            master[k] = m
            forward[k] = (m + half) >> shift
            k += 1
        m = sat_abs(master[k] - step_qm, limit, sat)
        master[k] = m
        forward[k] = (m + half) >> shift

    def _fill_inputs(self, m: Measurement) -> None:
        """Step 5: the nine Q15 inputs; clips of the scaled signals count as saturations. With the
        full-state cost the observer's n states take inputs 0..n-1 (those signals are not formed)."""
        p = self.params
        sat = self.sat
        trig = self.trig
        x = self.x_q15
        n = 0
        if self.observer is not None:
            for n, (z, gain) in enumerate(zip(self.observer.z_qs, self.observer.params.inputs), start=1):
                x[n - 1] = sat16(mul_gain(z, gain), sat)
        if n < 4:
            sines = (trig.sin_q15(m.setpoint_counts), trig.cos_q15(m.setpoint_counts),
                     trig.sin_q15(m.encoder_counts), trig.cos_q15(m.encoder_counts))
            x[n:4] = sines[n:]
        if n < 5:
            x[4] = sat16(mul_gain(self.v_hub_qs, p.in_velocity), sat)
        if n < 6:
            x[5] = sat16(mul_gain(self.strain0_counts, p.in_strain), sat)
        if n < 7:
            x[6] = sat16(mul_gain(self.strain_diff, p.in_strain_rate), sat)
        if n < 8:
            x[7] = sat16(mul_gain(self.e_tip_qs, p.in_error), sat)
        x[8] = self.torque_prev_q15

    def _forward(self) -> None:
        """Step 6: int32 Q.W weights x Q15 activations -> int64 Q(W+15) -> Q.P -> tanh table.

        The dot products are plain sums: with int32 weights and int16 activations they stay
        below 2**52 (docs/fixed-point.md, accumulator widths), so ``mac64`` can never
        saturate on them: the sum is the same (the C ``dot_q15`` sums plainly too).
        """
        p = self.params
        sat = self.sat
        tanh_q15 = self.tanh.q15
        w = self.w_hidden_qw
        x = self.x_q15
        hid = self.h_q15
        shift = p.preact_shift
        for j in range(p.hidden_units):
            row = j * COLUMNS
            bias = row + INPUT_COUNT
            acc = (w[bias] << Q15_SHIFT) + sum(map(operator.mul, w[row:bias], x))
            hid[j] = tanh_q15(sat32(rshift_round(acc, shift), sat))
        wo = self.w_output_qw
        h = p.hidden_units
        acc = (wo[h] << Q15_SHIFT) + sum(map(operator.mul, wo[:h], hid))
        pre = sat32(rshift_round(acc, shift), sat)
        self.o_q15 = sat16(rshift_round(self.tanh.q30(pre), TABLE_FRAC_BITS - Q15_SHIFT), self.clamp)

    def _clear_estimators(self) -> None:
        self.first_sample = 1
        self.tustin_x_qv = 0
        self.observer_p_qp = self.observer_v_qv = 0
        self.v_hub_qs = 0
        self.encoder_prev = 0
        self.strain0_counts = self.strain_diff = 0
        if self.observer is not None:
            self.observer.reset()

    def _clear_history(self) -> None:
        self.prev_ran = 0
        self.o_prev_q15 = 0
        self.torque_prev_q15 = 0
        self.tau_prev_qs = 0

    # -- run-time parameters and weight reset (outside step) ----------------------------------
    def set_parameter(self, name: str, value: float) -> bool:
        """Set run-time parameter ``name`` (``RUNTIME_PARAMETERS``: q, r, s, learning_rate, c1b, c2b,
        tip_blend, strain_rate_weight, c3b).

        ``ValueError`` (checked first, in every state) naming the field and its range when
        ``value`` is outside ``ControllerConfig``'s range or a derived constant does not fit its
        format; False outside INIT/READY. Nothing changes in either case. The integer constants
        are re-derived by ``FixedParams.from_config`` — the host tool's job for an MCU; the C
        port receives the same integers (``CController.set_parameter``).
        """
        config = self.config.with_parameter(name, value)
        params = FixedParams.from_config(config)
        if not self.safety.parameters_writable:
            return False
        self.config, self.params = config, params
        return True

    def set_friction_compensation(self, enabled: bool) -> bool:
        """Switch the friction feed-forward on or off (its constants stay the configuration's); only in INIT or
        READY (False otherwise, nothing changed), so a running command never jumps by the friction."""
        if not self.safety.parameters_writable:
            return False
        self.friction_enabled = int(bool(enabled))
        return True

    def reset_weights(self) -> bool:
        """Back to the weights of construction (masters, forward re-derived, CRC re-stored); False in RUN."""
        if not self.safety.weights_resettable:
            return False
        self.restore_masters(*self.initial_masters)
        return True


def weighted_square_qs(x_qs: int, c: FixedGain, frac_bits: int, sat: SatCounter) -> int:
    """``c * x**2`` of a Q.S int32 in Q.S: ``(c x)`` saturated to int32, times ``x`` in int64, rounded."""
    cx = sat32(mul_gain(x_qs, c), sat)
    return sat32(rshift_round(cx * x_qs, frac_bits), sat)


def check_int(name: str, value: int, low: int, high: int) -> None:
    """``ValueError`` unless ``value`` is an int in [low, high] (the field's C type)."""
    if not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} is out of range; allowed {low} <= {name} <= {high}")
