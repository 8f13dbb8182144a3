"""The learning supervisor: freeze learning and fall back to the last good weights when it diverges.

Runs after every learning step (docs/controller.md step 4, "Learning supervisor"), and only then:
outside learning nothing can diverge, and nothing is spent.

- **Cost trend.** ``J`` is the step's cost (the sum of the four cost terms the telemetry reports,
  computed before the update: the cost of the torque the step learns from). A first-order filter
  per learning step, ``J_f <- J_f + a (J - J_f)``, ``a = 1 - exp(-T / supervisor_cost_tau_s)``,
  smooths it; the trend is ``J_f - J_snap``, ``J_snap`` the value of ``J_f`` when the last good
  snapshot was taken. It is out of bounds when ``J_f - J_snap > supervisor_cost_rise_max``.
- **Weight norm.** The Euclidean norm of every forward weight and bias (the weights the network
  runs on); out of bounds when it exceeds ``supervisor_weight_norm_max``.
- **Trip** (either out of bounds): learning is frozen (``learning_enabled`` = 0; the host may
  enable it again), ``freezes`` is counted, and the weights fall back to the last good snapshot
  if its CRC-32 (kept with it in RAM) still matches (``fallbacks``), else to the weights the
  controller was built with (flash; ``crc_mismatches``); ``J_f`` restarts from ``J_snap``. The
  fallback takes effect in the same step: its torque comes from the restored weights.
- **Fixed-gain fallback** (``supervisor_fallback = "fixed_gain"``): on a trip the weights are restored
  as above, and from that step on the torque comes from the fixed-gain law of ``baseline.py``,
  ``tau = kp e_tip - kd v_hub - ks sdot`` (``fallback_*`` gains), until learning is switched on
  again (``set_learning(True)``: the network, on the restored weights, commands again).
- **Good snapshot.** After ``snapshot_steps = max(1, round(supervisor_snapshot_s / T))`` learning
  steps without a trip, the weights then in use are good: their masters are copied with their CRC
  and ``J_snap <- J_f``. Every weight load (construction, ``set_weights``, ``reset_weights``, a
  fallback) is a snapshot too. A slow rise of less than ``supervisor_cost_rise_max`` per snapshot
  interval is therefore accepted by design (a reference step raises the cost too).

Fixed point (``FixedSupervisor``, the C ``flexctl_supervisor.c`` bit for bit): ``J`` and ``J_f``
are int32 Q.S (``sat32``; ``a`` a ``FixedGain``, deadband ``0.5 / a`` LSB), the trend an int64
difference compared with ``cost_rise_limit_qs``; the squared norm is the int64 sum of the forward
weights rounded to Q.n, n = ``min(NORM_FRAC_BITS, W - 5)``, squared, compared with
``floor(norm_max**2 * 2**(2 n))`` (|w| < 2**(31 - W) so a rounded weight is below 2**26, its
square below 2**52 and the sum of at most 353 below 2**61: a plain sum, no saturation). None of
the watching arithmetic counts as a saturation (it is not part of the signal path; the fixed-gain
law's is). ``FloatSupervisor`` is the float64 twin (a trip exactly at a bound may differ by the
rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from firmware_model.config import NETWORK_INPUTS, ControllerConfig
from firmware_model.fixed import FixedGain, add64_sat, make_gain, mul_gain, rshift_round, sat16, sat32
from firmware_model.network import weight_checksum, weight_norm
from firmware_model.tables import CRC32_INIT, Crc32
from firmware_model.weights import Weights

if TYPE_CHECKING:
    from firmware_model.fixed_controller import FixedController
    from firmware_model.float_controller import FloatController

NORM_FRAC_BITS = 12
"""Fractional bits of the weights the fixed-point norm squares (at most; ``W - 5`` for W < 17, so that the
sum of the squares fits int64 for every format: module docstring)."""
COST_RISE_LIMIT_QS_MAX = 2**33
"""``cost_rise_limit_qs`` is clamped here: beyond any difference of two int32 (the check is then off)."""
COUNTER_MAX = 2**32 - 1


def fixed_gain_torque(kp_nm_per_rad: float, kd_nm_s_per_rad: float, ks_nm_s_per_count: float, limit_nm: float,
                      e_tip_rad: float, v_hub_rad_s: float, strain_rate_counts_s: float) -> tuple[float, bool]:
    """The fixed law ``kp e - kd v - ks sdot`` [N*m] clamped to +-``limit_nm``, and whether it was clamped
    (the ``BaselineController``'s law, and the float supervisor's fixed-gain fallback)."""
    tau = kp_nm_per_rad * e_tip_rad - kd_nm_s_per_rad * v_hub_rad_s
    tau -= ks_nm_s_per_count * strain_rate_counts_s
    clamped = abs(tau) > limit_nm
    return max(-limit_nm, min(limit_nm, tau)), clamped


def cost_alpha(config: ControllerConfig) -> float:
    """The cost filter's ``a = 1 - exp(-T / supervisor_cost_tau_s)`` (dimensionless, per learning step)."""
    return 1.0 - math.exp(-config.period_s / config.supervisor_cost_tau_s)


