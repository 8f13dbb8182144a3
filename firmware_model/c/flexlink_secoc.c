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

/* Byte r (0..3) of column word w: row r of that state column. */
#define COLUMN_BYTE(w, r) ((uint8_t)((w) >> (8u * (r))))

/* Column c (bytes 4c..4c+3 of a block) as a word, row r at bits 8r, and back. */
#define LOAD_COLUMN(p, c)                                                                             \
    ((uint32_t)(p)[4u * (c)] | ((uint32_t)(p)[(4u * (c)) + 1u] << 8) | ((uint32_t)(p)[(4u * (c)) + 2u] << 16) \
     | ((uint32_t)(p)[(4u * (c)) + 3u] << 24))

static void store_column(uint8_t *p, uint32_t w)
{
    p[0] = COLUMN_BYTE(w, 0u);
    p[1] = COLUMN_BYTE(w, 1u);
    p[2] = COLUMN_BYTE(w, 2u);
    p[3] = COLUMN_BYTE(w, 3u);
}

static uint32_t sub_word(uint32_t w)
{
    return (uint32_t)SBOX[COLUMN_BYTE(w, 0u)] | ((uint32_t)SBOX[COLUMN_BYTE(w, 1u)] << 8)
           | ((uint32_t)SBOX[COLUMN_BYTE(w, 2u)] << 16) | ((uint32_t)SBOX[COLUMN_BYTE(w, 3u)] << 24);
}

static uint32_t ror32(uint32_t x, uint32_t n)
{
    return (x >> n) | (x << (32u - n));
}

/* FIPS-197 key expansion on column words (w[i] = w[i-4] ^ temp; RotWord is a rotation by 8). */
static void expand_key(uint32_t round_keys[FLEXLINK_SECOC_ROUND_KEY_WORDS], const uint8_t raw[FLEXLINK_SECOC_KEY_BYTES])
{
    uint32_t rcon = 0x01u;
    uint32_t i;
    for (i = 0u; i < 4u; ++i) {
        round_keys[i] = LOAD_COLUMN(raw, i);
    }
    for (i = 4u; i < FLEXLINK_SECOC_ROUND_KEY_WORDS; ++i) {
        uint32_t temp = round_keys[i - 1u];
        if ((i % 4u) == 0u) {
            temp = sub_word(ror32(temp, 8u)) ^ rcon;
            rcon = xtime((uint8_t)rcon);
        }
        round_keys[i] = round_keys[i - 4u] ^ temp;
    }
}

#ifdef FLEXLINK_SECOC_AES_REFERENCE
/* s = in ^ round key rk (four column words), byte by byte. */
static void add_round_key(uint8_t s[16], const uint8_t in[16], const uint32_t rk[4])
{
    uint32_t c;
    for (c = 0u; c < 4u; ++c) {
        s[4u * c] = (uint8_t)(in[4u * c] ^ COLUMN_BYTE(rk[c], 0u));
        s[(4u * c) + 1u] = (uint8_t)(in[(4u * c) + 1u] ^ COLUMN_BYTE(rk[c], 1u));
        s[(4u * c) + 2u] = (uint8_t)(in[(4u * c) + 2u] ^ COLUMN_BYTE(rk[c], 2u));
        s[(4u * c) + 3u] = (uint8_t)(in[(4u * c) + 3u] ^ COLUMN_BYTE(rk[c], 3u));
    }
}

/* The reference AES-128 on state columns w (in place): byte state, one S-box lookup per byte, MixColumns
 * with xtime (FIPS-197 5.1). */
