/* sha256: SHA-256 (FIPS 180-4) for the checksum files beside the dumps.
 *
 * Called from Fortran (module checksum, fortran/checksum.f90) through ISO_C_BINDING.
 * The state is an opaque block of SC_SHA256_STATE_BYTES bytes that the caller owns
 * (sc_sha256_state_bytes returns the size), so Fortran needs no struct layout:
 *   sc_sha256_init(state); sc_sha256_update(state, data, n) ...; sc_sha256_final(state, hex)
 * writes the digest as 64 lower-case hexadecimal characters (no terminator), the form
 * of `sha256sum`. Plain portable C: unsigned 32-bit arithmetic, big-endian words.
 */
#include <stdint.h>
#include <string.h>

typedef struct {
  uint32_t h[8];
  uint64_t nbytes;       /* bytes hashed so far */
  unsigned char buf[64]; /* a partial block */
  uint32_t nbuf;         /* bytes in buf */
} sc_sha256_ctx;

static const uint32_t k256[64] = {
  0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u,
  0xab1c5ed5u, 0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu,
  0x9bdc06a7u, 0xc19bf174u, 0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu,
  0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau, 0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u,
  0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u, 0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu,
  0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u, 0xa2bfe8a1u, 0xa81a664bu,
  0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u, 0x19a4c116u,
  0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
  0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u,
  0xc67178f2u};

#define ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void compress(uint32_t h[8], const unsigned char *p) {
  uint32_t w[64], a, b, c, d, e, f, g, hh, t1, t2;
  int i;
  for (i = 0; i < 16; i++)
    w[i] = ((uint32_t)p[4 * i] << 24) | ((uint32_t)p[4 * i + 1] << 16) |
           ((uint32_t)p[4 * i + 2] << 8) | (uint32_t)p[4 * i + 3];
  for (i = 16; i < 64; i++) {
    uint32_t s0 = ROTR(w[i - 15], 7) ^ ROTR(w[i - 15], 18) ^ (w[i - 15] >> 3);
    uint32_t s1 = ROTR(w[i - 2], 17) ^ ROTR(w[i - 2], 19) ^ (w[i - 2] >> 10);
    w[i] = w[i - 16] + s0 + w[i - 7] + s1;
  }
  a = h[0]; b = h[1]; c = h[2]; d = h[3]; e = h[4]; f = h[5]; g = h[6]; hh = h[7];
  for (i = 0; i < 64; i++) {
    t1 = hh + (ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25)) + ((e & f) ^ (~e & g)) + k256[i] + w[i];
    t2 = (ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
    hh = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
  }
  h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
}

int sc_sha256_state_bytes(void) { return (int)sizeof(sc_sha256_ctx); }

void sc_sha256_init(void *state) {
  static const uint32_t h0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                 0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
  sc_sha256_ctx *s = (sc_sha256_ctx *)state;
  memcpy(s->h, h0, sizeof h0);
  s->nbytes = 0;
  s->nbuf = 0;
}

void sc_sha256_update(void *state, const void *data, int64_t n) {
  sc_sha256_ctx *s = (sc_sha256_ctx *)state;
  const unsigned char *p = (const unsigned char *)data;
  if (n <= 0) return;
  s->nbytes += (uint64_t)n;
  if (s->nbuf > 0) {
    uint32_t take = 64 - s->nbuf;
    if ((int64_t)take > n) take = (uint32_t)n;
    memcpy(s->buf + s->nbuf, p, take);
    s->nbuf += take;
    p += take;
    n -= take;
    if (s->nbuf < 64) return;
    compress(s->h, s->buf);
    s->nbuf = 0;
  }
  while (n >= 64) {
    compress(s->h, p);
    p += 64;
    n -= 64;
  }
  if (n > 0) {
    memcpy(s->buf, p, (size_t)n);
    s->nbuf = (uint32_t)n;
  }
}

void sc_sha256_final(void *state, char *hex) {
  static const char digits[] = "0123456789abcdef";
  sc_sha256_ctx *s = (sc_sha256_ctx *)state;
  uint64_t bits = s->nbytes * 8;
  unsigned char pad[72];
  int i, npad;
  memset(pad, 0, sizeof pad);
  pad[0] = 0x80;
  npad = (s->nbuf < 56) ? (int)(56 - s->nbuf) : (int)(120 - s->nbuf);
  for (i = 0; i < 8; i++) pad[npad + i] = (unsigned char)(bits >> (56 - 8 * i));
  {
    uint64_t keep = s->nbytes;
    sc_sha256_update(s, pad, npad + 8);
    s->nbytes = keep;
  }
  for (i = 0; i < 32; i++) {
    unsigned char byte = (unsigned char)(s->h[i / 4] >> (24 - 8 * (i % 4)));
    hex[2 * i] = digits[byte >> 4];
    hex[2 * i + 1] = digits[byte & 15];
  }
}