def snapshot_steps(config: ControllerConfig) -> int:
    """Learning steps between good snapshots: ``max(1, round(supervisor_snapshot_s / period_s))``."""
    return max(1, round(config.supervisor_snapshot_s / config.period_s))


@dataclass(frozen=True)
class SupervisorParams:
    """The supervisor's integer constants (C ``flexctl_supervisor_params_t``), from a ``ControllerConfig``."""

    enabled: int              # 1: supervise every learning step
    norm_shift: int           # Q.W forward weight -> Q.n (n = min(NORM_FRAC_BITS, W - 5)): W - n >= 5
    norm_sq_limit: int        # floor(supervisor_weight_norm_max**2 * 2**(2 n)), int64
    cost_alpha: FixedGain     # a = 1 - exp(-T / tau): Q.S -> Q.S (|x| <= 2**32)
    cost_rise_limit_qs: int   # min(round(supervisor_cost_rise_max * 2**S), 2**33), int64
    snapshot_steps: int       # learning steps between good snapshots (uint32)
    fixed_gain: int           # 1: supervisor_fallback = "fixed_gain"
    law_kp: FixedGain         # kp / limit: tip error rad Q.S -> Q15 torque fraction
    law_kd: FixedGain         # -kd / limit: hub velocity rad/s Q.S -> Q15
    law_ks: FixedGain         # -ks / (T limit): strain difference counts (|x| <= 2**17) -> Q15

    @classmethod
    def from_config(cls, config: ControllerConfig) -> SupervisorParams:
        """Quantise the ``supervisor_*`` fields of ``config``."""
        s, w = config.formats.signal_frac_bits, config.formats.weight_frac_bits
        n = min(NORM_FRAC_BITS, w - 5)
        limit = config.torque_limit_nm
        return cls(
            enabled=int(config.supervisor_enabled),
            norm_shift=w - n,
            norm_sq_limit=math.floor(config.supervisor_weight_norm_max**2 * 2.0 ** (2 * n)),
            cost_alpha=make_gain(cost_alpha(config), s, s, 2**32, "1 - exp(-period_s / supervisor_cost_tau_s)"),
            cost_rise_limit_qs=min(math.floor(config.supervisor_cost_rise_max * 2.0**s + 0.5), COST_RISE_LIMIT_QS_MAX),
            snapshot_steps=snapshot_steps(config),
            fixed_gain=int(config.supervisor_fallback == "fixed_gain"),
            law_kp=make_gain(config.fallback_kp_nm_per_rad / limit, s, 15, 2**31, "fallback_kp_nm_per_rad / torque_limit_nm"),
            law_kd=make_gain(-config.fallback_kd_nm_s_per_rad / limit, s, 15, 2**31,
                             "fallback_kd_nm_s_per_rad / torque_limit_nm"),
            law_ks=make_gain(-config.fallback_ks_nm_s_per_count / (config.period_s * limit), 0, 15, 2**17,
                             "fallback_ks_nm_s_per_count / (period_s * torque_limit_nm)"),
        )


