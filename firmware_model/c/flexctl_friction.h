/*
 * flexctl_friction.h - the hub-friction feed-forward (C twin of firmware_model/friction_comp.py,
 * bit-exact with its feedforward_q15): the identified Coulomb/Stribeck model at the hub-velocity
 * estimate, signed by the velocity (deadbanded ramp) and at standstill by the reference's direction
 * (setpoint - hub angle, deadbanded ramp) or, with beam_direction, by the direction the hub would move
 * by d = learned torque + k (tip - hub angle) (deadbanded ramp), added to the learned
 * torque with the saturation after the sum (docs/controller.md "Friction compensation"). Integers only,
 * no allocation, no state.
 *
 * Formats: signs and the Stribeck factor Q15 (1.0 = 32768, in int32); magnitudes Q15 of the torque
 * limit; v_hub rad/s Q.S, e_hub rad Q.S; u = |v| / ws Q.16 indexes a 257-entry table of exp(-u^2) on
 * [0, 4) (generated into flexctl_tables.c from friction_comp.py STRIBECK_VALUES_Q15); d Q15 of the torque
 * limit in int32 (clamp uncounted: the ramp is +-1 long before).
 */
#ifndef FLEXCTL_FRICTION_H
#define FLEXCTL_FRICTION_H

#include <stdint.h>

#include "fixed.h"

#define FLEXCTL_STRIBECK_SEGMENTS 256       /* segments covering u in [0, 4) */
#define FLEXCTL_STRIBECK_FRAC_SHIFT 10u     /* u LSBs (Q.16) per segment (2^-6), as a shift */
#define FLEXCTL_STRIBECK_SEGMENT_U ((int64_t)1024) /* 2^FLEXCTL_STRIBECK_FRAC_SHIFT: u LSBs per segment */
#define FLEXCTL_STRIBECK_U_LIMIT ((int64_t)262144) /* SEGMENTS << FRAC_SHIFT: u >= this gives 0 */

extern const int32_t flexctl_stribeck_values_q15[FLEXCTL_STRIBECK_SEGMENTS + 1]; /* round(exp(-(i/64)^2) 2^15) */

/* The constants (friction_comp.py FrictionParams), part of flexctl_params_t (flexctl_params.h). */
typedef struct {
    uint8_t enabled;              /* 1: add the feed-forward in RUN */
    int32_t coulomb_q15;          /* Tc / torque limit, Q15 */
    int32_t stribeck_q15;         /* (Ts - Tc) / torque limit, Q15 */
    fixed_gain_t inv_stribeck;    /* rad/s Q.S -> u = |v| / ws, Q.16 */
    fixed_gain_t velocity_ramp;   /* 1 / dv (velocity deadband): rad/s Q.S -> Q15 */
    fixed_gain_t error_ramp;      /* 1 / de (reference-direction deadband): rad Q.S -> Q15 */
    uint8_t beam_direction;       /* 1: standstill sign from d = learned + k (tip - hub), else from e_hub */
    fixed_gain_t beam_gain;       /* k (deflection gain) / torque limit: rad Q.S -> Q15 */
    fixed_gain_t torque_ramp;     /* torque limit / dtau (beam-direction deadband): Q15 -> Q15 */
} flexctl_friction_params_t;

/* The feed-forward in Q15 of the torque limit (|.| <= 32768) at v_hub (rad/s Q.S), e_hub (rad Q.S), the
 * learned torque (Q15 of the limit) and deflection = tip - hub angle (rad Q.S). */
int32_t flexctl_friction_feedforward_q15(const flexctl_friction_params_t *p, int32_t v_hub_qs, int32_t e_hub_qs,
                                         int16_t learned_q15, int32_t deflection_qs);

/* learned + feed-forward saturated to int16; *clipped = 1 when the sum was clamped (else 0). */
int16_t flexctl_friction_add_q15(int16_t learned_q15, int32_t feedforward_q15, uint8_t *clipped);

#endif /* FLEXCTL_FRICTION_H */
