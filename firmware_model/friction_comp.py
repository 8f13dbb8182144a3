"""Hub-friction compensation: a feed-forward from the identified Coulomb/Stribeck model, added to the learned torque.

The law (docs/controller.md "Friction compensation"), with ``v`` the controller's hub-velocity estimate
[rad/s] and ``e_hub = setpoint - hub angle`` [rad] (the reference's direction seen from the hub)::

    ramp(x, d) = sign(x) * clip((|x| - d) / d, 0, 1)       # 0 inside the deadband d, +-1 from 2 d on
    s_v = ramp(v, dv)
    s_e = ramp(e_hub, de)                                    # standstill_direction = "reference"
    s_e = ramp(tau_learned + k * (tip - hub), dtau)          # standstill_direction = "beam"
    s   = s_v + (1 - |s_v|) * s_e                            # the velocity's sign; at standstill s_e's
    tau_ff = s * (Tc + (Ts - Tc) * exp(-(v / ws)**2))        # the friction model's magnitude at v

"beam": at standstill the direction comes from the learned torque and the beam's deflection (the pull of the
bent beam on the hub is 3 EI / L per rad of tip-minus-hub angle, ``beam_stiffness_for``). "reference" stops
pushing within de of the setpoint, so a hub that overshoots and turns back there sticks while the tip rings.
The deflection gain k that makes the learned loop converge is not the beam's pull: with k = 3 EI / L the
learned torque decides the sign and 2 of bench_identify's 10 rigs converge (fixed point, tuned on the true
beam; "reference": 5); with k = ``DEFLECTION_GAIN_PER_BEAM_STIFFNESS`` (400) x 3 EI / L the deflection decides
it (the hub is let go towards the tip while the beam rings) and all ten converge (docs/controller.md).

and the command is ``sat(tau_learned + tau_ff)``: the saturation comes after the sum (a clipped sum counts
as a torque clamp). The learning never sees ``tau_ff``: its previous-torque input and the ``R tau`` term of
dJ/dtau keep the network's own torque, so the learned law's fixed point is the one of the frictionless
plant (the compensation cancels friction in the plant, it is not something the network learns to undo).

Three implementations of the same law: ``feedforward_nm`` (float, ``FloatController``),
``feedforward_q15`` on ``FrictionParams`` (integers, ``FixedController``) and ``flexctl_friction.c``
(the C, bit-exact with ``feedforward_q15``). Fixed point: the signs and the Stribeck factor are Q15
(1.0 = 32768, held in int32), the magnitudes Q15 of the torque limit; exp(-u**2) comes from a
257-entry table on u in [0, 4) with linear interpolation (``STRIBECK_VALUES_Q15``, generated into the
bundle's ``flexctl_tables.c``). "beam": d is Q15 of the torque limit (learned_q15 + (tip - hub) rad Q.S times
k / limit, rounded once, held in int32: the clamp is uncounted, as the ramp is +-1 from 2 dtau <= 2**16 on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.config import ControllerConfig, FrictionCompensation
from firmware_model.fixed import (INT16_MAX, INT16_MIN, Q15_ONE, FixedGain, make_gain, mul_gain, rshift_round, sat32,
                                  to_fixed)

STRIBECK_U_FRAC_BITS = 16
"""Fractional bits of u = |v| / ws, the table's input."""
STRIBECK_SEGMENT_LOG2 = 6
"""Table segments are 2**-6 wide in u."""
STRIBECK_SEGMENTS = 256
"""Segments covering u in [0, 4); exp(-16) = 1.1e-7 is below a Q15 LSB, so u >= 4 gives 0."""
STRIBECK_FRAC_SHIFT = STRIBECK_U_FRAC_BITS - STRIBECK_SEGMENT_LOG2
STRIBECK_U_LIMIT = STRIBECK_SEGMENTS << STRIBECK_FRAC_SHIFT
"""u (Q.16) at and beyond which the Stribeck factor is 0."""
STRIBECK_VALUES_Q15 = tuple(
    math.floor(math.exp(-((i / 2.0**STRIBECK_SEGMENT_LOG2) ** 2)) * Q15_ONE + 0.5) for i in range(STRIBECK_SEGMENTS + 1)
)
"""``round(exp(-(i/64)**2) * 2**15)``, i = 0..256 (C: ``flexctl_stribeck_values_q15``)."""
STRIBECK_INTERPOLATION_ERROR = 2.0 * 2.0 ** (-2 * STRIBECK_SEGMENT_LOG2) / 8.0
"""Largest error of the interpolated table, max |d2/du2 exp(-u^2)| h^2 / 8 = 6.1e-5 (relative to 1)."""


