/* flexlink_secoc.c - AES-128, AES-CMAC and the SecOC freshness check (see flexlink_secoc.h). */
#include "flexlink_secoc.h"

static const uint8_t SBOX[256] = {
    0x63, 0x7c, 0x77, 0x7b, 0xf2, 0x6b, 0x6f, 0xc5, 0x30, 0x01, 0x67, 0x2b, 0xfe, 0xd7, 0xab, 0x76,
    0xca, 0x82, 0xc9, 0x7d, 0xfa, 0x59, 0x47, 0xf0, 0xad, 0xd4, 0xa2, 0xaf, 0x9c, 0xa4, 0x72, 0xc0,
    0xb7, 0xfd, 0x93, 0x26, 0x36, 0x3f, 0xf7, 0xcc, 0x34, 0xa5, 0xe5, 0xf1, 0x71, 0xd8, 0x31, 0x15,
    0x04, 0xc7, 0x23, 0xc3, 0x18, 0x96, 0x05, 0x9a, 0x07, 0x12, 0x80, 0xe2, 0xeb, 0x27, 0xb2, 0x75,
    0x09, 0x83, 0x2c, 0x1a, 0x1b, 0x6e, 0x5a, 0xa0, 0x52, 0x3b, 0xd6, 0xb3, 0x29, 0xe3, 0x2f, 0x84,
    0x53, 0xd1, 0x00, 0xed, 0x20, 0xfc, 0xb1, 0x5b, 0x6a, 0xcb, 0xbe, 0x39, 0x4a, 0x4c, 0x58, 0xcf,
    0xd0, 0xef, 0xaa, 0xfb, 0x43, 0x4d, 0x33, 0x85, 0x45, 0xf9, 0x02, 0x7f, 0x50, 0x3c, 0x9f, 0xa8,
    0x51, 0xa3, 0x40, 0x8f, 0x92, 0x9d, 0x38, 0xf5, 0xbc, 0xb6, 0xda, 0x21, 0x10, 0xff, 0xf3, 0xd2,
    0xcd, 0x0c, 0x13, 0xec, 0x5f, 0x97, 0x44, 0x17, 0xc4, 0xa7, 0x7e, 0x3d, 0x64, 0x5d, 0x19, 0x73,
    0x60, 0x81, 0x4f, 0xdc, 0x22, 0x2a, 0x90, 0x88, 0x46, 0xee, 0xb8, 0x14, 0xde, 0x5e, 0x0b, 0xdb,
    0xe0, 0x32, 0x3a, 0x0a, 0x49, 0x06, 0x24, 0x5c, 0xc2, 0xd3, 0xac, 0x62, 0x91, 0x95, 0xe4, 0x79,
    0xe7, 0xc8, 0x37, 0x6d, 0x8d, 0xd5, 0x4e, 0xa9, 0x6c, 0x56, 0xf4, 0xea, 0x65, 0x7a, 0xae, 0x08,
    0xba, 0x78, 0x25, 0x2e, 0x1c, 0xa6, 0xb4, 0xc6, 0xe8, 0xdd, 0x74, 0x1f, 0x4b, 0xbd, 0x8b, 0x8a,
    0x70, 0x3e, 0xb5, 0x66, 0x48, 0x03, 0xf6, 0x0e, 0x61, 0x35, 0x57, 0xb9, 0x86, 0xc1, 0x1d, 0x9e,
    0xe1, 0xf8, 0x98, 0x11, 0x69, 0xd9, 0x8e, 0x94, 0x9b, 0x1e, 0x87, 0xe9, 0xce, 0x55, 0x28, 0xdf,
    0x8c, 0xa1, 0x89, 0x0d, 0xbf, 0xe6, 0x42, 0x68, 0x41, 0x99, 0x2d, 0x0f, 0xb0, 0x54, 0xbb, 0x16};

static uint8_t xtime(uint8_t x)
{
    return (uint8_t)((uint8_t)(x << 1) ^ (((x >> 7) & 1u) * 0x1Bu));
}

