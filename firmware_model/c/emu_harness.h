/*
 * emu_harness.h - the objects and entry points of the emulator image (emu_harness.c) that the
 * emulator (firmware_model/cortex_m) reads, writes and calls at their ELF addresses; emu.ld keeps
 * every one of them through --gc-sections.
 */
#ifndef EMU_HARNESS_H
#define EMU_HARNESS_H

#include <stdint.h>

#include "flexctl.h"
#include "flexlink_secoc.h"

extern const flexctl_weights_t flexctl_emu_initial_weights; /* FLEXCTL_WEIGHTS_INIT */
extern flexctl_t flexctl_emu_ctl;
extern flexctl_measurement_t flexctl_emu_measurement;      /* written before each flexctl_step */
extern flexctl_command_t flexctl_emu_command;              /* read after it */
extern flexctl_status_t flexctl_emu_status;                /* flexctl_emu_read */
extern flexctl_weights_t flexctl_emu_weights;              /* flexctl_emu_read */
extern volatile int32_t flexctl_emu_result;                /* FLEXCTL_OK or FLEXCTL_ERR_* of init / restore */
extern uint8_t flexctl_emu_secoc_raw[FLEXLINK_SECOC_KEY_BYTES];
extern uint8_t flexctl_emu_secoc_frames[8u * FLEXLINK_SECOC_MAX_FRAMES];
extern flexlink_secoc_key_t flexctl_emu_secoc_key;
extern flexlink_secoc_freshness_t flexctl_emu_secoc_freshness;
/* offsetof(flexctl_t, weight_crc32), sizeof(flexctl_t), offsetof(flexctl_t, master),
 * sizeof(flexctl_status_t), offsetof(flexctl_t, w_hidden_qw), offsetof(flexctl_t, w_output_qw) [bytes] */
extern const uint32_t flexctl_emu_layout[6];

void flexctl_emu_halt(void);                           /* the return address of every call: spins */
void flexctl_emu_init(void);                           /* flexctl_init -> flexctl_emu_result */
void flexctl_emu_secoc_init(void);                     /* key from flexctl_emu_secoc_raw, freshness cleared */
void flexctl_emu_step(void);                           /* one flexctl_step */
void flexctl_emu_op(int32_t op);                       /* a golden op (c_golden.GoldenOp) */
void flexctl_emu_flip(uint32_t offset, uint32_t bit);  /* flip a bit of flexctl_emu_ctl */
void flexctl_emu_read(void);                           /* status and master weights out */

#endif /* EMU_HARNESS_H */