ERROR_DEADBAND_COUNTS = 8
"""Error deadband for an identified friction model, in encoder counts (``error_deadband_for``): 3.1 mrad at 14 bits.
Inside ``de`` nothing pushes, so the hub sticks up to about ``de`` short of the reference: the default 0.01 rad is
the whole 2 % band of a 0.5-rad step, and the learned loop stuck 2.2-5.3 % of the step away (never converged);
8 counts keeps the stuck offset below the band's half and the sign clear of the encoder's one-count flicker."""


def error_deadband_for(counts_per_rev: int) -> float:
    """``ERROR_DEADBAND_COUNTS`` encoder counts as a hub angle [rad] (the ``error_deadband_rad`` to configure)."""
    return ERROR_DEADBAND_COUNTS * 2.0 * math.pi / counts_per_rev


TORQUE_DEADBAND_STATIC_FRACTION = 0.1
"""dtau of the "beam" standstill direction as a fraction of the static friction: with it all ten rigs of
benchmarks/bench_identify.py (seeds 0-9, tuned on the true beam) converged (docs/identify.md)."""


DEFLECTION_GAIN_PER_BEAM_STIFFNESS = 400.0
"""The "beam" deflection gain k as a multiple of ``beam_stiffness_for`` (``deflection_gain_for``): empirical. The
float prototype (tuneid) took EI from the out-of-plane second moment w h^3 / 12, (h / w)^2 = 400 times the
in-plane one for the 1 x 20 mm section; that k converged 10 of 10 rigs, the physical 3 EI / L 2 of 10. What it
does (docs/controller.md "What the 400 x does"): the ramp on d is full from a deflection 2 dtau / k of 7-85 urad
on bench_identify's rigs, below the measured deflection's gauge noise (~110 urad), so at rest the sign follows the
noise: a +-Ts dither of RMS 0.73-0.98 Ts, which the verdict counts as high-frequency torque (its chatter limit is
the margin at Coulomb friction near 5 % of the torque limit) and which the convergence does not need (seeds 3 and 9
converge without gauge noise: the sign from the ringing beam keeps the hub moving until tip and hub arrive)."""


def beam_stiffness_for(ei_nm2: float, length_m: float) -> float:
    """3 EI / L [N*m/rad]: a clamped-free beam's static torque on the hub per rad of tip-minus-hub angle (tip
    deflection w = F L^3 / (3 EI), torque F L, tip angle w / L), from EI [N*m^2] and length [m]."""
    return 3.0 * ei_nm2 / length_m


def deflection_gain_for(ei_nm2: float, length_m: float) -> float:
    """The "beam" mode's deflection gain k [N*m/rad] for a beam of EI [N*m^2] and length [m]:
    ``DEFLECTION_GAIN_PER_BEAM_STIFFNESS`` x ``beam_stiffness_for``."""
    return DEFLECTION_GAIN_PER_BEAM_STIFFNESS * beam_stiffness_for(ei_nm2, length_m)


def compensation_for(coulomb_nm: float, static_nm: float, stribeck_velocity_rad_s: float,
                     counts_per_rev: int, deflection_gain_nm_per_rad: float | None = None) -> FrictionCompensation:
    """The compensation of an identified hub friction (in commanded torque [N*m]), on, with
    ``error_deadband_for(counts_per_rev)`` and the default velocity deadband; with a beam
    (``deflection_gain_for``, in commanded torque) the "beam" standstill direction, dtau =
    ``TORQUE_DEADBAND_STATIC_FRACTION`` Ts."""
    beam = {}
    if deflection_gain_nm_per_rad is not None and static_nm > 0.0:
        beam = {"standstill_direction": "beam", "deflection_gain_nm_per_rad": deflection_gain_nm_per_rad,
                "torque_deadband_nm": TORQUE_DEADBAND_STATIC_FRACTION * static_nm}
    return FrictionCompensation(enabled=True, coulomb_nm=coulomb_nm, static_nm=static_nm,
                                stribeck_velocity_rad_s=stribeck_velocity_rad_s,
                                error_deadband_rad=error_deadband_for(counts_per_rev), **beam)


def feedforward_error_bound_lsb(p: FrictionParams) -> float:
    """|feedforward_q15 - feedforward_nm / limit * 2**15| is at most this [Q15 LSB] (tests/firmware_model/
    test_friction_comp.py): 2 for the Q15 magnitudes (0.5 each), the roundings of u, the ramps (each ``|x| / d - 1``
    with one gain, so a deadband is not itself quantised), the blended sign and the two products, plus the table's
    interpolation on Ts - Tc (``STRIBECK_INTERPOLATION_ERROR`` * stribeck_q15: 0.02 LSB for the bench preset, 2 LSB
    at Ts - Tc = the torque limit). "beam", with the float given the same learned torque and deflection: d's one
    rounding (<= 1 Q15 LSB of the limit with the gain's mantissa error) moves the ramp by 1 / dtau, the
    feed-forward by up to Ts / dtau LSB (``torque_deadband_q15``: dtau in Q15 of the limit)."""
    bound = 2.0 + STRIBECK_INTERPOLATION_ERROR * p.stribeck_q15
    if p.beam_direction:
        bound += (p.coulomb_q15 + p.stribeck_q15) / p.torque_deadband_q15
    return bound