static void encrypt_columns(const flexlink_secoc_key_t *key, uint32_t w[4])
{
    uint8_t in[16];
    uint8_t s[16];
    uint32_t i;
    uint32_t round;
    for (i = 0u; i < 4u; ++i) {
        store_column(&in[4u * i], w[i]);
    }
    add_round_key(s, in, key->round_keys);
    for (round = 1u; round <= 10u; ++round) {
        uint8_t t[16];
        const uint32_t *rk = &key->round_keys[4u * round];
        /* SubBytes and ShiftRows (state column-major: s[4c + r]) */
        for (i = 0u; i < 16u; ++i) {
            uint32_t r = i % 4u;
            uint32_t c = i / 4u;
            t[i] = SBOX[s[(4u * ((c + r) % 4u)) + r]];
        }
        if (round < 10u) { /* MixColumns */
            for (i = 0u; i < 16u; i += 4u) {
                uint8_t a0 = t[i];
                uint8_t a1 = t[i + 1u];
                uint8_t a2 = t[i + 2u];
                uint8_t a3 = t[i + 3u];
                uint8_t all = (uint8_t)(a0 ^ a1 ^ a2 ^ a3);
                t[i] = (uint8_t)(a0 ^ all ^ xtime((uint8_t)(a0 ^ a1)));
                t[i + 1u] = (uint8_t)(a1 ^ all ^ xtime((uint8_t)(a1 ^ a2)));
                t[i + 2u] = (uint8_t)(a2 ^ all ^ xtime((uint8_t)(a2 ^ a3)));
                t[i + 3u] = (uint8_t)(a3 ^ all ^ xtime((uint8_t)(a3 ^ a0)));
            }
        }
        add_round_key(s, t, rk);
    }
    for (i = 0u; i < 4u; ++i) {
        w[i] = LOAD_COLUMN(s, i);
    }
}
#else
#if defined(__ARM_ARCH_7EM__) && defined(__GNUC__) && !defined(FLEXLINK_SECOC_AES_C)
/* AES-128 on ARMv7E-M in assembly: the C T-table path below (the #else branch, which every other build and
 * -DFLEXLINK_SECOC_AES_C run) with its rounds unrolled and scheduled as the core runs them fastest. The state
 * in r4..r7 and r8..r11 by turns (no moves), TE0 in r2, the round keys at r0 (immediate offsets), r1, r3, r12
 * and lr the four lookups of one output column: its four byte extractions, then its round-key word and the
 * four TE0 loads back to back (2 + 1 + 1 + 1 + 1 cycles: consecutive independent loads pipeline), then four
 * EORs, the rotations in their shifted operands: 14 cycles a column, 56 a round, against 69 for GCC's code of
 * the C (docs/pil.md "Budgets on the image"). The last round likewise with S-box bytes. MACs equal Python's
 * (tests/firmware_model/test_cortex_m_secoc.py), and the same as the C path's on the host and the M0+.
 * AAPCS: r0 round keys, r1 state w (in place), r2 TE0, r3 S-box. (Immediates without '#', which unified
 * syntax allows: cppcheck's MISRA addon reads a '#' in a macro as the # operator.) */
