/*
 * flexctl.h - the public API of the flexlink ANN tip controller (9-H-1 tanh network with
 * online learning), the C twin of firmware_model/fixed_controller.py, bit-exact with it.
 *
 * Usage (see flexlink_app.c, the firmware application):
 *     static const flexctl_params_t params = FLEXCTL_PARAMS_INIT;    // flexctl_params.h
 *     static const flexctl_weights_t weights = FLEXCTL_WEIGHTS_INIT;
 *     static flexctl_t ctl;
 *     flexctl_init(&ctl, &params, &weights);
 *     flexctl_enable(&ctl);
 *     every period T: flexctl_step(&ctl, &measurement, &command);
 *
 * No allocation, no recursion, no floating point: all storage is the caller's flexctl_t
 * (static), the parameters are const (flash). Not re-entrant per instance: call the mode
 * commands from the same context as flexctl_step (or mask the control interrupt around them).
 *
 * Formats (docs/fixed-point.md): _q15 Q15 int16; _qw forward weights Q(31-W).W int32;
 * _qm master weights Q(63-M).M int64; _qs signals Q(31-S).S int32; _qv velocities in
 * counts/s Q(63-8).8 int64 (Tustin state, observer velocity); _qp observer position in counts
 * Q(47-16).16, wrapped to 48 bits. W, M, S, P are fields of flexctl_params_t.
 */
#ifndef FLEXCTL_H
#define FLEXCTL_H

#include <stdint.h>

#include "flexctl_crc.h"

#include "fixed.h"
#include "flexctl_contract.h" /* flexctl_status_t, flexctl_gains_t (generated) */
#include "flexctl_friction.h"  /* flexctl_friction_params_t: the friction feed-forward */
#include "tables.h"

#ifndef FLEXCTL_MAX_HIDDEN
#define FLEXCTL_MAX_HIDDEN 32 /* storage for up to this many hidden units (config: 1..32) */
#endif
#if FLEXCTL_MAX_HIDDEN < 1 || FLEXCTL_MAX_HIDDEN > 32
#error "FLEXCTL_MAX_HIDDEN must be 1..32"
#endif

#define FLEXCTL_INPUTS 9                      /* network inputs (docs/controller.md step 5) */
#define FLEXCTL_COLUMNS (FLEXCTL_INPUTS + 1)  /* hidden-weight row: 9 inputs and the bias */
#define FLEXCTL_MAX_GAUGES 4u
#define FLEXCTL_VELOCITY_COUNTS_FRAC_BITS 8   /* Tustin state / observer velocity in counts/s */
#define FLEXCTL_OBSERVER_POSITION_FRAC_BITS 16 /* observer position in counts */
#define FLEXCTL_OBSERVER_POSITION_BITS 48      /* ... wrapped like an int32 count: 32 + 16 bits */

#define FLEXCTL_MAX_STATES 8u                  /* observer states of the full-state cost (config.FULL_STATE_MAX_STATES) */

/* Hub-velocity estimators (flexctl_params_t.velocity_estimator; config.VELOCITY_ESTIMATORS order). */
enum {
    FLEXCTL_VELOCITY_TUSTIN = 0,   /* paper Eq. 5 */
    FLEXCTL_VELOCITY_FILTERED = 1, /* backward difference + first-order low-pass */
    FLEXCTL_VELOCITY_OBSERVER = 2  /* 2nd-order tracking observer, critically damped */
};

/* Controller states (interface.py ControllerState). Torque is zero in every state but RUN. */
enum {
    FLEXCTL_STATE_INIT = 0,
    FLEXCTL_STATE_READY = 1,
    FLEXCTL_STATE_RUN = 2,
    FLEXCTL_STATE_FAULT = 3
};

/* Fault codes (interface.py FaultCode). */
enum {
    FLEXCTL_FAULT_NONE = 0,
    FLEXCTL_FAULT_SENSOR_TIMEOUT = 1,
    FLEXCTL_FAULT_WEIGHT_CHECKSUM = 2,
    FLEXCTL_FAULT_NUMERIC = 3,
    FLEXCTL_FAULT_ENVELOPE = 4 /* |hub angle|, |velocity estimate| or a |strain| beyond the envelope */
};

