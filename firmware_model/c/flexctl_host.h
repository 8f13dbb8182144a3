/*
 * flexctl_host.h - host-only glue (not for the MCU): the generated parameters and initial
 * weights as linkable objects, for the ctypes wrapper (firmware_model/c_controller.py) and
 * the golden-vector runner.
 */
#ifndef FLEXCTL_HOST_H
#define FLEXCTL_HOST_H

#include <stdint.h>

#include "flexctl.h"

extern const flexctl_params_t flexctl_host_params;   /* FLEXCTL_PARAMS_INIT */
extern const flexctl_weights_t flexctl_host_weights; /* FLEXCTL_WEIGHTS_INIT */

/* Which struct flexctl_host_sizeof measures (the ctypes wrapper checks its mirrors). */
enum {
    FLEXCTL_HOST_STATE = 0,
    FLEXCTL_HOST_WEIGHTS = 1,
    FLEXCTL_HOST_MEASUREMENT = 2,
    FLEXCTL_HOST_COMMAND = 3,
    FLEXCTL_HOST_STATUS = 4,
    FLEXCTL_HOST_GAINS = 5
};

uint32_t flexctl_host_sizeof(int which);
uint32_t flexctl_host_max_hidden(void);
/* FLEXCTL_PARAMS_CRC32 of the flexctl_params.h this library was compiled with (c_params.params_crc32). */
uint32_t flexctl_host_params_crc32(void);
int flexctl_host_init(flexctl_t *ctl);
/* flexctl_init with the generated parameters and the caller's weights (kept: the reset target). */
int flexctl_host_init_weights(flexctl_t *ctl, const flexctl_weights_t *weights);
/* Test hook: flip bit 0 of master hidden weight 0 (a weight corruption; a second call repairs). */
void flexctl_host_corrupt_weight(flexctl_t *ctl);

/* Test hook: flip bit 0 of the supervisor's snapshot of master hidden weight 0 (its CRC then mismatches). */
void flexctl_host_corrupt_snapshot(flexctl_t *ctl);

#endif /* FLEXCTL_HOST_H */