#define ASM_ARG __attribute__((unused)) /* read by the assembly only */
__attribute__((naked, noinline)) static void encrypt_columns_dsp(ASM_ARG const uint32_t *rk, ASM_ARG uint32_t *w,
                                                                  ASM_ARG const uint32_t *te0, ASM_ARG const uint8_t *sbox)
{
    __asm__(".macro flexlink_aes_col out, a, b, c, d, off\n\t"
            "uxtb r1, \\a\n\t"
            "ubfx r3, \\b, 8, 8\n\t"
            "ubfx r12, \\c, 16, 8\n\t"
            "lsr lr, \\d, 24\n\t"
            "ldr \\out, [r0, \\off]\n\t"
            "ldr r1, [r2, r1, lsl 2]\n\t"
            "ldr r3, [r2, r3, lsl 2]\n\t"
            "ldr r12, [r2, r12, lsl 2]\n\t"
            "ldr lr, [r2, lr, lsl 2]\n\t"
            "eor \\out, \\out, r1\n\t"
            "eor \\out, \\out, r3, ror 24\n\t"
            "eor \\out, \\out, r12, ror 16\n\t"
            "eor \\out, \\out, lr, ror 8\n\t"
            ".endm\n\t"
            ".macro flexlink_aes_last out, a, b, c, d, off\n\t"
            "uxtb r1, \\a\n\t"
            "ubfx r3, \\b, 8, 8\n\t"
            "ubfx r12, \\c, 16, 8\n\t"
            "lsr lr, \\d, 24\n\t"
            "ldr \\out, [r0, \\off]\n\t"
            "ldrb r1, [r2, r1]\n\t"
            "ldrb r3, [r2, r3]\n\t"
            "ldrb r12, [r2, r12]\n\t"
            "ldrb lr, [r2, lr]\n\t"
            "eor \\out, \\out, r1\n\t"
            "eor \\out, \\out, r3, lsl 8\n\t"
            "eor \\out, \\out, r12, lsl 16\n\t"
            "eor \\out, \\out, lr, lsl 24\n\t"
            ".endm\n\t"
            ".macro flexlink_aes_round a0, a1, a2, a3, b0, b1, b2, b3, off\n\t"
            "flexlink_aes_col \\b0, \\a0, \\a1, \\a2, \\a3, \\off\n\t"
            "flexlink_aes_col \\b1, \\a1, \\a2, \\a3, \\a0, (\\off + 4)\n\t"
            "flexlink_aes_col \\b2, \\a2, \\a3, \\a0, \\a1, (\\off + 8)\n\t"
            "flexlink_aes_col \\b3, \\a3, \\a0, \\a1, \\a2, (\\off + 12)\n\t"
            ".endm\n\t"
            "push {r1, r3, r4, r5, r6, r7, r8, r9, r10, r11, lr}\n\t"
            "ldr r4, [r1]\n\t"
            "ldr r5, [r1, 4]\n\t"
            "ldr r6, [r1, 8]\n\t"
            "ldr r7, [r1, 12]\n\t"
            "ldr r8, [r0]\n\t"
            "ldr r9, [r0, 4]\n\t"
            "ldr r10, [r0, 8]\n\t"
            "ldr r11, [r0, 12]\n\t"
            "eor r4, r4, r8\n\t"
            "eor r5, r5, r9\n\t"
            "eor r6, r6, r10\n\t"
            "eor r7, r7, r11\n\t"
            "flexlink_aes_round r4, r5, r6, r7, r8, r9, r10, r11, 16\n\t"
            "flexlink_aes_round r8, r9, r10, r11, r4, r5, r6, r7, 32\n\t"
            "flexlink_aes_round r4, r5, r6, r7, r8, r9, r10, r11, 48\n\t"
            "flexlink_aes_round r8, r9, r10, r11, r4, r5, r6, r7, 64\n\t"
            "flexlink_aes_round r4, r5, r6, r7, r8, r9, r10, r11, 80\n\t"
            "flexlink_aes_round r8, r9, r10, r11, r4, r5, r6, r7, 96\n\t"
            "flexlink_aes_round r4, r5, r6, r7, r8, r9, r10, r11, 112\n\t"
            "flexlink_aes_round r8, r9, r10, r11, r4, r5, r6, r7, 128\n\t"
            "flexlink_aes_round r4, r5, r6, r7, r8, r9, r10, r11, 144\n\t"
            "ldr r2, [sp, 4]\n\t"
            "flexlink_aes_last r4, r8, r9, r10, r11, 160\n\t"
            "flexlink_aes_last r5, r9, r10, r11, r8, 164\n\t"
            "flexlink_aes_last r6, r10, r11, r8, r9, 168\n\t"
            "flexlink_aes_last r7, r11, r8, r9, r10, 172\n\t"
            "ldr r1, [sp]\n\t"
            "stm r1, {r4, r5, r6, r7}\n\t"
            "pop {r1, r3, r4, r5, r6, r7, r8, r9, r10, r11, pc}");
}
#else
/* One full round's output column c: rows r = 0..3 of input columns c + r (ShiftRows), SubBytes and
 * MixColumns by TE0 lookups, AddRoundKey. */
#define T_ROUND_COLUMN(a, b, c, d, k)                                                                      \
    (TE0[COLUMN_BYTE(a, 0u)] ^ ror32(TE0[COLUMN_BYTE(b, 1u)], 24u) ^ ror32(TE0[COLUMN_BYTE(c, 2u)], 16u) \
     ^ ror32(TE0[COLUMN_BYTE(d, 3u)], 8u) ^ (k))

/* The last round's column: SubBytes and ShiftRows only. */
#define LAST_ROUND_COLUMN(a, b, c, d, k)                                                            \
    (((uint32_t)SBOX[COLUMN_BYTE(a, 0u)] | ((uint32_t)SBOX[COLUMN_BYTE(b, 1u)] << 8)             \
      | ((uint32_t)SBOX[COLUMN_BYTE(c, 2u)] << 16) | ((uint32_t)SBOX[COLUMN_BYTE(d, 3u)] << 24)) \
     ^ (k))
#endif

/* AES-128 on state columns w (in place) with one T-table (the same result as the reference path): the C rounds,
 * or on ARMv7E-M their scheduled assembly (encrypt_columns_dsp). */