/* Return codes of flexctl_init / flexctl_restore_weights. */
enum {
    FLEXCTL_OK = 0,
    FLEXCTL_ERR_PARAMS = -1,  /* hidden_units or gauge_count outside this build's storage */
    FLEXCTL_ERR_WEIGHTS = -2, /* a master weight outside +-master_limit_qm */
    FLEXCTL_ERR_STATE = -3,   /* refused in this state (gains: INIT/READY only; weight reset: not in RUN) */
    FLEXCTL_ERR_GAIN = -4     /* a gain with shift > 62 or mantissa INT32_MIN */
};

/* The learning supervisor's constants (supervisor.py SupervisorParams; flexctl_supervisor.h). */
typedef struct {
    uint8_t enabled;              /* 1: supervise every learning step */
    uint8_t norm_shift;           /* Q.W forward weight -> Q.n of the norm: W - min(12, W - 5), 5..23 */
    int64_t norm_sq_limit;        /* floor(supervisor_weight_norm_max^2 * 2^(2 n)) */
    fixed_gain_t cost_alpha;      /* 1 - exp(-T / supervisor_cost_tau_s), Q.S -> Q.S */
    int64_t cost_rise_limit_qs;   /* supervisor_cost_rise_max, Q.S (clamped to 2^33: off) */
    uint32_t snapshot_steps;      /* learning steps between good snapshots */
    uint8_t fixed_gain;           /* 1: after a trip the fixed-gain law commands (supervisor_fallback) */
    fixed_gain_t law_kp;          /* kp / limit: rad Q.S -> Q15 */
    fixed_gain_t law_kd;          /* -kd / limit: rad/s Q.S -> Q15 */
    fixed_gain_t law_ks;          /* -ks / (T limit): strain count difference -> Q15 */
} flexctl_supervisor_params_t;

/* The full-state cost (observer.py FixedObserverParams; docs/controller.md "Full-state cost"): observer
 * z <- z - dr e_0; z_i <- sum_j F_ij z_j + G_i tau_prev + L_i0 (hub - desired) + sum_k L_ik strain_k (a gauge at
 * its rail: f_enc, g_enc, l_enc and no strain terms), the
 * states taking inputs 0..n-1, dJ/dtau = R tau_prev + sum_i grad_i z_i. count = 0: another cost. */
typedef struct {
    uint8_t count;                                        /* n states, 2..FLEXCTL_MAX_STATES; 0: off */
    fixed_gain_t f[FLEXCTL_MAX_STATES][FLEXCTL_MAX_STATES]; /* (I - L C) A: Q.S -> Q.S */
    fixed_gain_t g[FLEXCTL_MAX_STATES];                   /* (I - L C) B: torque N*m Q.S -> Q.S */
    fixed_gain_t l_hub[FLEXCTL_MAX_STATES];               /* L column 0: (hub - desired) rad Q.S -> Q.S */
    fixed_gain_t l_strain[FLEXCTL_MAX_STATES][FLEXCTL_MAX_GAUGES]; /* L columns 1..: strain counts -> Q.S */
    fixed_gain_t inputs[FLEXCTL_MAX_STATES];              /* 1 / state_scales: Q.S -> Q15 */
    fixed_gain_t half_w[FLEXCTL_MAX_STATES];              /* 0.5 W_i: Q.S -> Q.S */
    fixed_gain_t grad[FLEXCTL_MAX_STATES];                /* W_i b_i: Q.S -> Q.S */
    /* A gauge at its ADC rail (int16 -32768 or 32767): the encoder-only correction, no strain terms. */
    fixed_gain_t f_enc[FLEXCTL_MAX_STATES][FLEXCTL_MAX_STATES]; /* (I - l_e c_0) A: Q.S -> Q.S */
    fixed_gain_t g_enc[FLEXCTL_MAX_STATES];               /* (I - l_e c_0) B: torque N*m Q.S -> Q.S */
    fixed_gain_t l_enc[FLEXCTL_MAX_STATES];               /* l_e: (hub - desired) rad Q.S -> Q.S */
} flexctl_state_params_t;