static void expand_key(uint8_t round_keys[176], const uint8_t raw[FLEXLINK_SECOC_KEY_BYTES])
{
    uint8_t rcon = 0x01u;
    uint32_t i;
    for (i = 0u; i < 16u; ++i) {
        round_keys[i] = raw[i];
    }
    for (i = 16u; i < 176u; i += 4u) {
        uint8_t t0 = round_keys[i - 4u];
        uint8_t t1 = round_keys[i - 3u];
        uint8_t t2 = round_keys[i - 2u];
        uint8_t t3 = round_keys[i - 1u];
        if ((i % 16u) == 0u) {
            uint8_t rotated = t0;
            t0 = (uint8_t)(SBOX[t1] ^ rcon);
            t1 = SBOX[t2];
            t2 = SBOX[t3];
            t3 = SBOX[rotated];
            rcon = xtime(rcon);
        }
        round_keys[i] = (uint8_t)(round_keys[i - 16u] ^ t0);
        round_keys[i + 1u] = (uint8_t)(round_keys[i - 15u] ^ t1);
        round_keys[i + 2u] = (uint8_t)(round_keys[i - 14u] ^ t2);
        round_keys[i + 3u] = (uint8_t)(round_keys[i - 13u] ^ t3);
    }
}

void flexlink_aes128_encrypt(const flexlink_secoc_key_t *key, const uint8_t in[FLEXLINK_SECOC_BLOCK_BYTES],
                             uint8_t out[FLEXLINK_SECOC_BLOCK_BYTES])
{
    uint8_t s[16];
    uint32_t i;
    uint32_t round;
    for (i = 0u; i < 16u; ++i) {
        s[i] = (uint8_t)(in[i] ^ key->round_keys[i]);
    }
    for (round = 1u; round <= 10u; ++round) {
        uint8_t t[16];
        const uint8_t *rk = &key->round_keys[16u * round];
        /* SubBytes and ShiftRows (state column-major: s[4c + r]) */
        for (i = 0u; i < 16u; ++i) {
            const uint32_t r = i % 4u;
            const uint32_t c = i / 4u;
            t[i] = SBOX[s[(4u * ((c + r) % 4u)) + r]];
        }
        if (round < 10u) { /* MixColumns */
            for (i = 0u; i < 16u; i += 4u) {
                const uint8_t a0 = t[i];
                const uint8_t a1 = t[i + 1u];
                const uint8_t a2 = t[i + 2u];
                const uint8_t a3 = t[i + 3u];
                const uint8_t all = (uint8_t)(a0 ^ a1 ^ a2 ^ a3);
                t[i] = (uint8_t)(a0 ^ all ^ xtime((uint8_t)(a0 ^ a1)));
                t[i + 1u] = (uint8_t)(a1 ^ all ^ xtime((uint8_t)(a1 ^ a2)));
                t[i + 2u] = (uint8_t)(a2 ^ all ^ xtime((uint8_t)(a2 ^ a3)));
                t[i + 3u] = (uint8_t)(a3 ^ all ^ xtime((uint8_t)(a3 ^ a0)));
            }
        }
        for (i = 0u; i < 16u; ++i) {
            s[i] = (uint8_t)(t[i] ^ rk[i]);
        }
    }
    for (i = 0u; i < 16u; ++i) {
        out[i] = s[i];
    }
}

/* out = in << 1 (128-bit, big-endian), xor 0x87 into the last byte when the top bit fell out (RFC 4493). */
static void double_block(const uint8_t in[16], uint8_t out[16])
{
    uint32_t i;
    uint8_t carry = (uint8_t)(in[0] >> 7);
    for (i = 0u; i < 15u; ++i) {
        out[i] = (uint8_t)((uint8_t)(in[i] << 1) | (in[i + 1u] >> 7));
    }
    out[15] = (uint8_t)((uint8_t)(in[15] << 1) ^ (carry * 0x87u));
}

void flexlink_secoc_init(flexlink_secoc_key_t *key, const uint8_t raw[FLEXLINK_SECOC_KEY_BYTES])
{
    uint8_t zero[16] = {0};
    uint8_t l[16];
    expand_key(key->round_keys, raw);
    flexlink_aes128_encrypt(key, zero, l);
    double_block(l, key->k1);
    double_block(key->k1, key->k2);
}

