/*
 * flexlink_secoc.h - authenticated flexlink frames, AUTOSAR SecOC style (docs/security.md; the C twin
 * of hil/can/secoc.py and hil/can/freshness.py, checked against them and against the RFC 4493 test
 * vectors by tests/firmware_model/test_c_secoc.py).
 *
 * AES-128 (FIPS-197) and AES-CMAC (RFC 4493) of our own: no floating point, no allocation, no .data/.bss
 * (every state lives in the caller's structs). Two implementations of the block cipher, the same result:
 * the default works on 32-bit state columns with one 1 KB const T-table (flash) and rotations; built with
 * -DFLEXLINK_SECOC_AES_REFERENCE, the byte-oriented reference (S-box and xtime only, FIPS-197 5.1). The MAC of a
 * secured message is the first 4 bytes of AES-CMAC(key, data id (2 bytes LE) || the secured frames'
 * 8 bytes each || 64-bit freshness value (8 bytes BE)); its SecOcAuth frame carries that MAC and the
 * 16 least significant bits of the freshness value (FV).
 *
 * The key is not part of the exported bundle: the application provisions it (hal_secoc_key in hal.h,
 * e.g. from a flash page written at commissioning, separately from the firmware image), so every
 * export stays byte-identical and one image serves every deployment.
 */
#ifndef FLEXLINK_SECOC_H
#define FLEXLINK_SECOC_H

#include <stdint.h>

#define FLEXLINK_SECOC_KEY_BYTES 16u
#define FLEXLINK_SECOC_BLOCK_BYTES 16u
#define FLEXLINK_SECOC_MAX_FRAMES 2u /* SensorFrame + SensorStrain */
#define FLEXLINK_SECOC_FRESHNESS_BITS 16u

#define FLEXLINK_SECOC_ROUND_KEY_WORDS 44u

/* An expanded key, as column words (bytes 4 c .. 4 c + 3 of a block in word c, byte 4 c + i at bits 8 i):
 * the 11 AES-128 round keys (word 4 r + c is column c of round key r) and the two CMAC subkeys. */
typedef struct {
    uint32_t round_keys[FLEXLINK_SECOC_ROUND_KEY_WORDS];
    uint32_t k1[4];
    uint32_t k2[4];
} flexlink_secoc_key_t;

/* The receiver's freshness state of one secured message: zero-initialise. */
typedef struct {
    uint8_t have_last;
    uint64_t last_fv; /* the last authenticated FV */
} flexlink_secoc_freshness_t;

/* Expand raw (16 bytes) into key: round keys and CMAC subkeys K1, K2. */
void flexlink_secoc_init(flexlink_secoc_key_t *key, const uint8_t raw[FLEXLINK_SECOC_KEY_BYTES]);

/* One AES-128 block encryption. */
void flexlink_aes128_encrypt(const flexlink_secoc_key_t *key, const uint8_t in[FLEXLINK_SECOC_BLOCK_BYTES],
                             uint8_t out[FLEXLINK_SECOC_BLOCK_BYTES]);

/* The full AES-CMAC tag of msg (len bytes, any length). */
void flexlink_aes_cmac(const flexlink_secoc_key_t *key, const uint8_t *msg, uint32_t len,
                       uint8_t tag[FLEXLINK_SECOC_BLOCK_BYTES]);

/* The truncated MAC (first 4 tag bytes, big-endian) of frames (n_frames 1..2, 8 bytes each) sent
 * under data_id with freshness value fv; 0 when n_frames is out of range. */
uint32_t flexlink_secoc_mac(const flexlink_secoc_key_t *key, uint16_t data_id, const uint8_t *frames,
                            uint32_t n_frames, uint64_t fv);

/* The smallest FV above the last authenticated one whose 16 low bits are lsb (any FV when none yet). */
uint64_t flexlink_secoc_reconstruct(const flexlink_secoc_freshness_t *freshness, uint16_t lsb);

/* 1 when mac authenticates frames with the FV rebuilt from lsb (the freshness state then moves to it);
 * 0 otherwise, state unchanged. */
int flexlink_secoc_verify(const flexlink_secoc_key_t *key, flexlink_secoc_freshness_t *freshness, uint16_t data_id,
                          const uint8_t *frames, uint32_t n_frames, uint16_t lsb, uint32_t mac);

/* Protocol version 5: freshness that survives a reset (flexlink_nvm.h keeps the trip counter). Every FV is
 * trip << 32 | count; a receiver authenticates only FVs of its trip (hil/can/freshness.py reconstruct_in_trip). */
#define FLEXLINK_SECOC_TRIP_SHIFT 32u

/* The FV of message count in trip. */
uint64_t flexlink_secoc_trip_fv(uint32_t trip, uint32_t count);

/* Start a receiver's stream afresh in trip (nothing authenticated in it yet: any FV of the trip). */
void flexlink_secoc_freshness_start(flexlink_secoc_freshness_t *freshness, uint32_t trip);

/* flexlink_secoc_verify, and 0 when the FV rebuilt from lsb lies outside trip. */
int flexlink_secoc_verify_in_trip(const flexlink_secoc_key_t *key, flexlink_secoc_freshness_t *freshness,
                                  uint32_t trip, uint16_t data_id, const uint8_t *frames, uint32_t n_frames,
                                  uint16_t lsb, uint32_t mac);

/* The MAC of the trip sync: the controller's HeartbeatController frame (8 bytes) under data_id with FV = trip << 32
 * (its SecOcAuth carries secured_message 6 and freshness = trip). */
uint32_t flexlink_secoc_sync_mac(const flexlink_secoc_key_t *key, uint16_t data_id, const uint8_t heartbeat[8],
                                 uint32_t trip);

#endif /* FLEXLINK_SECOC_H */