/*
 * Every integer constant step() needs (fixed_controller.py FixedParams, plus the gauge
 * offsets and the table geometry). Generated by firmware_model/c_params.py into
 * flexctl_params.h as FLEXCTL_PARAMS_INIT; formats per field as in FixedParams.
 */
typedef struct {
    uint8_t hidden_units;         /* H, 1..FLEXCTL_MAX_HIDDEN */
    uint8_t gauge_count;          /* 1..4 */
    uint8_t tip_from_truth;       /* 1: tip from tip_truth_counts (simulation only) */
    uint8_t velocity_estimator;   /* FLEXCTL_VELOCITY_* */
    uint8_t extended_cost;        /* 1: cost "extended" (e_blend, strain-rate term); 0: "paper" (Eq. 4) */
    uint8_t learning_enabled;     /* learning on after init */
    uint8_t signal_frac_bits;     /* S */
    uint8_t weight_frac_bits;     /* W */
    uint8_t master_frac_bits;     /* M */
    uint8_t preact_frac_bits;     /* P */
    uint8_t preact_shift;         /* Q(W+15) accumulator -> Q.P pre-activation */
    uint8_t master_shift;         /* Q.M master -> Q.W forward weight (M - W) */
    int64_t master_limit_qm;      /* |master| <= INT32_MAX << (M - W) */
    int64_t update_limit_qm;      /* |lr * delta| <= 2^47 */
    int16_t strain_offset_counts[FLEXCTL_MAX_GAUGES]; /* ADC at zero strain, per gauge */
    fixed_gain_t rad_per_count;   /* counts -> rad Q.S */
    fixed_gain_t tip_gain[FLEXCTL_MAX_GAUGES]; /* strain counts -> rad Q.S, per gauge */
    int32_t inv_period_qv;        /* round(2^8 / T) */
    int64_t tustin_state_limit_qv; /* |Tustin state| <= 2^60, counts/s Q.8 */
    int64_t velocity_counts_limit_qv; /* |v| in counts/s Q.8 before the rad/s conversion */
    fixed_gain_t rad_per_count_v; /* counts/s Q.8 -> rad/s Q.S */
    fixed_gain_t rad_per_count_dt;/* count difference -> rad/s Q.S (filtered) */
    fixed_gain_t velocity_alpha;  /* 1 - exp(-2 pi f_c T), Q.S -> Q.S */
    int64_t observer_error_limit_qp; /* |observer error| <= 2^39 counts Q.16 */
    fixed_gain_t observer_period; /* T: counts/s Q.8 -> counts Q.16 */
    fixed_gain_t observer_g1;     /* 2 (1 - r), r = exp(-2 pi f_o T): Q.16 -> Q.16 */
    fixed_gain_t observer_g2;     /* (1 - r)^2 / T: counts Q.16 -> counts/s Q.8 */
    fixed_gain_t strain_rate_norm;/* count difference -> Q.S, 1 / (T strain_rate_scale_counts_s) */
    int64_t envelope_counts;      /* |encoder| > this -> FAULT(ENVELOPE) */
    int64_t envelope_velocity_qs; /* |v_hub| > this (rad/s Q.S) -> FAULT(ENVELOPE) */
    int32_t envelope_strain_counts; /* |strain_i| > this -> FAULT(ENVELOPE) */
    fixed_gain_t in_velocity;     /* rad/s Q.S -> Q15 */
    fixed_gain_t in_strain;       /* counts -> Q15 */
    fixed_gain_t in_strain_rate;  /* count difference -> Q15 */
    fixed_gain_t in_error;        /* rad Q.S -> Q15 */
    fixed_gain_t torque_nm;       /* Q15 fraction -> N*m Q.S */
    fixed_gain_t half_q;          /* Q.S -> Q.S, 0.5 Q */
    fixed_gain_t half_r;          /* 0.5 R */
    fixed_gain_t half_s;          /* 0.5 S */
    fixed_gain_t grad_e;          /* -Q C2B */
    fixed_gain_t grad_tau;        /* R */
    fixed_gain_t grad_v;          /* kappa S C1B */
    fixed_gain_t blend_tip;       /* alpha (tip_blend) */
    fixed_gain_t blend_hub;       /* 1 - alpha */
    fixed_gain_t half_w;          /* 0.5 W (strain_rate_weight) */
    fixed_gain_t grad_w;          /* W C3B */
    fixed_gain_t delta_limit;     /* torque_limit_nm */
    fixed_gain_t learning_rate;   /* Q.S -> Q.M */
    tanh_table_t tanh;            /* tanh table geometry for P */
    trig_table_t trig;            /* encoder phase */
    flexctl_friction_params_t friction; /* hub-friction feed-forward (flexctl_friction.h) */
    flexctl_supervisor_params_t supervisor; /* learning supervisor */
    flexctl_state_params_t full_state;      /* the full-state cost's observer (count 0: off) */
} flexctl_params_t;