static void encrypt_columns(const flexlink_secoc_key_t *key, uint32_t w[4])
{
    /* TE0[x] = the MixColumns column of S[x] in row 0: (2 S[x], S[x], S[x], 3 S[x]), row r at bits 8r. Row r's
     * contribution is TE0 rotated left by 8r bits, so one 1 KB table (const: flash) serves all four (the C rounds'
     * T_ROUND_COLUMN and the ARMv7E-M rounds). Block scope (MISRA C:2012 8.9): only this function reads it. */
    static const uint32_t TE0[256] = {
        0xa56363c6u, 0x847c7cf8u, 0x997777eeu, 0x8d7b7bf6u, 0x0df2f2ffu, 0xbd6b6bd6u, 0xb16f6fdeu, 0x54c5c591u,
        0x50303060u, 0x03010102u, 0xa96767ceu, 0x7d2b2b56u, 0x19fefee7u, 0x62d7d7b5u, 0xe6abab4du, 0x9a7676ecu,
        0x45caca8fu, 0x9d82821fu, 0x40c9c989u, 0x877d7dfau, 0x15fafaefu, 0xeb5959b2u, 0xc947478eu, 0x0bf0f0fbu,
        0xecadad41u, 0x67d4d4b3u, 0xfda2a25fu, 0xeaafaf45u, 0xbf9c9c23u, 0xf7a4a453u, 0x967272e4u, 0x5bc0c09bu,
        0xc2b7b775u, 0x1cfdfde1u, 0xae93933du, 0x6a26264cu, 0x5a36366cu, 0x413f3f7eu, 0x02f7f7f5u, 0x4fcccc83u,
        0x5c343468u, 0xf4a5a551u, 0x34e5e5d1u, 0x08f1f1f9u, 0x937171e2u, 0x73d8d8abu, 0x53313162u, 0x3f15152au,
        0x0c040408u, 0x52c7c795u, 0x65232346u, 0x5ec3c39du, 0x28181830u, 0xa1969637u, 0x0f05050au, 0xb59a9a2fu,
        0x0907070eu, 0x36121224u, 0x9b80801bu, 0x3de2e2dfu, 0x26ebebcdu, 0x6927274eu, 0xcdb2b27fu, 0x9f7575eau,
        0x1b090912u, 0x9e83831du, 0x742c2c58u, 0x2e1a1a34u, 0x2d1b1b36u, 0xb26e6edcu, 0xee5a5ab4u, 0xfba0a05bu,
        0xf65252a4u, 0x4d3b3b76u, 0x61d6d6b7u, 0xceb3b37du, 0x7b292952u, 0x3ee3e3ddu, 0x712f2f5eu, 0x97848413u,
        0xf55353a6u, 0x68d1d1b9u, 0x00000000u, 0x2cededc1u, 0x60202040u, 0x1ffcfce3u, 0xc8b1b179u, 0xed5b5bb6u,
        0xbe6a6ad4u, 0x46cbcb8du, 0xd9bebe67u, 0x4b393972u, 0xde4a4a94u, 0xd44c4c98u, 0xe85858b0u, 0x4acfcf85u,
        0x6bd0d0bbu, 0x2aefefc5u, 0xe5aaaa4fu, 0x16fbfbedu, 0xc5434386u, 0xd74d4d9au, 0x55333366u, 0x94858511u,
        0xcf45458au, 0x10f9f9e9u, 0x06020204u, 0x817f7ffeu, 0xf05050a0u, 0x443c3c78u, 0xba9f9f25u, 0xe3a8a84bu,
        0xf35151a2u, 0xfea3a35du, 0xc0404080u, 0x8a8f8f05u, 0xad92923fu, 0xbc9d9d21u, 0x48383870u, 0x04f5f5f1u,
        0xdfbcbc63u, 0xc1b6b677u, 0x75dadaafu, 0x63212142u, 0x30101020u, 0x1affffe5u, 0x0ef3f3fdu, 0x6dd2d2bfu,
        0x4ccdcd81u, 0x140c0c18u, 0x35131326u, 0x2fececc3u, 0xe15f5fbeu, 0xa2979735u, 0xcc444488u, 0x3917172eu,
        0x57c4c493u, 0xf2a7a755u, 0x827e7efcu, 0x473d3d7au, 0xac6464c8u, 0xe75d5dbau, 0x2b191932u, 0x957373e6u,
        0xa06060c0u, 0x98818119u, 0xd14f4f9eu, 0x7fdcdca3u, 0x66222244u, 0x7e2a2a54u, 0xab90903bu, 0x8388880bu,
        0xca46468cu, 0x29eeeec7u, 0xd3b8b86bu, 0x3c141428u, 0x79dedea7u, 0xe25e5ebcu, 0x1d0b0b16u, 0x76dbdbadu,
        0x3be0e0dbu, 0x56323264u, 0x4e3a3a74u, 0x1e0a0a14u, 0xdb494992u, 0x0a06060cu, 0x6c242448u, 0xe45c5cb8u,
        0x5dc2c29fu, 0x6ed3d3bdu, 0xefacac43u, 0xa66262c4u, 0xa8919139u, 0xa4959531u, 0x37e4e4d3u, 0x8b7979f2u,
        0x32e7e7d5u, 0x43c8c88bu, 0x5937376eu, 0xb76d6ddau, 0x8c8d8d01u, 0x64d5d5b1u, 0xd24e4e9cu, 0xe0a9a949u,
        0xb46c6cd8u, 0xfa5656acu, 0x07f4f4f3u, 0x25eaeacfu, 0xaf6565cau, 0x8e7a7af4u, 0xe9aeae47u, 0x18080810u,
        0xd5baba6fu, 0x887878f0u, 0x6f25254au, 0x722e2e5cu, 0x241c1c38u, 0xf1a6a657u, 0xc7b4b473u, 0x51c6c697u,
        0x23e8e8cbu, 0x7cdddda1u, 0x9c7474e8u, 0x211f1f3eu, 0xdd4b4b96u, 0xdcbdbd61u, 0x868b8b0du, 0x858a8a0fu,
        0x907070e0u, 0x423e3e7cu, 0xc4b5b571u, 0xaa6666ccu, 0xd8484890u, 0x05030306u, 0x01f6f6f7u, 0x120e0e1cu,
        0xa36161c2u, 0x5f35356au, 0xf95757aeu, 0xd0b9b969u, 0x91868617u, 0x58c1c199u, 0x271d1d3au, 0xb99e9e27u,
        0x38e1e1d9u, 0x13f8f8ebu, 0xb398982bu, 0x33111122u, 0xbb6969d2u, 0x70d9d9a9u, 0x898e8e07u, 0xa7949433u,
        0xb69b9b2du, 0x221e1e3cu, 0x92878715u, 0x20e9e9c9u, 0x49cece87u, 0xff5555aau, 0x78282850u, 0x7adfdfa5u,
        0x8f8c8c03u, 0xf8a1a159u, 0x80898909u, 0x170d0d1au, 0xdabfbf65u, 0x31e6e6d7u, 0xc6424284u, 0xb86868d0u,
        0xc3414182u, 0xb0999929u, 0x772d2d5au, 0x110f0f1eu, 0xcbb0b07bu, 0xfc5454a8u, 0xd6bbbb6du, 0x3a16162cu};
#if defined(__ARM_ARCH_7EM__) && defined(__GNUC__) && !defined(FLEXLINK_SECOC_AES_C)
    encrypt_columns_dsp(key->round_keys, w, TE0, SBOX);
#else
    const uint32_t *rk = key->round_keys;
    uint32_t t0 = w[0] ^ rk[0];
    uint32_t t1 = w[1] ^ rk[1];
    uint32_t t2 = w[2] ^ rk[2];
    uint32_t t3 = w[3] ^ rk[3];
    uint32_t round;
    for (round = 1u; round < 10u; ++round) {
        uint32_t u0;
        uint32_t u1;
        uint32_t u2;
        uint32_t u3;
        rk = &rk[4];
        u0 = T_ROUND_COLUMN(t0, t1, t2, t3, rk[0]);
        u1 = T_ROUND_COLUMN(t1, t2, t3, t0, rk[1]);
        u2 = T_ROUND_COLUMN(t2, t3, t0, t1, rk[2]);
        u3 = T_ROUND_COLUMN(t3, t0, t1, t2, rk[3]);
        t0 = u0;
        t1 = u1;
        t2 = u2;
        t3 = u3;
    }
    rk = &rk[4];
    w[0] = LAST_ROUND_COLUMN(t0, t1, t2, t3, rk[0]);
    w[1] = LAST_ROUND_COLUMN(t1, t2, t3, t0, rk[1]);
    w[2] = LAST_ROUND_COLUMN(t2, t3, t0, t1, rk[2]);
    w[3] = LAST_ROUND_COLUMN(t3, t0, t1, t2, rk[3]);
#endif
}
#endif

