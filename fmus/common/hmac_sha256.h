/* hmac_sha256.h: SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), for the secured CAN frames of
 * the bench (AUTOSAR SecOC's manner: testbench/can/secoc.py, whose Python twin uses hashlib and
 * hmac).  Header only, every function static: included by the C accelerator
 * (testbench/_speedups/can.c) and by the ECU variant of a controller FMU (fmus/common/ecu.c), so
 * that both compute the MAC with the same code and neither needs a crypto library.
 *
 * HMAC's two keyed states (the key XOR ipad and XOR opad, one block each) are computed once per
 * key (tb_hmac_init); a MAC over a short message then costs two or three compressions.  (static
 * inline: a file that includes it and uses none of it, as the glue of an ECU variant does, is
 * warned of nothing.) */
#ifndef TESTBENCH_HMAC_SHA256_H
#define TESTBENCH_HMAC_SHA256_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    uint32_t h[8];
    uint64_t length;       /* bytes hashed so far */
    unsigned char block[64];
    size_t used;           /* bytes in block */
} TbSha256;

typedef struct {
    TbSha256 inner, outer; /* the states after the key XOR ipad and the key XOR opad */
} TbHmacKey;

static const uint32_t TB_SHA256_K[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};

#define TB_ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static inline void tb_sha256_compress(uint32_t h[8], const unsigned char *p) {
    uint32_t w[64], a, b, c, d, e, f, g, k;
    int i;
    for (i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 | (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (i = 16; i < 64; i++) {
        uint32_t s0 = TB_ROTR(w[i - 15], 7) ^ TB_ROTR(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = TB_ROTR(w[i - 2], 17) ^ TB_ROTR(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    a = h[0]; b = h[1]; c = h[2]; d = h[3]; e = h[4]; f = h[5]; g = h[6]; k = h[7];
    for (i = 0; i < 64; i++) {
        uint32_t t1 = k + (TB_ROTR(e, 6) ^ TB_ROTR(e, 11) ^ TB_ROTR(e, 25)) + ((e & f) ^ (~e & g)) + TB_SHA256_K[i] + w[i];
        uint32_t t2 = (TB_ROTR(a, 2) ^ TB_ROTR(a, 13) ^ TB_ROTR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        k = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += k;
}

static inline void tb_sha256_init(TbSha256 *s) {
    static const uint32_t h0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                   0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    memcpy(s->h, h0, sizeof h0);
    s->length = 0;
    s->used = 0;
}

static inline void tb_sha256_update(TbSha256 *s, const unsigned char *d, size_t n) {
    s->length += n;
    if (s->used) {
        size_t take = 64 - s->used < n ? 64 - s->used : n;
        memcpy(s->block + s->used, d, take);
        s->used += take; d += take; n -= take;
        if (s->used < 64) return;
        tb_sha256_compress(s->h, s->block);
        s->used = 0;
    }
    for (; n >= 64; d += 64, n -= 64) tb_sha256_compress(s->h, d);
    memcpy(s->block, d, n);
    s->used = n;
}

static inline void tb_sha256_final(TbSha256 *s, unsigned char out[32]) {
    uint64_t bits = s->length * 8;
    int i;
    s->block[s->used++] = 0x80;
    if (s->used > 56) {
        memset(s->block + s->used, 0, 64 - s->used);
        tb_sha256_compress(s->h, s->block);
        s->used = 0;
    }
    memset(s->block + s->used, 0, 56 - s->used);
    for (i = 0; i < 8; i++) s->block[56 + i] = (unsigned char)(bits >> (56 - 8 * i));
    tb_sha256_compress(s->h, s->block);
    for (i = 0; i < 8; i++) {
        out[4 * i] = (unsigned char)(s->h[i] >> 24);
        out[4 * i + 1] = (unsigned char)(s->h[i] >> 16);
        out[4 * i + 2] = (unsigned char)(s->h[i] >> 8);
        out[4 * i + 3] = (unsigned char)s->h[i];
    }
}

/* the keyed states of HMAC-SHA256 with key (a key longer than a block is hashed first, RFC 2104) */
static inline void tb_hmac_init(TbHmacKey *k, const unsigned char *key, size_t n) {
    unsigned char block[64], pad[64];
    int i;
    memset(block, 0, sizeof block);
    if (n > 64) {
        TbSha256 s;
        tb_sha256_init(&s);
        tb_sha256_update(&s, key, n);
        tb_sha256_final(&s, block);
    } else if (n) {
        memcpy(block, key, n);
    }
    for (i = 0; i < 64; i++) pad[i] = block[i] ^ 0x36;
    tb_sha256_init(&k->inner);
    tb_sha256_update(&k->inner, pad, 64);
    for (i = 0; i < 64; i++) pad[i] = block[i] ^ 0x5c;
    tb_sha256_init(&k->outer);
    tb_sha256_update(&k->outer, pad, 64);
}

/* HMAC-SHA256 of the concatenation of the n parts (a, b, c: NULL or n bytes each) */
static inline void tb_hmac3(const TbHmacKey *k, const unsigned char *a, size_t na, const unsigned char *b, size_t nb,
                     const unsigned char *c, size_t nc, unsigned char out[32]) {
    TbSha256 s = k->inner;
    unsigned char inner[32];
    if (na) tb_sha256_update(&s, a, na);
    if (nb) tb_sha256_update(&s, b, nb);
    if (nc) tb_sha256_update(&s, c, nc);
    tb_sha256_final(&s, inner);
    s = k->outer;
    tb_sha256_update(&s, inner, 32);
    tb_sha256_final(&s, out);
}

#undef TB_ROTR
#endif