/* Master weights (the saved/restored state): hidden row-major [j * 10 + i], column 9 the
 * bias; output element H the bias. Q(63-M).M. */
typedef struct {
    int64_t hidden_qm[FLEXCTL_MAX_HIDDEN * FLEXCTL_COLUMNS];
    int64_t output_qm[FLEXCTL_MAX_HIDDEN + 1];
} flexctl_weights_t;

/* The learning supervisor's state (supervisor.py FixedSupervisor; flexctl_supervisor.c). */
typedef struct {
    flexctl_weights_t snapshot; /* the last good masters (only hidden_units of them used) */
    uint32_t snapshot_crc32;    /* CRC-32 of the used snapshot masters (int64 LE, hidden then output) */
    uint32_t since_snapshot;    /* learning steps since the last snapshot */
    int32_t cost_filtered_qs;   /* J_f, Q.S */
    int32_t cost_snapshot_qs;   /* J_f at the last snapshot, Q.S */
    uint32_t freezes;           /* trips: learning frozen */
    uint32_t fallbacks;         /* ... weights back to the snapshot */
    uint32_t crc_mismatches;    /* ... snapshot failed its CRC: initial weights instead */
    uint8_t law_active;         /* 1: the fixed-gain law commands until learning is switched on */
} flexctl_supervisor_t;

/* One sensor sample in raw integer units (interface.py Measurement). */
typedef struct {
    int32_t encoder_counts;   /* hub encoder, accumulated counts */
    int32_t setpoint_counts;  /* desired tip angle in encoder counts */
    int32_t tip_truth_counts; /* read only when tip_from_truth */
    int16_t strain_adc[FLEXCTL_MAX_GAUGES]; /* signed ADC counts, gauge_count of them read */
} flexctl_measurement_t;

/* The step's output (interface.py Command). */
typedef struct {
    int16_t torque_q15; /* Q15 fraction of the torque limit; zero outside RUN */
    uint8_t state;      /* FLEXCTL_STATE_* after this step */
} flexctl_command_t;

/* The controller instance: caller-provided storage, fields private to flexctl.c. */
typedef struct {
    const flexctl_params_t *params;
    const flexctl_weights_t *initial_weights; /* given to flexctl_init: the flexctl_reset_weights target */
    flexctl_gains_t gains;                    /* run-time gains (flexctl_set_gains) */
    int32_t w_hidden_qw[FLEXCTL_MAX_HIDDEN * FLEXCTL_COLUMNS];
    int32_t w_output_qw[FLEXCTL_MAX_HIDDEN + 1];
    flexctl_weights_t master;
    int16_t x_q15[FLEXCTL_INPUTS];   /* inputs of the last step (learned from next step) */
    int16_t h_q15[FLEXCTL_MAX_HIDDEN];
    int16_t o_q15;
    int16_t torque_prev_q15;
    int32_t tau_prev_qs;
    int32_t e_tip_qs;
    int32_t e_cost_qs;        /* the error the cost weights: e_tip ("paper") or e_blend */
    int32_t strain_rate_n_qs; /* normalised strain rate of gauge 0 ("extended"; else 0) */
    int32_t v_hub_qs;
    int32_t dj_dtau_qs;
    int32_t cost_tip_qs;
    int32_t cost_torque_qs;
    int32_t cost_velocity_qs;
    int32_t cost_strain_rate_qs;
    int64_t tustin_x_qv;
    int64_t observer_p_qp;
    int64_t observer_v_qv;
    int32_t encoder_prev;
    int32_t strain0_prev;
    uint8_t first_sample;
    uint8_t prev_ran;
    uint8_t learning_enabled;
    uint8_t state;
    uint8_t fault_code;
    uint8_t friction_enabled; /* the friction feed-forward on (params->friction.enabled at init) */
    uint32_t weight_crc32;      /* CRC-32 of the weight image (forward then masters): telemetry */
    uint32_t forward_crc_reg;   /* CRC register of the forward weights from CRC32_INIT (flexctl_crc.h) */
    uint32_t master_crc_reg;    /* zero-started CRC register of the masters */
    flexctl_crc32_shift_t master_shift; /* T^(master words) of this configuration (flexctl_crc.h) */
    uint32_t learn_steps;     /* wraps at 2^32 (Python: unbounded; 1 year at 125 Hz) */
    uint32_t torque_clamps;
    uint32_t saturations;
    uint32_t sensor_timeouts;
    uint32_t faults;
    uint32_t sat;             /* saturations within the current step */
    uint32_t clamp;           /* output clamp within the current step */
    flexctl_supervisor_t supervisor; /* learning supervisor (flexctl_supervisor.c) */
    int32_t state_z_qs[FLEXCTL_MAX_STATES]; /* full-state observer estimate, Q.S of each state's unit */
    int32_t state_shift_qs;                 /* the reference change of the last observer step, rad Q.S */
    int32_t state_desired_prev;             /* setpoint counts of the last step */
    uint8_t state_first;                    /* 1: the next step is the observer's first sample */
} flexctl_t;

