/*
 * golden_runner.c - replay golden vectors (written by firmware_model/c_golden.py from the
 * Python model) through the C controller and compare every output (CMSIS-DSP style test).
 *
 * Usage: golden_runner FILE...   exit status 0 when every step and checkpoint matches.
 *        golden_runner --nyquist N  N steps in RUN, learning on, of an encoder alternating between the
 *                                   int32 extremes and strains between the int16 extremes (a
 *                                   sanitizer build shows that no state overflows); prints the status.
 * The file layout is documented in firmware_model/c_golden.py; the controller is built with
 * this bundle's flexctl_params.h, which must be the configuration the file was made for.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flexctl_host.h"

enum { OP_NONE, OP_ARM, OP_ENABLE, OP_DISABLE, OP_RESET, OP_SENSOR_TIMEOUT, OP_LEARNING_ON, OP_LEARNING_OFF, OP_CORRUPT,
       OP_RESTORE_WEIGHTS, OP_CORRUPT_SNAPSHOT };

typedef struct {
    const unsigned char *p;
    const unsigned char *end;
} reader_t;

static int need(reader_t *r, size_t n)
{
    return (size_t)(r->end - r->p) >= n;
}

static uint64_t get_le(reader_t *r, unsigned bytes)
{
    uint64_t v = 0;
    unsigned k;
    for (k = 0; k < bytes; ++k) {
        v |= (uint64_t)r->p[k] << (8u * k);
    }
    r->p += bytes;
    return v;
}

static int64_t get_signed(reader_t *r, unsigned bytes)
{
    const uint64_t v = get_le(r, bytes);
    const uint64_t sign = (uint64_t)1 << (8u * bytes - 1u);
    return bytes == 8u ? (int64_t)v : (int64_t)((v ^ sign) - sign);
}

static unsigned long mismatches;

static void expect(const char *what, uint32_t step, int64_t got, int64_t want)
{
    if (got != want) {
        if (mismatches < 20u) {
            fprintf(stderr, "step %lu: %s = %lld, expected %lld\n", (unsigned long)step, what, (long long)got,
                    (long long)want);
        }
        ++mismatches;
    }
}

static void apply(flexctl_t *ctl, unsigned op)
{
    switch (op) {
    case OP_ARM: flexctl_arm(ctl); break;
    case OP_ENABLE: flexctl_enable(ctl); break;
    case OP_DISABLE: flexctl_disable(ctl); break;
    case OP_RESET: flexctl_reset(ctl); break;
    case OP_SENSOR_TIMEOUT: flexctl_sensor_timeout(ctl); break;
    case OP_LEARNING_ON: flexctl_set_learning(ctl, 1); break;
    case OP_LEARNING_OFF: flexctl_set_learning(ctl, 0); break;
    case OP_CORRUPT: flexctl_host_corrupt_weight(ctl); break;
    case OP_RESTORE_WEIGHTS: (void)flexctl_restore_weights(ctl, &flexctl_host_weights); break;
    case OP_CORRUPT_SNAPSHOT: flexctl_host_corrupt_snapshot(ctl); break;
    default: break;
    }
}

static int check_checkpoint(reader_t *r, const flexctl_t *ctl, uint32_t step, uint32_t hidden)
{
    flexctl_status_t s;
    flexctl_weights_t w;
    uint32_t k;
    const size_t size = 2u + 5u * 4u + 6u * 4u + 4u * 4u + 1u + 8u * (hidden * FLEXCTL_COLUMNS + hidden + 1u);
    if (!need(r, size)) {
        return 0;
    }
    flexctl_get_status(ctl, &s);
    flexctl_save_weights(ctl, &w);
    expect("fault_code", step, s.fault_code, (int64_t)get_le(r, 1));
    expect("learning_enabled", step, s.learning_enabled, (int64_t)get_le(r, 1));
    expect("torque_clamps", step, s.torque_clamps, (int64_t)get_le(r, 4));
    expect("saturations", step, s.saturations, (int64_t)get_le(r, 4));
    expect("sensor_timeouts", step, s.sensor_timeouts, (int64_t)get_le(r, 4));
    expect("faults", step, s.faults, (int64_t)get_le(r, 4));
    expect("learn_steps", step, s.learn_steps, (int64_t)get_le(r, 4));
    expect("cost_tip_qs", step, s.cost_tip_qs, get_signed(r, 4));
    expect("cost_torque_qs", step, s.cost_torque_qs, get_signed(r, 4));
    expect("cost_velocity_qs", step, s.cost_velocity_qs, get_signed(r, 4));
    expect("e_tip_qs", step, s.e_tip_qs, get_signed(r, 4));
    expect("v_hub_qs", step, s.v_hub_qs, get_signed(r, 4));
    expect("dj_dtau_qs", step, s.dj_dtau_qs, get_signed(r, 4));
    expect("cost_filtered_qs", step, s.cost_filtered_qs, get_signed(r, 4));
    expect("supervisor_freezes", step, s.supervisor_freezes, (int64_t)get_le(r, 4));
    expect("supervisor_fallbacks", step, s.supervisor_fallbacks, (int64_t)get_le(r, 4));
    expect("supervisor_crc_mismatches", step, s.supervisor_crc_mismatches, (int64_t)get_le(r, 4));
    expect("supervisor_law_active", step, s.supervisor_law_active, (int64_t)get_le(r, 1));
    for (k = 0; k < hidden * FLEXCTL_COLUMNS; ++k) {
        expect("hidden_qm", step, w.hidden_qm[k], get_signed(r, 8));
    }
    for (k = 0; k < hidden + 1u; ++k) {
        expect("output_qm", step, w.output_qm[k], get_signed(r, 8));
    }
    return 1;
}

static int run_file(const char *path)
{
    static unsigned char data[16u << 20];
    static flexctl_t ctl;
    FILE *f = fopen(path, "rb");
    reader_t r;
    size_t n;
    uint32_t steps, gauges, hidden, interval, crc, k, i;
    unsigned long before = mismatches;

    if (f == NULL) {
        fprintf(stderr, "%s: cannot open\n", path);
        return 0;
    }
    n = fread(data, 1, sizeof data, f);
    fclose(f);
    r.p = data;
    r.end = data + n;
    if (n < 28u || memcmp(data, "FLXG", 4) != 0) {
        fprintf(stderr, "%s: not a golden vector file\n", path);
        return 0;
    }
    r.p += 4;
    if (get_le(&r, 4) != 2u) {
        fprintf(stderr, "%s: unsupported version\n", path);
        return 0;
    }
    steps = (uint32_t)get_le(&r, 4);
    gauges = (uint32_t)get_le(&r, 4);
    hidden = (uint32_t)get_le(&r, 4);
    interval = (uint32_t)get_le(&r, 4);
    crc = (uint32_t)get_le(&r, 4);
    if (hidden != flexctl_host_params.hidden_units || gauges != flexctl_host_params.gauge_count || interval == 0u) {
        fprintf(stderr, "%s: made for %lu hidden units and %lu gauges; this build has %u and %u\n", path,
                (unsigned long)hidden, (unsigned long)gauges, flexctl_host_params.hidden_units,
                flexctl_host_params.gauge_count);
        return 0;
    }
    if (flexctl_host_init(&ctl) != FLEXCTL_OK) {
        fprintf(stderr, "%s: flexctl_init failed\n", path);
        return 0;
    }
    expect("initial weight_crc32", 0, ctl.weight_crc32, crc);
    for (k = 0; k < steps; ++k) {
        flexctl_measurement_t m;
        flexctl_command_t c;
        unsigned op;
        if (!need(&r, 1u + 12u + 2u * gauges + 7u)) {
            fprintf(stderr, "%s: truncated at step %lu\n", path, (unsigned long)k);
            return 0;
        }
        memset(&m, 0, sizeof m);
        op = (unsigned)get_le(&r, 1);
        m.encoder_counts = (int32_t)get_signed(&r, 4);
        m.setpoint_counts = (int32_t)get_signed(&r, 4);
        m.tip_truth_counts = (int32_t)get_signed(&r, 4);
        for (i = 0; i < gauges; ++i) {
            m.strain_adc[i] = (int16_t)get_signed(&r, 2);
        }
        apply(&ctl, op);
        flexctl_step(&ctl, &m, &c);
        expect("torque_q15", k, c.torque_q15, get_signed(&r, 2));
        expect("state", k, c.state, (int64_t)get_le(&r, 1));
        expect("weight_crc32", k, ctl.weight_crc32, (int64_t)get_le(&r, 4));
        if ((k + 1u) % interval == 0u || k + 1u == steps) {
            if (!check_checkpoint(&r, &ctl, k, hidden)) {
                fprintf(stderr, "%s: truncated checkpoint at step %lu\n", path, (unsigned long)k);
                return 0;
            }
        }
    }
    if (r.p != r.end) {
        fprintf(stderr, "%s: trailing bytes\n", path);
        return 0;
    }
    printf("%s: %lu steps, %lu mismatches\n", path, (unsigned long)steps, mismatches - before);
    return mismatches == before;
}

/* --nyquist N: the worst input for the Tustin state (docs/fixed-point.md); 0 on completion. */
static int run_nyquist(unsigned long steps)
{
    static flexctl_t ctl;
    flexctl_measurement_t m;
    flexctl_command_t c;
    flexctl_status_t s;
    unsigned long k;
    uint32_t i;
    if (flexctl_host_init(&ctl) != FLEXCTL_OK) {
        fprintf(stderr, "flexctl_init failed\n");
        return 0;
    }
    memset(&m, 0, sizeof m);
    flexctl_enable(&ctl);
    flexctl_set_learning(&ctl, 1);
    for (k = 0; k < steps; ++k) {
        const int hi = (k & 1u) == 0u;
        m.encoder_counts = hi ? INT32_MAX : INT32_MIN;
        m.setpoint_counts = hi ? INT32_MIN : INT32_MAX;
        m.tip_truth_counts = m.setpoint_counts;
        for (i = 0; i < FLEXCTL_MAX_GAUGES; ++i) {
            m.strain_adc[i] = (int16_t)(hi ? INT16_MAX : INT16_MIN);
        }
        flexctl_step(&ctl, &m, &c);
    }
    flexctl_get_status(&ctl, &s);
    printf("nyquist: %lu steps, state %u, fault %u, saturations %lu, learn_steps %lu, tustin_x_qv %lld, v_hub_qs %ld\n",
           steps, (unsigned)s.state, (unsigned)s.fault_code, (unsigned long)s.saturations,
           (unsigned long)s.learn_steps, (long long)ctl.tustin_x_qv, (long)s.v_hub_qs);
    return 1;
}

int main(int argc, char **argv)
{
    int ok = argc > 1;
    int a;
    if (argc == 3 && strcmp(argv[1], "--nyquist") == 0) {
        return run_nyquist(strtoul(argv[2], NULL, 10)) ? EXIT_SUCCESS : EXIT_FAILURE;
    }
    for (a = 1; a < argc; ++a) {
        ok = run_file(argv[a]) && ok;
    }
    if (argc <= 1) {
        fprintf(stderr, "usage: %s FILE...\n", argv[0]);
    }
    return ok ? EXIT_SUCCESS : EXIT_FAILURE;
}