void flexlink_aes_cmac(const flexlink_secoc_key_t *key, const uint8_t *msg, uint32_t len,
                       uint8_t tag[FLEXLINK_SECOC_BLOCK_BYTES])
{
    uint8_t x[16] = {0};
    uint8_t last[16];
    uint32_t blocks = (len + 15u) / 16u;
    uint32_t b;
    uint32_t i;
    uint32_t complete = 0u;
    if (blocks == 0u) {
        blocks = 1u;
    } else if ((len % 16u) == 0u) {
        complete = 1u;
    } else {
        /* a partial last block: padded with 0x80 0x00 ... and masked with k2 */
    }
    for (b = 0u; (b + 1u) < blocks; ++b) {
        for (i = 0u; i < 16u; ++i) {
            x[i] = (uint8_t)(x[i] ^ msg[(16u * b) + i]);
        }
        flexlink_aes128_encrypt(key, x, x);
    }
    for (i = 0u; i < 16u; ++i) {
        const uint32_t at = (16u * (blocks - 1u)) + i;
        uint8_t byte;
        if (complete != 0u) {
            byte = (uint8_t)(msg[at] ^ key->k1[i]);
        } else {
            byte = (uint8_t)(((at < len) ? msg[at] : ((at == len) ? 0x80u : 0x00u)) ^ key->k2[i]);
        }
        last[i] = (uint8_t)(x[i] ^ byte);
    }
    flexlink_aes128_encrypt(key, last, tag);
}

uint32_t flexlink_secoc_mac(const flexlink_secoc_key_t *key, uint16_t data_id, const uint8_t *frames,
                            uint32_t n_frames, uint64_t fv)
{
    uint8_t data[2u + (8u * FLEXLINK_SECOC_MAX_FRAMES) + 8u];
    uint8_t tag[16];
    uint32_t len;
    uint32_t i;
    if ((n_frames < 1u) || (n_frames > FLEXLINK_SECOC_MAX_FRAMES)) {
        return 0u;
    }
    data[0] = (uint8_t)(data_id & 0xFFu);
    data[1] = (uint8_t)(data_id >> 8);
    len = 2u;
    for (i = 0u; i < (8u * n_frames); ++i) {
        data[len] = frames[i];
        ++len;
    }
    for (i = 0u; i < 8u; ++i) {
        data[len] = (uint8_t)(fv >> (56u - (8u * i)));
        ++len;
    }
    flexlink_aes_cmac(key, data, len, tag);
    return ((uint32_t)tag[0] << 24) | ((uint32_t)tag[1] << 16) | ((uint32_t)tag[2] << 8) | (uint32_t)tag[3];
}

uint64_t flexlink_secoc_reconstruct(const flexlink_secoc_freshness_t *freshness, uint16_t lsb)
{
    const uint64_t modulus = (uint64_t)1u << FLEXLINK_SECOC_FRESHNESS_BITS;
    uint64_t candidate;
    if (freshness->have_last == 0u) {
        return (uint64_t)lsb;
    }
    candidate = (freshness->last_fv & ~(modulus - 1u)) | (uint64_t)lsb;
    if (candidate <= freshness->last_fv) {
        candidate += modulus;
    }
    return candidate;
}

int flexlink_secoc_verify(const flexlink_secoc_key_t *key, flexlink_secoc_freshness_t *freshness, uint16_t data_id,
                          const uint8_t *frames, uint32_t n_frames, uint16_t lsb, uint32_t mac)
{
    uint64_t fv = flexlink_secoc_reconstruct(freshness, lsb);
    if ((n_frames < 1u) || (n_frames > FLEXLINK_SECOC_MAX_FRAMES) || (flexlink_secoc_mac(key, data_id, frames, n_frames, fv) != mac)) {
        return 0;
    }
    freshness->have_last = 1u;
    freshness->last_fv = fv;
    return 1;
}
