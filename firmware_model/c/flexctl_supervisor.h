/*
 * flexctl_supervisor.h - the learning supervisor of the flexlink controller, the C twin of
 * firmware_model/supervisor.py FixedSupervisor (bit-exact; docs/controller.md "Learning supervisor").
 *
 * After every learning step: the step's cost J (sum of the four cost terms, Q.S) is filtered,
 * J_f += a (J - J_f); when J_f - J_snap exceeds cost_rise_limit_qs, or the squared norm of the
 * forward weights (rounded to Q.n) exceeds norm_sq_limit, learning is frozen and the weights fall
 * back to the last good snapshot (kept in RAM with its CRC-32), or to the initial weights (flash)
 * when that CRC no longer matches. After snapshot_steps learning steps without a trip the weights
 * in use become the snapshot. With supervisor_fallback "fixed_gain" the fixed-gain law commands the
 * torque after a trip until learning is switched on again. No allocation, no floating point; its arithmetic counts no saturation.
 */
#ifndef FLEXCTL_SUPERVISOR_H
#define FLEXCTL_SUPERVISOR_H

#include "flexctl.h"

/* Zero the filtered costs, the counters and the snapshot (flexctl_init, before the first weight load). */
void flexctl_supervisor_clear(flexctl_t *ctl);
/* The controller's masters become the good snapshot (CRC-32 stored), J_snap = J_f (every weight load). Called right
 * after the masters' CRC register was sealed (flexctl.c seal_weights): the stored CRC comes from that register. */
void flexctl_supervisor_snapshot(flexctl_t *ctl);
/* After a learning step: filter the cost, check the bounds; trip (freeze, fall back) or count towards a snapshot. */
void flexctl_supervisor_after_learn(flexctl_t *ctl);

/* Learning switched on again (flexctl_set_learning): the network commands again. */
void flexctl_supervisor_resume(flexctl_t *ctl);
/* The fixed-gain law's command while law_active: kp e_tip - kd v_hub - ks sdot, Q15 of the torque limit
 * (sums saturating into ctl->sat, the Q15 clamp into ctl->clamp, the network's clamp dropped). */
int16_t flexctl_supervisor_law_q15(flexctl_t *ctl, int32_t strain_diff);

#endif /* FLEXCTL_SUPERVISOR_H */