void flexlink_aes128_encrypt(const flexlink_secoc_key_t *key, const uint8_t in[FLEXLINK_SECOC_BLOCK_BYTES],
                             uint8_t out[FLEXLINK_SECOC_BLOCK_BYTES])
{
    uint32_t w[4];
    uint32_t c;
    for (c = 0u; c < 4u; ++c) {
        w[c] = LOAD_COLUMN(in, c);
    }
    encrypt_columns(key, w);
    for (c = 0u; c < 4u; ++c) {
        store_column(&out[4u * c], w[c]);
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
    uint8_t k1[16];
    uint8_t k2[16];
    uint32_t c;
    expand_key(key->round_keys, raw);
    flexlink_aes128_encrypt(key, zero, l);
    double_block(l, k1);
    double_block(k1, k2);
    for (c = 0u; c < 4u; ++c) {
        key->k1[c] = LOAD_COLUMN(k1, c);
        key->k2[c] = LOAD_COLUMN(k2, c);
    }
}

/* The CMAC chain (RFC 4493 2.4 steps 5-6) on state columns x: the blocks before the last (16 bytes each at m),
 * then the last block (already padded when incomplete) ^ subkey (k1 when complete, else k2). */
static void cmac_chain(const flexlink_secoc_key_t *key, const uint8_t *m, uint32_t before, const uint8_t last[16],
                       const uint32_t subkey[4], uint32_t x[4])
{
    uint32_t b;
    x[0] = 0u;
    x[1] = 0u;
    x[2] = 0u;
    x[3] = 0u;
    for (b = 0u; b < before; ++b) {
        const uint8_t *block = &m[16u * b];
        x[0] ^= LOAD_COLUMN(block, 0u);
        x[1] ^= LOAD_COLUMN(block, 1u);
        x[2] ^= LOAD_COLUMN(block, 2u);
        x[3] ^= LOAD_COLUMN(block, 3u);
        encrypt_columns(key, x);
    }
    x[0] ^= LOAD_COLUMN(last, 0u) ^ subkey[0];
    x[1] ^= LOAD_COLUMN(last, 1u) ^ subkey[1];
    x[2] ^= LOAD_COLUMN(last, 2u) ^ subkey[2];
    x[3] ^= LOAD_COLUMN(last, 3u) ^ subkey[3];
    encrypt_columns(key, x);
}

void flexlink_aes_cmac(const flexlink_secoc_key_t *key, const uint8_t *msg, uint32_t len,
                       uint8_t tag[FLEXLINK_SECOC_BLOCK_BYTES])
{
    uint32_t x[4]; /* the chaining value X, as state columns */
    uint8_t last[16];
    uint32_t blocks = (len + 15u) / 16u;
    uint32_t i;
    uint32_t rest;
    int complete = 0;
    if (blocks == 0u) {
        blocks = 1u;
    } else if ((len % 16u) == 0u) {
        complete = 1;
    } else {
        /* a partial last block: complete stays 0 */
    }
    rest = len - (16u * (blocks - 1u)); /* bytes in the last block: 16 when complete, else 0..15 */
    for (i = 0u; i < rest; ++i) {
        last[i] = msg[(16u * (blocks - 1u)) + i];
    }
    if (!complete) { /* padding 10..0 */
        last[rest] = 0x80u;
        for (i = rest + 1u; i < 16u; ++i) {
            last[i] = 0x00u;
        }
    }
    cmac_chain(key, msg, blocks - 1u, last, complete ? key->k1 : key->k2, x);
    store_column(&tag[0], x[0]);
    store_column(&tag[4], x[1]);
    store_column(&tag[8], x[2]);
    store_column(&tag[12], x[3]);
}

/* The longest authenticated data (data id, the frames, FV) and its padding byte fit flexlink_secoc_mac's two blocks. */
typedef char FLEXLINK_SECOC_MAC_FITS[((2u + (8u * FLEXLINK_SECOC_MAX_FRAMES) + 8u) < (2u * FLEXLINK_SECOC_BLOCK_BYTES)) ? 1 : -1];

uint32_t flexlink_secoc_mac(const flexlink_secoc_key_t *key, uint16_t data_id, const uint8_t *frames,
                            uint32_t n_frames, uint64_t fv)
{
    /* The authenticated data laid out already CMAC-padded (0x80 then zeros up to the block: at most 26 bytes in
     * two blocks), so the chain reads it in place: no copy of the last block, no padding loop (flexlink_aes_cmac's
     * general path); the same MAC (tests/firmware_model/test_c_secoc.py, the emulator against Python). */
    uint8_t data[2u * FLEXLINK_SECOC_BLOCK_BYTES] = {0};
    uint32_t x[4];
    uint32_t len;
    uint32_t blocks;
    uint32_t i;
    uint32_t x0;
    const uint32_t fv_high = (uint32_t)(fv >> 32);
    const uint32_t fv_low = (uint32_t)fv;
    if ((n_frames < 1u) || (n_frames > FLEXLINK_SECOC_MAX_FRAMES)) {
        return 0u;
    }
    data[0] = (uint8_t)(data_id & 0xFFu);
    data[1] = (uint8_t)(data_id >> 8);
    len = 2u;
    for (i = 0u; i < n_frames; ++i) { /* one 8-byte frame per pass */
        const uint8_t *src = &frames[8u * i];
        uint8_t *dst = &data[len];
        dst[0] = src[0];
        dst[1] = src[1];
        dst[2] = src[2];
        dst[3] = src[3];
        dst[4] = src[4];
        dst[5] = src[5];
        dst[6] = src[6];
        dst[7] = src[7];
        len += 8u;
    }
    for (i = 0u; i < 4u; ++i) { /* big-endian, on 32-bit halves (no 64-bit shifts) */
        data[len + i] = (uint8_t)(fv_high >> (24u - (8u * i)));
        data[(len + 4u) + i] = (uint8_t)(fv_low >> (24u - (8u * i)));
    }
    len += 8u; /* 18 or 26: never a whole number of blocks */
    data[len] = 0x80u;
    blocks = (len + 15u) / 16u;
    cmac_chain(key, data, blocks - 1u, &data[16u * (blocks - 1u)], key->k2, x);
    x0 = x[0]; /* the tag's first four bytes, big-endian: column 0's bytes 0..3 */
    return ((x0 & 0xFFu) << 24) | ((x0 & 0xFF00u) << 8) | ((x0 >> 8) & 0xFF00u) | (x0 >> 24);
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
    if ((n_frames < 1u) || (n_frames > FLEXLINK_SECOC_MAX_FRAMES)
        || (flexlink_secoc_mac(key, data_id, frames, n_frames, fv) != mac)) {
        return 0;
    }
    freshness->have_last = 1u;
    freshness->last_fv = fv;
    return 1;
}

uint64_t flexlink_secoc_trip_fv(uint32_t trip, uint32_t count)
{
    return ((uint64_t)trip << FLEXLINK_SECOC_TRIP_SHIFT) | (uint64_t)count;
}

void flexlink_secoc_freshness_start(flexlink_secoc_freshness_t *freshness, uint32_t trip)
{
    /* trip 0: nothing authenticated (any FV >= 0); else "the last" is the FV just below the trip's first. */
    freshness->have_last = (uint8_t)((trip == 0u) ? 0u : 1u);
    freshness->last_fv = (trip == 0u) ? 0u : (flexlink_secoc_trip_fv(trip, 0u) - 1u);
}

int flexlink_secoc_verify_in_trip(const flexlink_secoc_key_t *key, flexlink_secoc_freshness_t *freshness,
                                  uint32_t trip, uint16_t data_id, const uint8_t *frames, uint32_t n_frames,
                                  uint16_t lsb, uint32_t mac)
{
    const uint64_t fv = flexlink_secoc_reconstruct(freshness, lsb);
    int ok = 0;
    if ((uint32_t)(fv >> FLEXLINK_SECOC_TRIP_SHIFT) == trip) {
        ok = flexlink_secoc_verify(key, freshness, data_id, frames, n_frames, lsb, mac);
    }
    return ok;
}

uint32_t flexlink_secoc_sync_mac(const flexlink_secoc_key_t *key, uint16_t data_id, const uint8_t heartbeat[8],
                                 uint32_t trip)
{
    return flexlink_secoc_mac(key, data_id, heartbeat, 1u, flexlink_secoc_trip_fv(trip, 0u));
}
