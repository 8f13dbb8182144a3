/*
 * flexctl_host.c - host-only glue, see flexctl_host.h.
 */
#include "flexctl_host.h"

#include "flexctl_params.h"

const flexctl_params_t flexctl_host_params = FLEXCTL_PARAMS_INIT;
const flexctl_weights_t flexctl_host_weights = FLEXCTL_WEIGHTS_INIT;

uint32_t flexctl_host_sizeof(int which)
{
    switch (which) {
    case FLEXCTL_HOST_STATE:
        return (uint32_t)sizeof(flexctl_t);
    case FLEXCTL_HOST_WEIGHTS:
        return (uint32_t)sizeof(flexctl_weights_t);
    case FLEXCTL_HOST_MEASUREMENT:
        return (uint32_t)sizeof(flexctl_measurement_t);
    case FLEXCTL_HOST_COMMAND:
        return (uint32_t)sizeof(flexctl_command_t);
    case FLEXCTL_HOST_STATUS:
        return (uint32_t)sizeof(flexctl_status_t);
    case FLEXCTL_HOST_GAINS:
        return (uint32_t)sizeof(flexctl_gains_t);
    default:
        return 0u;
    }
}

uint32_t flexctl_host_params_crc32(void)
{
    return FLEXCTL_PARAMS_CRC32;
}

uint32_t flexctl_host_max_hidden(void)
{
    return FLEXCTL_MAX_HIDDEN;
}

int flexctl_host_init(flexctl_t *ctl)
{
    return flexctl_init(ctl, &flexctl_host_params, &flexctl_host_weights);
}

int flexctl_host_init_weights(flexctl_t *ctl, const flexctl_weights_t *weights)
{
    return flexctl_init(ctl, &flexctl_host_params, weights);
}

void flexctl_host_corrupt_weight(flexctl_t *ctl)
{
    ctl->master.hidden_qm[0] ^= 1;
}

void flexctl_host_corrupt_snapshot(flexctl_t *ctl)
{
    ctl->supervisor.snapshot.hidden_qm[0] ^= 1;
}