class _Counters:
    """``freezes`` (trips), ``fallbacks`` (to the good snapshot), ``crc_mismatches`` (snapshot failed its
    CRC: fallback to the initial weights); uint32, saturating."""

    def __init__(self, fixed_gain: int) -> None:
        self.freezes = self.fallbacks = self.crc_mismatches = 0
        self.since_snapshot = 0
        self.fixed_gain = fixed_gain
        self.law_active = 0

    def counters(self) -> dict[str, int]:
        return {"supervisor_law_active": self.law_active, "supervisor_freezes": self.freezes,
                "supervisor_fallbacks": self.fallbacks, "supervisor_crc_mismatches": self.crc_mismatches}

    def resume(self) -> None:
        """Learning switched on (``set_learning(True)``): the network commands again."""
        self.law_active = 0

    def _trip(self, snapshot_ok: bool) -> None:
        self.law_active = int(self.fixed_gain)
        self.freezes = min(self.freezes + 1, COUNTER_MAX)
        if snapshot_ok:
            self.fallbacks = min(self.fallbacks + 1, COUNTER_MAX)
        else:
            self.crc_mismatches = min(self.crc_mismatches + 1, COUNTER_MAX)
        self.since_snapshot = 0

    def _snapshot_due(self, steps: int) -> bool:
        self.since_snapshot += 1
        return self.since_snapshot >= steps


class FixedSupervisor(_Counters):
    """The supervisor of a ``FixedController``, in integers (see module docstring).

    State: cost_filtered_qs, cost_snapshot_qs (J_f, J_snap; int32 Q.S), since_snapshot,
    snapshot_hidden_qm / snapshot_output_qm (the good masters), snapshot_crc32, the counters.
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.params = SupervisorParams.from_config(config)
        super().__init__(self.params.fixed_gain)
        h = config.hidden_units
        self.crc = Crc32()
        self.cost_filtered_qs = self.cost_snapshot_qs = 0
        self.snapshot_hidden_qm = [0] * (h * (NETWORK_INPUTS + 1))
        self.snapshot_output_qm = [0] * (h + 1)
        self.snapshot_crc32 = 0

    def snapshot(self, ctl: FixedController) -> None:
        """The controller's masters become the good snapshot (CRC-32 stored), ``J_snap <- J_f``."""
        self.snapshot_hidden_qm[:] = ctl.m_hidden_qm
        self.snapshot_output_qm[:] = ctl.m_output_qm
        self.snapshot_crc32 = self._crc()
        self.cost_snapshot_qs = self.cost_filtered_qs
        self.since_snapshot = 0

    def after_learn(self, ctl: FixedController) -> None:
        """Filter the cost, check both bounds; trip (freeze, fallback) or count towards a snapshot."""
        p = self.params
        if not p.enabled:
            return
        j = sat32(ctl.cost_tip_qs + ctl.cost_torque_qs + ctl.cost_velocity_qs + ctl.cost_strain_rate_qs, None)
        jf = self.cost_filtered_qs
        jf = sat32(jf + mul_gain(j - jf, p.cost_alpha), None)
        self.cost_filtered_qs = jf
        if self.norm_sq(ctl) > p.norm_sq_limit or jf - self.cost_snapshot_qs > p.cost_rise_limit_qs:
            ctl.learning_enabled = 0
            ok = self._crc() == self.snapshot_crc32
            self._trip(ok)
            self.cost_filtered_qs = self.cost_snapshot_qs
            if ok:
                ctl.restore_masters(self.snapshot_hidden_qm, self.snapshot_output_qm)
            else:
                ctl.restore_masters(*ctl.initial_masters)
        elif self._snapshot_due(p.snapshot_steps):
            self.snapshot(ctl)

    def norm_sq(self, ctl: FixedController) -> int:
        """Sum of the squares of the forward weights rounded to Q.n, in Q.(2 n) (int64; cannot overflow)."""
        shift = self.params.norm_shift
        return sum(rshift_round(w, shift) ** 2 for w in ctl.w_hidden_qw + ctl.w_output_qw)

    def law_q15(self, ctl: FixedController) -> int:
        """The fixed-gain law's command (Q15 of the torque limit): ``kp e_tip - kd v_hub - ks sdot`` from the
        step's Q.S tip error and hub velocity and gauge 0's count difference, summed with ``add64_sat`` (counted
        in ``ctl.sat``), ``sat16`` into ``ctl.clamp`` (a torque clamp; the network's own clamp is dropped)."""
        p = self.params
        acc = add64_sat(mul_gain(ctl.e_tip_qs, p.law_kp), mul_gain(ctl.v_hub_qs, p.law_kd), ctl.sat)
        acc = add64_sat(acc, mul_gain(ctl.strain_diff, p.law_ks), ctl.sat)
        ctl.clamp.count = 0
        return sat16(acc, ctl.clamp)

    def status(self) -> dict[str, int]:
        """The status integers: the counters and ``cost_filtered_qs``."""
        return {**self.counters(), "cost_filtered_qs": self.cost_filtered_qs}

    def _crc(self) -> int:
        """CRC-32 of the snapshot masters (int64 LE, hidden then output), as ``flexctl_hal_crc32`` runs it."""
        crc = self.crc.update_words64(CRC32_INIT, self.snapshot_hidden_qm)
        return self.crc.update_words64(crc, self.snapshot_output_qm) ^ CRC32_INIT