/* Initialise ctl: state INIT, estimators cleared, gains copied, weights loaded (forward derived,
 * CRC stored). params and weights must stay valid (const, usually flash): weights is also the
 * image flexctl_reset_weights restores. Returns FLEXCTL_OK or FLEXCTL_ERR_*. */
int flexctl_init(flexctl_t *ctl, const flexctl_params_t *params, const flexctl_weights_t *weights);

/* One control period (docs/controller.md steps 1-8). */
void flexctl_step(flexctl_t *ctl, const flexctl_measurement_t *m, flexctl_command_t *cmd);

void flexctl_arm(flexctl_t *ctl);            /* INIT -> READY */
void flexctl_enable(flexctl_t *ctl);         /* INIT/READY -> RUN; a FAULT stays latched */
void flexctl_disable(flexctl_t *ctl);        /* RUN -> READY */
void flexctl_reset(flexctl_t *ctl);          /* -> READY, clear fault, estimators, history */
void flexctl_sensor_timeout(flexctl_t *ctl); /* count it, latch FAULT(SENSOR_TIMEOUT) */
void flexctl_set_learning(flexctl_t *ctl, int enabled); /* on: also ends a fixed-gain fallback */
/* Switch the friction feed-forward on or off (constants: params->friction); only in INIT and READY
 * (FLEXCTL_ERR_STATE otherwise, nothing changed), so a running command never jumps by the friction. */
int flexctl_set_friction(flexctl_t *ctl, int enabled);

/* Copy the master weights out (for saving to flash). */
void flexctl_save_weights(const flexctl_t *ctl, flexctl_weights_t *out);
/* Load master weights (forward re-derived, CRC stored, and taken as the supervisor's good snapshot);
 * FLEXCTL_ERR_WEIGHTS leaves ctl as it was. */
int flexctl_restore_weights(flexctl_t *ctl, const flexctl_weights_t *weights);

void flexctl_get_status(const flexctl_t *ctl, flexctl_status_t *out);

/* Replace the run-time gains (all eleven at once, so a cost is never half updated). Only in INIT
 * and READY (FLEXCTL_ERR_STATE otherwise); FLEXCTL_ERR_GAIN for a gain outside fixed_gain_t's
 * range. On error nothing changes. */
int flexctl_set_gains(flexctl_t *ctl, const flexctl_gains_t *gains);
void flexctl_get_gains(const flexctl_t *ctl, flexctl_gains_t *out);
/* Restore the weights given to flexctl_init (forward re-derived, CRC re-stored). In every state
 * but RUN (FLEXCTL_ERR_STATE): in FAULT it repairs corrupted weights; flexctl_reset then clears
 * the fault. */
int flexctl_reset_weights(flexctl_t *ctl);

#endif /* FLEXCTL_H */
