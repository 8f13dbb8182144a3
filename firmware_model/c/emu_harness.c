/*
 * emu_harness.c - the controller as a bare-metal image for the Cortex-M emulator
 * (firmware_model/cortex_m): the generated parameters and initial weights as const objects, one
 * flexctl_t in RAM, entry points for init and the golden ops. The emulator calls these functions
 * and flexctl_step itself (AAPCS; the return address is flexctl_emu_halt), and reads and writes the
 * objects below at their ELF addresses. Built and linked (emu.ld) by `make emu-<cpu>`.
 */
#include "emu_harness.h"

#include <stddef.h>
#include <string.h>

#include "flexctl.h"
#include "flexctl_crc.h"
#include "flexctl_params.h"
#include "flexlink_secoc.h"

static const flexctl_params_t flexctl_emu_params = FLEXCTL_PARAMS_INIT;
const flexctl_weights_t flexctl_emu_initial_weights = FLEXCTL_WEIGHTS_INIT;
flexctl_t flexctl_emu_ctl;
flexctl_measurement_t flexctl_emu_measurement;
flexctl_command_t flexctl_emu_command;
flexctl_status_t flexctl_emu_status;
flexctl_weights_t flexctl_emu_weights;
volatile int32_t flexctl_emu_result;
/* SecOC: the emulator writes the raw key and the secured frames, then calls flexctl_emu_secoc_init and
 * flexlink_secoc_verify / flexlink_secoc_mac itself (arguments 5.. on the stack). */
uint8_t flexctl_emu_secoc_raw[FLEXLINK_SECOC_KEY_BYTES];
uint8_t flexctl_emu_secoc_frames[8u * FLEXLINK_SECOC_MAX_FRAMES];
flexlink_secoc_key_t flexctl_emu_secoc_key;
flexlink_secoc_freshness_t flexctl_emu_secoc_freshness;
/* Layout facts the emulator reads from the ELF. */
const uint32_t flexctl_emu_layout[6] = {
    (uint32_t)offsetof(flexctl_t, weight_crc32), (uint32_t)sizeof(flexctl_t),
    (uint32_t)offsetof(flexctl_t, master), (uint32_t)sizeof(flexctl_status_t),
    (uint32_t)offsetof(flexctl_t, w_hidden_qw), (uint32_t)offsetof(flexctl_t, w_output_qw)};

/* The emulator stops when the return address reaches here. */
void flexctl_emu_halt(void)
{
    for (;;) {
    }
}

void flexctl_emu_init(void)
{
    flexctl_emu_result = flexctl_init(&flexctl_emu_ctl, &flexctl_emu_params, &flexctl_emu_initial_weights);
}

void flexctl_emu_secoc_init(void)
{
    flexlink_secoc_init(&flexctl_emu_secoc_key, flexctl_emu_secoc_raw);
    flexctl_emu_secoc_freshness.have_last = 0u;
    flexctl_emu_secoc_freshness.last_fv = 0u;
}

void flexctl_emu_step(void)
{
    flexctl_step(&flexctl_emu_ctl, &flexctl_emu_measurement, &flexctl_emu_command);
}

/* The golden ops (c_golden.GoldenOp, golden_runner.c apply_op). */
void flexctl_emu_op(int32_t op)
{
    switch (op) {
    case 1: flexctl_arm(&flexctl_emu_ctl); break;
    case 2: flexctl_enable(&flexctl_emu_ctl); break;
    case 3: flexctl_disable(&flexctl_emu_ctl); break;
    case 4: flexctl_reset(&flexctl_emu_ctl); break;
    case 5: flexctl_sensor_timeout(&flexctl_emu_ctl); break;
    case 6: flexctl_set_learning(&flexctl_emu_ctl, 1); break;
    case 7: flexctl_set_learning(&flexctl_emu_ctl, 0); break;
    case 8: flexctl_emu_ctl.master.hidden_qm[0] ^= 1; break;
    case 9: flexctl_emu_result = flexctl_restore_weights(&flexctl_emu_ctl, &flexctl_emu_initial_weights); break;
    case 10: flexctl_emu_ctl.supervisor.snapshot.hidden_qm[0] ^= 1; break;
    default: break;
    }
}

/* Flip bit `bit` of byte `offset` of the weight image (fault injection for the tests). */
void flexctl_emu_flip(uint32_t offset, uint32_t bit)
{
    ((volatile uint8_t *)&flexctl_emu_ctl)[offset] ^= (uint8_t)(1u << bit);
}

void flexctl_emu_read(void)
{
    flexctl_get_status(&flexctl_emu_ctl, &flexctl_emu_status);
    flexctl_save_weights(&flexctl_emu_ctl, &flexctl_emu_weights);
}

#ifdef EMU_HW_CRC
/* flexctl_hal_crc32 on a CRC peripheral the emulator models at 0x40023000 (STM32 register
 * layout: DR, CR bit 0 RESET loads INIT), configured zlib-compatible (REV_IN = word, REV_OUT),
 * so DR reads the reflected CRC register; on a real STM32, INIT takes __RBIT(crc). */
#define EMU_CRC_DR (*(volatile uint32_t *)0x40023000u)
#define EMU_CRC_CR (*(volatile uint32_t *)0x40023008u)
#define EMU_CRC_INIT (*(volatile uint32_t *)0x40023010u)
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words)
{
    const uint32_t *end = data + words;
    const uint32_t *octets_end = data + (words & ~7u);
    EMU_CRC_INIT = crc;
    EMU_CRC_CR = 1u;
    while (data != octets_end) { /* eight words loaded first (one LDM), then fed: the unit's 4 cycles per word set the pace */
        const uint32_t w0 = data[0];
        const uint32_t w1 = data[1];
        const uint32_t w2 = data[2];
        const uint32_t w3 = data[3];
        const uint32_t w4 = data[4];
        const uint32_t w5 = data[5];
        const uint32_t w6 = data[6];
        const uint32_t w7 = data[7];
        EMU_CRC_DR = w0;
        EMU_CRC_DR = w1;
        EMU_CRC_DR = w2;
        EMU_CRC_DR = w3;
        EMU_CRC_DR = w4;
        EMU_CRC_DR = w5;
        EMU_CRC_DR = w6;
        EMU_CRC_DR = w7;
        data += 8;
    }
    while (data != end) {
        EMU_CRC_DR = *data++;
    }
    return EMU_CRC_DR;
}
#endif

/* No libc: the struct copies GCC may turn into calls. */
void *memcpy(void *dst, const void *src, size_t n)
{
    volatile uint8_t *d = dst;
    const volatile uint8_t *s = src;
    while (n--) {
        *d++ = *s++;
    }
    return dst;
}

void *memset(void *dst, int c, size_t n)
{
    volatile uint8_t *d = dst;
    while (n--) {
        *d++ = (uint8_t)c;
    }
    return dst;
}