@dataclass(frozen=True)
class FrictionParams:
    """The integer constants of the compensation (C: ``flexctl_friction_params_t``), from a ``ControllerConfig``.

    enabled: 1 adds the feed-forward. coulomb_q15: Tc / torque_limit_nm, Q15. stribeck_q15: (Ts - Tc) /
    torque_limit_nm, Q15. inv_stribeck: rad/s Q.S -> u = |v| / ws, Q.16. velocity_ramp: 1 / dv, rad/s Q.S ->
    Q15. error_ramp: 1 / de, rad Q.S -> Q15. beam_direction: 1 for standstill_direction "beam" (else 0 and
    the two gains after it 0). beam_gain: k / torque_limit_nm, rad Q.S -> Q15. torque_ramp: torque_limit_nm /
    dtau, Q15 -> Q15 (1 / dtau on d in Q15 of the limit).
    """

    enabled: int
    coulomb_q15: int
    stribeck_q15: int
    inv_stribeck: FixedGain
    velocity_ramp: FixedGain
    error_ramp: FixedGain
    beam_direction: int
    beam_gain: FixedGain
    torque_ramp: FixedGain
    torque_deadband_q15: float
    """dtau / torque_limit_nm * 2**15 (unquantised; only ``feedforward_error_bound_lsb`` reads it, not in the C)."""

    @classmethod
    def from_config(cls, config: ControllerConfig) -> FrictionParams:
        """Quantise ``config.friction_compensation``; ``ValueError`` naming a constant that does not fit."""
        fc = config.friction_compensation
        s = config.formats.signal_frac_bits
        limit = config.torque_limit_nm
        coulomb_q15 = to_fixed(fc.coulomb_nm / limit, 15, 0, Q15_ONE, "friction_compensation.coulomb_nm / torque_limit_nm")
        static_q15 = to_fixed(fc.static_nm / limit, 15, 0, Q15_ONE, "friction_compensation.static_nm / torque_limit_nm")
        return cls(
            enabled=int(fc.enabled),
            coulomb_q15=coulomb_q15,
            stribeck_q15=static_q15 - coulomb_q15,
            inv_stribeck=make_gain(1.0 / fc.stribeck_velocity_rad_s, s, STRIBECK_U_FRAC_BITS, 2**31,
                                   "1 / friction_compensation.stribeck_velocity_rad_s"),
            velocity_ramp=make_gain(1.0 / fc.velocity_deadband_rad_s, s, 15, 2**31, "1 / friction_compensation.velocity_deadband_rad_s"),
            error_ramp=make_gain(1.0 / fc.error_deadband_rad, s, 15, 2**31, "1 / friction_compensation.error_deadband_rad"),
            **_beam_direction(fc, s, limit),
        )


def _beam_direction(fc: FrictionCompensation, signal_frac_bits: int, limit_nm: float) -> dict:
    """The "beam" standstill fields of ``FrictionParams`` (zeros for "reference")."""
    deadband_q15 = fc.torque_deadband_nm / limit_nm * Q15_ONE
    if fc.standstill_direction != "beam":
        return {"beam_direction": 0, "beam_gain": FixedGain(0, 0), "torque_ramp": FixedGain(0, 0),
                "torque_deadband_q15": deadband_q15}
    return {
        "beam_direction": 1,
        "beam_gain": make_gain(fc.deflection_gain_nm_per_rad / limit_nm, signal_frac_bits, 15, 2**31,
                               "friction_compensation.deflection_gain_nm_per_rad / torque_limit_nm"),
        "torque_ramp": make_gain(limit_nm / fc.torque_deadband_nm, 15, 15, 2**31,
                                 "torque_limit_nm / friction_compensation.torque_deadband_nm"),
        "torque_deadband_q15": deadband_q15,
    }


# -- integers (FixedController; flexctl_friction.c) ------------------------------------------
def ramp_q15(x_qs: int, ramp: FixedGain) -> int:
    """``ramp(x, d)`` of an int32 Q.S signal in Q15, in [-32768, 32768]: ``|x| / d - 1`` (``ramp`` = 1 / d, one
    rounding), 0 where that is not positive (the deadband), capped at 1.0, with the sign of x."""
    r = mul_gain(-x_qs if x_qs < 0 else x_qs, ramp) - Q15_ONE
    if r <= 0:
        return 0
    if r > Q15_ONE:
        r = Q15_ONE
    return -r if x_qs < 0 else r


