/* sha256: SHA-256 (FIPS 180-4) for the checksum files beside the dumps.
 *
 * Called from Fortran (module checksum, fortran/checksum.f90) through ISO_C_BINDING.
 * The state is an opaque block of SC_SHA256_STATE_BYTES bytes that the caller owns
 * (sc_sha256_state_bytes returns the size), so Fortran needs no struct layout:
 *   sc_sha256_init(state); sc_sha256_update(state, data, n) ...; sc_sha256_final(state, hex)
 * writes the digest as 64 lower-case hexadecimal characters (no terminator), the form
 * of `sha256sum`. Portable C (unsigned 32-bit arithmetic, big-endian words), and on x86-64
 * CPUs with the SHA extensions (Intel since Goldmont/Ice Lake, AMD since Zen) the same
 * compression function with the SHA-NI instructions, chosen once at run time (CPUID): the
 * portable one hashes about 180-250 MB/s, so a 15 MB dump of 97.7k particles spent 60-90 ms
 * in it, more than in writing the file. Both give the digest of FIPS 180-4, bit for bit.
 */
#include <stdint.h>
#include <string.h>
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define SC_SHA_NI 1
#include <cpuid.h>
#include <immintrin.h>
#endif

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

#ifdef SC_SHA_NI
/* Four rounds t..t+3 with the message words w (W[t..t+3] + K[t..t+3] added here): SHA256RNDS2
 * does two rounds on the state split as (A, B, E, F) and (C, D, G, H), taking the two low words
 * of its third operand, and returns the new (A, B, E, F); the old one is the new (C, D, G, H). */
#define SC_ROUNDS4(abef, cdgh, w, t)                                                    \
  do {                                                                                  \
    __m128i wk_ = _mm_add_epi32((w), _mm_loadu_si128((const __m128i *)&k256[(t)]));     \
    (cdgh) = _mm_sha256rnds2_epu32((cdgh), (abef), wk_);                                \
    (abef) = _mm_sha256rnds2_epu32((abef), (cdgh), _mm_shuffle_epi32(wk_, 0x0E));       \
  } while (0)

/* W[t..t+3] from the four groups before it (w0 = W[t-16..t-13], ..., w3 = W[t-4..t-1]):
 * SHA256MSG1 adds sigma0 of the next words to w0, the aligned W[t-7..t-4] is added, and
 * SHA256MSG2 adds sigma1 of W[t-2], W[t-1] and of the new words as they come. */
#define SC_SCHEDULE(w0, w1, w2, w3)                                                     \
  _mm_sha256msg2_epu32(_mm_add_epi32(_mm_sha256msg1_epu32((w0), (w1)),                  \
                                     _mm_alignr_epi8((w3), (w2), 4)), (w3))

/* nblocks consecutive 64-byte blocks: the state goes into the instructions' layout once and
 * back once, not per block. */
__attribute__((target("sha,sse4.1,ssse3")))
static void compress_ni(uint32_t h[8], const unsigned char *p, int64_t nblocks) {
  /* big-endian words: reverse the bytes of each 32-bit lane */
  const __m128i swap = _mm_set_epi64x(0x0c0d0e0f08090a0bLL, 0x0405060700010203LL);
  __m128i w[16], abef, cdgh, abef0, cdgh0, tmp;
  int g;
  /* h = (A, B, C, D), (E, F, G, H) into the instructions' (A, B, E, F), (C, D, G, H), each with
   * its first word in the highest lane */
  tmp = _mm_shuffle_epi32(_mm_loadu_si128((const __m128i *)&h[0]), 0xB1);   /* B A D C */
  cdgh = _mm_shuffle_epi32(_mm_loadu_si128((const __m128i *)&h[4]), 0x1B);  /* H G F E */
  abef = _mm_alignr_epi8(tmp, cdgh, 8);                                     /* F E B A */
  cdgh = _mm_blend_epi16(cdgh, tmp, 0xF0);                                  /* H G D C */
  for (; nblocks > 0; nblocks--, p += 64) {
    abef0 = abef;
    cdgh0 = cdgh;
    for (g = 0; g < 4; g++) {
      w[g] = _mm_shuffle_epi8(_mm_loadu_si128((const __m128i *)(p + 16 * g)), swap);
      SC_ROUNDS4(abef, cdgh, w[g], 4 * g);
    }
    for (g = 4; g < 16; g++) {
      w[g] = SC_SCHEDULE(w[g - 4], w[g - 3], w[g - 2], w[g - 1]);
      SC_ROUNDS4(abef, cdgh, w[g], 4 * g);
    }
    abef = _mm_add_epi32(abef, abef0);
    cdgh = _mm_add_epi32(cdgh, cdgh0);
  }
  /* back to (A, B, C, D), (E, F, G, H), first word in the lowest lane */
  tmp = _mm_shuffle_epi32(abef, 0x1B);
  cdgh = _mm_shuffle_epi32(cdgh, 0xB1);
  _mm_storeu_si128((__m128i *)&h[0], _mm_blend_epi16(tmp, cdgh, 0xF0));
  _mm_storeu_si128((__m128i *)&h[4], _mm_alignr_epi8(cdgh, tmp, 8));
}

/* 1 where the CPU has the SHA extensions (CPUID leaf 7: EBX bit 29) and SSE4.1 (leaf 1: ECX
 * bit 19), 0 where not. */
static int cpu_has_sha_ni(void) {
  unsigned int a, b, c, d;
  return __get_cpuid(1, &a, &b, &c, &d) && (c & (1u << 19)) &&
         __get_cpuid_count(7, 0, &a, &b, &c, &d) && (b & (1u << 29));
}
#endif

/* -1: not chosen yet; 1: the SHA-NI compression; 0: the portable one */
static int use_ni = -1;

/* The compression of nblocks consecutive 64-byte blocks, by the SHA-NI instructions where the
 * CPU has them. */
static void compress_blocks(uint32_t h[8], const unsigned char *p, int64_t nblocks) {
#ifdef SC_SHA_NI
  if (use_ni < 0) use_ni = cpu_has_sha_ni();
  if (use_ni) {
    compress_ni(h, p, nblocks);
    return;
  }
#endif
  for (; nblocks > 0; nblocks--, p += 64) compress(h, p);
}

/* For the tests (tests/test_checksum.py): portable != 0 takes the portable compression, 0 the
 * SHA-NI one where the CPU has it; returns 1 when the SHA-NI one is now in use. */
int sc_sha256_select(int portable) {
  use_ni = 0;
#ifdef SC_SHA_NI
  if (!portable) use_ni = cpu_has_sha_ni();
#endif
  return use_ni;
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
    compress_blocks(s->h, s->buf, 1);
    s->nbuf = 0;
  }
  if (n >= 64) {
    compress_blocks(s->h, p, n / 64);
    p += 64 * (n / 64);
    n %= 64;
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