class FloatSupervisor(_Counters):
    """The float64 twin for ``FloatController`` (same rules; the snapshot's CRC is ``weight_checksum``)."""

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(int(config.supervisor_fallback == "fixed_gain"))
        self.config = config
        self.alpha = cost_alpha(config)
        self.steps = snapshot_steps(config)
        self.cost_filtered = self.cost_snapshot = 0.0
        self.snapshot_weights: Weights | None = None
        self.snapshot_crc32 = 0

    def snapshot(self, ctl: FloatController) -> None:
        """A copy of the controller's weights becomes the good snapshot (checksum stored), ``J_snap <- J_f``."""
        self.snapshot_weights = ctl.weights.copy()
        self.snapshot_crc32 = weight_checksum(self.snapshot_weights)
        self.cost_snapshot = self.cost_filtered
        self.since_snapshot = 0

    def after_learn(self, ctl: FloatController) -> None:
        """``FixedSupervisor.after_learn`` in float64."""
        config = self.config
        if not config.supervisor_enabled:
            return
        j = ctl.cost_tip + ctl.cost_torque + ctl.cost_velocity + ctl.cost_strain_rate
        self.cost_filtered += self.alpha * (j - self.cost_filtered)
        rise = self.cost_filtered - self.cost_snapshot
        if weight_norm(ctl.weights) > config.supervisor_weight_norm_max or rise > config.supervisor_cost_rise_max:
            ctl.learning_enabled = False
            ok = weight_checksum(self.snapshot_weights) == self.snapshot_crc32
            self._trip(ok)
            self.cost_filtered = self.cost_snapshot
            ctl.set_weights(self.snapshot_weights.copy() if ok else ctl.initial_weights)
        elif self._snapshot_due(self.steps):
            self.snapshot(ctl)

    def law_torque(self, ctl: FloatController) -> tuple[float, bool]:
        """The fixed-gain law's torque [N*m] (clamped to the limit) and whether it was clamped."""
        c, fe = self.config, ctl.front_end
        return fixed_gain_torque(c.fallback_kp_nm_per_rad, c.fallback_kd_nm_s_per_rad, c.fallback_ks_nm_s_per_count,
                                 c.torque_limit_nm, fe.e_tip_rad, fe.v_hub_rad_s, fe.strain_rate_counts_s)

    def status(self) -> dict[str, float | int]:
        """The counters and ``cost_filtered`` (units of J)."""
        return {**self.counters(), "cost_filtered": self.cost_filtered}