def stribeck_factor_q15(v_hub_qs: int, inv_stribeck: FixedGain) -> int:
    """exp(-(v / ws)**2) in Q15 (0..32768): the table at u = |v| / ws (Q.16), interpolated; 0 from u = 4 on."""
    a = -v_hub_qs if v_hub_qs < 0 else v_hub_qs
    u = mul_gain(a, inv_stribeck)
    if u >= STRIBECK_U_LIMIT:
        return 0
    t = STRIBECK_VALUES_Q15
    i = u >> STRIBECK_FRAC_SHIFT
    return t[i] + rshift_round((t[i + 1] - t[i]) * (u & ((1 << STRIBECK_FRAC_SHIFT) - 1)), STRIBECK_FRAC_SHIFT)


def standstill_sign_q15(p: FrictionParams, e_hub_qs: int, learned_q15: int, deflection_qs: int) -> int:
    """The sign below dv, Q15 in [-32768, 32768]: ramp(e_hub, de) ("reference") or ramp(d, dtau) with d =
    learned_q15 + deflection_qs * k / limit (Q15 of the limit, int32, clamp uncounted; "beam")."""
    if not p.beam_direction:
        return ramp_q15(e_hub_qs, p.error_ramp)
    d_q15 = sat32(learned_q15 + mul_gain(deflection_qs, p.beam_gain), None)
    return ramp_q15(d_q15, p.torque_ramp)


def feedforward_q15(p: FrictionParams, v_hub_qs: int, e_hub_qs: int, learned_q15: int = 0, deflection_qs: int = 0) -> int:
    """The feed-forward in Q15 of the torque limit, |.| <= 32768, from v_hub (rad/s Q.S), e_hub (rad Q.S), and for
    "beam" the learned torque (Q15 of the limit) and the tip-minus-hub angle ``deflection_qs`` (rad Q.S)."""
    s_v = ramp_q15(v_hub_qs, p.velocity_ramp)
    s_e = standstill_sign_q15(p, e_hub_qs, learned_q15, deflection_qs)
    sign = s_v + rshift_round((Q15_ONE - (-s_v if s_v < 0 else s_v)) * s_e, 15)
    magnitude = p.coulomb_q15 + rshift_round(p.stribeck_q15 * stribeck_factor_q15(v_hub_qs, p.inv_stribeck), 15)
    return rshift_round(magnitude * sign, 15)


def add_feedforward_q15(torque_q15: int, feedforward_q15_: int) -> tuple[int, bool]:
    """``sat16(torque + feed-forward)`` and whether it clipped (a torque clamp)."""
    total = torque_q15 + feedforward_q15_
    if total > INT16_MAX:
        return INT16_MAX, True
    if total < INT16_MIN:
        return INT16_MIN, True
    return total, False


# -- float (FloatController) -----------------------------------------------------------------
def ramp(x: float, band: float) -> float:
    """sign(x) * clip((|x| - band) / band, 0, 1)."""
    r = min(max((abs(x) - band) / band, 0.0), 1.0)
    return -r if x < 0.0 else r


def standstill_sign(fc: FrictionCompensation, e_hub_rad: float, learned_nm: float, deflection_rad: float) -> float:
    """The sign below dv: ramp(e_hub, de) ("reference") or ramp(learned + k * deflection, dtau) ("beam")."""
    if fc.standstill_direction != "beam":
        return ramp(e_hub_rad, fc.error_deadband_rad)
    return ramp(learned_nm + fc.deflection_gain_nm_per_rad * deflection_rad, fc.torque_deadband_nm)


def feedforward_nm(fc: FrictionCompensation, v_hub_rad_s: float, e_hub_rad: float, learned_nm: float = 0.0,
                   deflection_rad: float = 0.0) -> float:
    """The feed-forward [N*m] of ``fc`` at hub-velocity estimate ``v_hub_rad_s``, hub error ``e_hub_rad`` and, for
    "beam", the learned torque ``learned_nm`` and the tip-minus-hub angle ``deflection_rad``."""
    s_v = ramp(v_hub_rad_s, fc.velocity_deadband_rad_s)
    s_e = standstill_sign(fc, e_hub_rad, learned_nm, deflection_rad)
    sign = s_v + (1.0 - abs(s_v)) * s_e
    stribeck = math.exp(-((v_hub_rad_s / fc.stribeck_velocity_rad_s) ** 2))
    return sign * (fc.coulomb_nm + (fc.static_nm - fc.coulomb_nm) * stribeck)
