/*
 * flexctl_crc.h - the weight-image CRC-32 hook of the flexlink controller.
 *
 * flexctl_step verifies the CRC-32 (zlib / IEEE 802.3, reflected, poly 0xEDB88320) of the weight
 * image before it uses a weight, and every learning step stores the CRC of the updated image
 * (docs/firmware-cost.md "Weight integrity"). The image is the forward weights (int32) then the
 * masters (int64), little-endian, exactly as they lie in flexctl_t, so the CRC runs straight
 * over memory, one 32-bit word at a time.
 *
 * flexctl_hal_crc32 is the one place that computes it. flexctl_crc.c gives the software
 * default (slicing-by-4 tables, one word per iteration); a board support package with a CRC
 * peripheral (STM32G4/L4 CRC unit: REV_IN = word, REV_OUT = 1 makes it zlib-compatible)
 * compiles with -DFLEXCTL_HAL_CRC32_EXTERNAL and defines the function itself. The result must be identical to the
 * software default for every input: the stored CRC is telemetry, bit-exact with the Python model.
 */
#ifndef FLEXCTL_CRC_H
#define FLEXCTL_CRC_H

#include <stdint.h>

#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the weight CRC runs over memory: flexctl needs a little-endian target"
#endif

/* Continue the CRC-32 register crc (start: CRC32_INIT; the finished CRC is crc ^ CRC32_INIT) over
 * the words/4 little-endian 32-bit words at data (4-byte aligned). Returns the new register. */
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words);

/*
 * The CRC register is linear (zlib's crc32_combine): over n words D, R(a, D) = T^n(a) ^ R(0, D),
 * where T advances the register through one zero word. flexctl_step keeps the register of the
 * forward weights (from CRC32_INIT) and the zero-started register of the masters apart, and the
 * image CRC is T^n(forward) ^ masters ^ CRC32_INIT with n the master words (docs/firmware-cost.md
 * "Weight integrity").
 *
 * flexctl_crc32_shift_init(table, words) fills the nibble table of T^words once per configuration;
 * flexctl_crc32_shift(table, reg) is T^words(reg): eight lookups, one per nibble of reg.
 */
typedef struct {
    uint32_t nibble[8][16]; /* nibble[k][v] = T^words(v << 4k) */
} flexctl_crc32_shift_t;

void flexctl_crc32_shift_init(flexctl_crc32_shift_t *table, uint32_t words);
uint32_t flexctl_crc32_shift(const flexctl_crc32_shift_t *table, uint32_t reg);

#endif /* FLEXCTL_CRC_H */
