/*
 * flexctl_friction.c - the hub-friction feed-forward (friction_comp.py feedforward_q15 and
 * add_feedforward_q15, in the same order with the same roundings).
 */
#include "flexctl_friction.h"

#define Q15_ONE ((int64_t)32768) /* 1.0 in Q15 */

/* ramp(x, d) in Q15, in [-32768, 32768]: |x| / d - 1 (ramp = 1 / d, one rounding), 0 where that is not
 * positive (the deadband), capped at 1.0, with the sign of x (friction_comp.py ramp_q15). */
static int64_t ramp_q15(int32_t x_qs, fixed_gain_t ramp)
{
    int64_t r = flexctl_mul_gain((x_qs < 0) ? -(int64_t)x_qs : (int64_t)x_qs, ramp) - Q15_ONE;
    if (r <= 0) {
        r = 0;
    } else if (r > Q15_ONE) {
        r = Q15_ONE;
    } else {
        /* inside the ramp */
    }
    return (x_qs < 0) ? -r : r;
}

/* exp(-(v / ws)^2) in Q15 (0..32768): the table at u = |v| / ws (Q.16), interpolated; 0 from u = 4 on. */
static int64_t stribeck_factor_q15(int32_t v_hub_qs, fixed_gain_t inv_stribeck)
{
    const int32_t *t = flexctl_stribeck_values_q15;
    const int64_t a = (v_hub_qs < 0) ? -(int64_t)v_hub_qs : (int64_t)v_hub_qs;
    const int64_t u = flexctl_mul_gain(a, inv_stribeck);
    int64_t y = 0;
    if (u < FLEXCTL_STRIBECK_U_LIMIT) {
        /* 0 <= u < 2^18 here: the unsigned shift and the remainder are the Python model's >> and & */
        const uint32_t i = (uint32_t)((uint64_t)u >> FLEXCTL_STRIBECK_FRAC_SHIFT);
        const int64_t frac = u % FLEXCTL_STRIBECK_SEGMENT_U;
        y = (int64_t)t[i] + flexctl_rshift_round(((int64_t)t[i + 1u] - t[i]) * frac, FLEXCTL_STRIBECK_FRAC_SHIFT);
    }
    return y;
}

/* The sign below dv, Q15: ramp(e_hub, de), or with beam_direction ramp(d, dtau), d = learned + deflection *
 * k / limit in Q15 of the limit, int32 (friction_comp.py standstill_sign_q15). */
static int64_t standstill_sign_q15(const flexctl_friction_params_t *p, int32_t e_hub_qs, int16_t learned_q15, int32_t deflection_qs)
{
    int64_t s;
    if (p->beam_direction != 0u) {
        const int32_t d_q15 = flexctl_sat32((int64_t)learned_q15 + flexctl_mul_gain(deflection_qs, p->beam_gain), NULL);
        s = ramp_q15(d_q15, p->torque_ramp);
    } else {
        s = ramp_q15(e_hub_qs, p->error_ramp);
    }
    return s;
}

int32_t flexctl_friction_feedforward_q15(const flexctl_friction_params_t *p, int32_t v_hub_qs, int32_t e_hub_qs,
                                         int16_t learned_q15, int32_t deflection_qs)
{
    const int64_t s_v = ramp_q15(v_hub_qs, p->velocity_ramp);
    const int64_t s_e = standstill_sign_q15(p, e_hub_qs, learned_q15, deflection_qs);
    const int64_t sign = s_v + flexctl_rshift_round((Q15_ONE - ((s_v < 0) ? -s_v : s_v)) * s_e, 15u);
    const int64_t magnitude =
        (int64_t)p->coulomb_q15 + flexctl_rshift_round((int64_t)p->stribeck_q15 * stribeck_factor_q15(v_hub_qs, p->inv_stribeck), 15u);
    return (int32_t)flexctl_rshift_round(magnitude * sign, 15u); /* |magnitude|, |sign| <= 2^15: |.| <= 2^15 */
}

int16_t flexctl_friction_add_q15(int16_t learned_q15, int32_t feedforward_q15, uint8_t *clipped)
{
    uint32_t clamp = 0u;
    const int16_t q15 = flexctl_sat16((int64_t)learned_q15 + feedforward_q15, &clamp);
    *clipped = (clamp != 0u) ? 1u : 0u;
    return q15;
}
