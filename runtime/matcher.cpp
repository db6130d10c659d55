#include "runtime/matcher.h"

#include <algorithm>
#include <climits>
#include <cstring>
#include <stdexcept>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define MAVLOC_MATCHER_X86_SIMD 1
#else
#define MAVLOC_MATCHER_X86_SIMD 0
#endif
// NEON (Advanced SIMD) is part of every AArch64 CPU, so its kernel is
// picked by the build.
#if defined(__aarch64__) && defined(__ARM_NEON)
#include <arm_neon.h>
#define MAVLOC_MATCHER_NEON 1
#else
#define MAVLOC_MATCHER_NEON 0
#endif
#define MAVLOC_MATCHER_SIMD (MAVLOC_MATCHER_X86_SIMD || MAVLOC_MATCHER_NEON)

namespace mavloc {

namespace {

inline uint64_t Load64(const uint8_t* p) {
  uint64_t v;
  std::memcpy(&v, p, sizeof v);  // compiles to one load; no alignment assumption
  return v;
}

template <int kWords>
inline int Hamming(const uint8_t* a, const uint8_t* b, int words) {
  int d = 0;
  const int n = kWords > 0 ? kWords : words;
  for (int w = 0; w < n; ++w) d += __builtin_popcountll(Load64(a + 8 * w) ^ Load64(b + 8 * w));
  return d;
}

struct ScanArgs {
  const uint8_t* query;
  int query_begin, query_end, query_stride;
  const uint8_t* db;
  int db_begin, db_end, db_stride, words;
  int prefilter_bits;  // 0: off
  int32_t* top;  // (distance, index) pairs, 4 per query
};

// Scans queries [query_begin, query_end) against database rows [db_begin,
// db_end) and updates the four nearest per query (kept in `top` between
// blocks: the caller walks the database in blocks that stay in L1 cache). The inner loop is popcount bound; the
// mutual check is a separate reverse scan, done only for the few queries that
// pass the ratio test.
// Inserts (d, j) into one query's ascending four (distance, index) pairs.
inline void InsertTop(int32_t* top, int32_t d, int32_t j) {
  int p = 3;
  while (p > 0 && top[2 * (p - 1)] > d) {
    top[2 * p] = top[2 * (p - 1)];
    top[2 * p + 1] = top[2 * (p - 1) + 1];
    --p;
  }
  top[2 * p] = d;
  top[2 * p + 1] = j;
}

template <int kWords>
__attribute__((always_inline)) inline void ScanKernel(const ScanArgs& s) {
  // Prefilter on the first 64 bits: a random pair differs in ~32 of them, a
  // true match in ~d/4; only a few % of the pairs get the full distance.
  const int prefilter = s.prefilter_bits > 0 ? s.prefilter_bits : 64;
  constexpr int kGroup = 4;  // queries sharing each database row load
  int q = s.query_begin;
  for (; q + kGroup <= s.query_end; q += kGroup) {
    const uint8_t* qd[kGroup];
    uint64_t w0[kGroup];
    int32_t* top[kGroup];
    int32_t worst[kGroup];
    for (int u = 0; u < kGroup; ++u) {
      qd[u] = s.query + static_cast<size_t>(q + u) * s.query_stride;
      w0[u] = Load64(qd[u]);
      top[u] = s.top + static_cast<size_t>(q + u) * 8;
      worst[u] = top[u][6];
    }
    const uint8_t* row = s.db + static_cast<size_t>(s.db_begin) * s.db_stride;
    for (int j = s.db_begin; j < s.db_end; ++j, row += s.db_stride) {
      const uint64_t r0 = Load64(row);
      for (int u = 0; u < kGroup; ++u) {
        if (__builtin_popcountll(w0[u] ^ r0) > prefilter) continue;
        const int32_t d = Hamming<kWords>(qd[u], row, s.words);
        if (d < worst[u]) {
          InsertTop(top[u], d, j);
          worst[u] = top[u][6];
        }
      }
    }
  }
  for (; q < s.query_end; ++q) {
    const uint8_t* qd = s.query + static_cast<size_t>(q) * s.query_stride;
    int32_t* top = s.top + static_cast<size_t>(q) * 8;
    const uint64_t w0 = Load64(qd);
    const uint8_t* row = s.db + static_cast<size_t>(s.db_begin) * s.db_stride;
    for (int j = s.db_begin; j < s.db_end; ++j, row += s.db_stride) {
      if (__builtin_popcountll(w0 ^ Load64(row)) > prefilter) continue;
      const int32_t d = Hamming<kWords>(qd, row, s.words);
      if (d < top[6]) InsertTop(top, d, j);
    }
  }
}

// True if no query other than q is nearer to `row` than d_best (ties go to
// the lower query index, as a forward scan would resolve them).
__attribute__((always_inline)) inline bool MutualKernel(const uint8_t* query, int query_count, int query_stride,
                                                       const uint8_t* row, int words, int q, int d_best) {
  for (int q2 = 0; q2 < query_count; ++q2) {
    const int d2 = Hamming<0>(query + static_cast<size_t>(q2) * static_cast<size_t>(query_stride), row, words);
    if (d2 < d_best || (d2 == d_best && q2 < q)) return false;
  }
  return true;
}
bool MutualGeneric(const uint8_t* query, int query_count, int query_stride, const uint8_t* row, int words, int q,
                   int d_best) {
  return MutualKernel(query, query_count, query_stride, row, words, q, d_best);
}

void ScanGeneric(const ScanArgs& s) {
  if (s.words == 4) ScanKernel<4>(s);
  else if (s.words == 8) ScanKernel<8>(s);
  else ScanKernel<0>(s);
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// The same kernel compiled for CPUs with the POPCNT instruction (all x86-64
// since ~2008; baseline x86-64 lacks it, so the default build would call a
// software popcount). Chosen at run time.
__attribute__((target("popcnt"))) void ScanPopcnt(const ScanArgs& s) {
  if (s.words == 4) ScanKernel<4>(s);
  else if (s.words == 8) ScanKernel<8>(s);
  else ScanKernel<0>(s);
}
__attribute__((target("popcnt"))) bool MutualPopcnt(const uint8_t* query, int query_count, int query_stride,
                                                     const uint8_t* row, int words, int q, int d_best) {
  return MutualKernel(query, query_count, query_stride, row, words, q, d_best);
}
bool CpuHasPopcnt() { return __builtin_cpu_supports("popcnt"); }
#else
bool MutualPopcnt(const uint8_t* query, int query_count, int query_stride, const uint8_t* row, int words, int q,
                  int d_best) {
  return MutualGeneric(query, query_count, query_stride, row, words, q, d_best);
}
void ScanPopcnt(const ScanArgs& s) { ScanGeneric(s); }
bool CpuHasPopcnt() { return true; }  // e.g. AArch64: the builtin is one instruction (cnt)
#endif

#if MAVLOC_MATCHER_SIMD
// The arguments of the SIMD kernels (AVX-512, AVX2, NEON), which all see the
// queries transposed: eight of them per group, one 64-bit lane each.
struct SimdScanArgs {
  const uint64_t* lanes;  // transposed queries: [group][word][8 lanes]
  int groups, query_count;
  const uint8_t* db;
  int db_begin, db_end, db_stride, words;
  int prefilter_bits;  // 0: off
  int32_t* top;
};

// Scalar parts the SIMD kernels share (plain code: callable from any target).
// The fourth-best distances of group g's lanes (0 for lanes past the queries).
inline void LoadWorst(const SimdScanArgs& s, int q0, int lanes_valid, int64_t* worst) {
  for (int u = 0; u < 8; ++u) worst[u] = u < lanes_valid ? s.top[static_cast<size_t>(q0 + u) * 8 + 6] : 0;
}
// Inserts row j into the top fours of the lanes set in `better` (distances
// in dist) and refreshes their fourth-best distances in worst.
inline void InsertLanes(const SimdScanArgs& s, int q0, unsigned better, const int64_t* dist, int j, int64_t* worst) {
  while (better) {
    const int u = __builtin_ctz(better);
    better &= better - 1;
    int32_t* top = s.top + static_cast<size_t>(q0 + u) * 8;
    InsertTop(top, static_cast<int32_t>(dist[u]), j);
    worst[u] = top[6];
  }
}

#endif

#if MAVLOC_MATCHER_X86_SIMD
// ---- AVX-512 kernels (CPUs with VPOPCNTDQ: Ice Lake and later, Zen 4 and later) ----
//
// The scalar kernel above is branch bound, not popcount bound: whether a pair
// passes the 64-bit prefilter is a coin that comes up a few % of the time, and
// every miss costs a pipeline flush (perf put ~40% of its samples on the
// instruction after that branch). Here eight queries, transposed to one
// 64-bit lane each (Matcher::TransposeQueries), meet one database row at a
// time: the full distance of all eight pairs in one popcount per word, the
// prefilter and the "better than the fourth best" test as lane masks, and a
// branch only when a lane enters its top four (rare once the top fours have
// filled). Same visiting order, same strict comparisons: the matches are
// those of the scalar kernel, bit for bit (test
// Matcher.SimdKernelsAgreeWithThePortableOne).
#define MAVLOC_AVX512_TARGET __attribute__((target("avx512f,avx512vpopcntdq,popcnt")))

template <int kWords>
MAVLOC_AVX512_TARGET void ScanAvx512Kernel(const SimdScanArgs& s) {
  const int n_words = kWords > 0 ? kWords : s.words;
  const __m512i prefilter = _mm512_set1_epi64(s.prefilter_bits > 0 ? s.prefilter_bits : 64);
  for (int g = 0; g < s.groups; ++g) {
    const int q0 = 8 * g;
    const int lanes_valid = std::min(8, s.query_count - q0);
    const __mmask8 valid = static_cast<__mmask8>((1u << lanes_valid) - 1u);
    const uint64_t* lg = s.lanes + static_cast<size_t>(g) * static_cast<size_t>(n_words) * 8;
    __m512i qw[kWords > 0 ? kWords : 8];
    for (int w = 0; w < n_words; ++w) qw[w] = _mm512_loadu_si512(lg + 8 * w);
    alignas(64) int64_t worst_init[8];
    LoadWorst(s, q0, lanes_valid, worst_init);
    __m512i worst = _mm512_load_si512(worst_init);
    const uint8_t* row = s.db + static_cast<size_t>(s.db_begin) * s.db_stride;
    for (int j = s.db_begin; j < s.db_end; ++j, row += s.db_stride) {
      __m512i d = _mm512_popcnt_epi64(_mm512_xor_si512(qw[0], _mm512_set1_epi64(static_cast<long long>(Load64(row)))));
      // No branch on the prefilter: with real ORB descriptors some lane of
      // eight passes it in most rows, so the branch was a coin toss; the
      // full distance of all eight costs less than its mispredictions.
      const __mmask8 pass = _mm512_mask_cmple_epi64_mask(valid, d, prefilter);
      for (int w = 1; w < n_words; ++w)
        d = _mm512_add_epi64(
            d, _mm512_popcnt_epi64(
                   _mm512_xor_si512(qw[w], _mm512_set1_epi64(static_cast<long long>(Load64(row + 8 * w))))));
      const __mmask8 better = _mm512_mask_cmplt_epi64_mask(pass, d, worst);
      if (!better) continue;
      alignas(64) int64_t dist[8];
      _mm512_store_si512(dist, d);
      InsertLanes(s, q0, better, dist, j, worst_init);
      worst = _mm512_load_si512(worst_init);
    }
  }
}

MAVLOC_AVX512_TARGET void ScanAvx512(const SimdScanArgs& s) {
  if (s.words == 4) ScanAvx512Kernel<4>(s);
  else if (s.words == 8) ScanAvx512Kernel<8>(s);
  else ScanAvx512Kernel<0>(s);
}

// MutualKernel over the transposed queries: eight distances per popcount.
MAVLOC_AVX512_TARGET bool MutualAvx512(const uint64_t* lanes, int groups, int query_count, const uint8_t* row,
                                       int words, int q, int d_best) {
  __m512i rw[8];  // words <= 8 (Matcher uses this kernel only then)
  for (int w = 0; w < words; ++w) rw[w] = _mm512_set1_epi64(static_cast<long long>(Load64(row + 8 * w)));
  const __m512i best = _mm512_set1_epi64(d_best);
  const __m512i q_vec = _mm512_set1_epi64(q);
  const __m512i lane_index = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
  for (int g = 0; g < groups; ++g) {
    const int lanes_valid = std::min(8, query_count - 8 * g);
    const __mmask8 valid = static_cast<__mmask8>((1u << lanes_valid) - 1u);
    const uint64_t* lg = lanes + static_cast<size_t>(g) * static_cast<size_t>(words) * 8;
    __m512i d = _mm512_setzero_si512();
    for (int w = 0; w < words; ++w)
      d = _mm512_add_epi64(d, _mm512_popcnt_epi64(_mm512_xor_si512(_mm512_loadu_si512(lg + 8 * w), rw[w])));
    const __m512i q2 = _mm512_add_epi64(_mm512_set1_epi64(8 * g), lane_index);
    const __mmask8 nearer = _mm512_mask_cmplt_epi64_mask(valid, d, best);
    const __mmask8 tie_first =
        _mm512_mask_cmplt_epi64_mask(_mm512_mask_cmpeq_epi64_mask(valid, d, best), q2, q_vec);
    if (nearer | tie_first) return false;
  }
  return true;
}

bool CpuHasAvx512Popcount() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vpopcntdq");
}

// ---- AVX2 kernel (Haswell, Zen 1-3, and the Intel cores without AVX-512) ----
//
// The same layout and visiting order as the AVX-512 kernel, the eight lanes
// as two 256-bit halves; AVX2 has no popcount instruction, so each byte's
// bits are counted by two 16-entry table lookups (PSHUFB on the nibbles)
// and the bytes summed per 64-bit lane by PSADBW: about 2.5 instructions
// per pair and word instead of 1.
#define MAVLOC_AVX2_TARGET __attribute__((target("avx2,popcnt")))

MAVLOC_AVX2_TARGET inline __m256i ByteCounts(__m256i x) {
  const __m256i table = _mm256_setr_epi8(0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4,
                                         0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4);
  const __m256i low = _mm256_set1_epi8(0x0f);
  const __m256i lo = _mm256_shuffle_epi8(table, _mm256_and_si256(x, low));
  const __m256i hi = _mm256_shuffle_epi8(table, _mm256_and_si256(_mm256_srli_epi16(x, 4), low));
  return _mm256_add_epi8(lo, hi);
}

// Four 64-bit lane distances from byte counts (each byte <= 8 * words <= 64).
MAVLOC_AVX2_TARGET inline __m256i LaneSums(__m256i byte_counts) {
  return _mm256_sad_epu8(byte_counts, _mm256_setzero_si256());
}

// Lane mask (bit u for lane u of 4) of a 64-bit compare result.
MAVLOC_AVX2_TARGET inline int LaneMask(__m256i cmp) { return _mm256_movemask_pd(_mm256_castsi256_pd(cmp)); }

template <int kWords>
MAVLOC_AVX2_TARGET void ScanAvx2Kernel(const SimdScanArgs& s) {
  const int n_words = kWords > 0 ? kWords : s.words;
  // a <= p as !(a > p); distances and thresholds are small non-negative ints.
  const __m256i prefilter = _mm256_set1_epi64x(s.prefilter_bits > 0 ? s.prefilter_bits : 64);
  for (int g = 0; g < s.groups; ++g) {
    const int q0 = 8 * g;
    const int lanes_valid = std::min(8, s.query_count - q0);
    const int valid = (1 << lanes_valid) - 1;
    const uint64_t* lg = s.lanes + static_cast<size_t>(g) * static_cast<size_t>(n_words) * 8;
    __m256i qa[kWords > 0 ? kWords : 8], qb[kWords > 0 ? kWords : 8];
    for (int w = 0; w < n_words; ++w) {
      qa[w] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(lg + 8 * w));
      qb[w] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(lg + 8 * w + 4));
    }
    alignas(32) int64_t worst_init[8];
    LoadWorst(s, q0, lanes_valid, worst_init);
    __m256i worst_a = _mm256_load_si256(reinterpret_cast<const __m256i*>(worst_init));
    __m256i worst_b = _mm256_load_si256(reinterpret_cast<const __m256i*>(worst_init + 4));
    const uint8_t* row = s.db + static_cast<size_t>(s.db_begin) * s.db_stride;
    for (int j = s.db_begin; j < s.db_end; ++j, row += s.db_stride) {
      __m256i r = _mm256_set1_epi64x(static_cast<long long>(Load64(row)));
      __m256i ca = ByteCounts(_mm256_xor_si256(qa[0], r));
      __m256i cb = ByteCounts(_mm256_xor_si256(qb[0], r));
      const int pass = ~(LaneMask(_mm256_cmpgt_epi64(LaneSums(ca), prefilter)) |
                         (LaneMask(_mm256_cmpgt_epi64(LaneSums(cb), prefilter)) << 4)) & valid;
      for (int w = 1; w < n_words; ++w) {
        r = _mm256_set1_epi64x(static_cast<long long>(Load64(row + 8 * w)));
        ca = _mm256_add_epi8(ca, ByteCounts(_mm256_xor_si256(qa[w], r)));
        cb = _mm256_add_epi8(cb, ByteCounts(_mm256_xor_si256(qb[w], r)));
      }
      const __m256i da = LaneSums(ca), db = LaneSums(cb);
      const int better =
          (LaneMask(_mm256_cmpgt_epi64(worst_a, da)) | (LaneMask(_mm256_cmpgt_epi64(worst_b, db)) << 4)) & pass;
      if (!better) continue;
      alignas(32) int64_t dist[8];
      _mm256_store_si256(reinterpret_cast<__m256i*>(dist), da);
      _mm256_store_si256(reinterpret_cast<__m256i*>(dist + 4), db);
      InsertLanes(s, q0, static_cast<unsigned>(better), dist, j, worst_init);
      worst_a = _mm256_load_si256(reinterpret_cast<const __m256i*>(worst_init));
      worst_b = _mm256_load_si256(reinterpret_cast<const __m256i*>(worst_init + 4));
    }
  }
}

MAVLOC_AVX2_TARGET void ScanAvx2(const SimdScanArgs& s) {
  if (s.words == 4) ScanAvx2Kernel<4>(s);
  else if (s.words == 8) ScanAvx2Kernel<8>(s);
  else ScanAvx2Kernel<0>(s);
}

MAVLOC_AVX2_TARGET bool MutualAvx2(const uint64_t* lanes, int groups, int query_count, const uint8_t* row, int words,
                                   int q, int d_best) {
  __m256i rw[8];
  for (int w = 0; w < words; ++w) rw[w] = _mm256_set1_epi64x(static_cast<long long>(Load64(row + 8 * w)));
  const __m256i best = _mm256_set1_epi64x(d_best);
  for (int g = 0; g < groups; ++g) {
    const int lanes_valid = std::min(8, query_count - 8 * g);
    const int valid = (1 << lanes_valid) - 1;
    const uint64_t* lg = lanes + static_cast<size_t>(g) * static_cast<size_t>(words) * 8;
    __m256i ca = _mm256_setzero_si256(), cb = _mm256_setzero_si256();
    for (int w = 0; w < words; ++w) {
      ca = _mm256_add_epi8(ca, ByteCounts(_mm256_xor_si256(
                                   _mm256_loadu_si256(reinterpret_cast<const __m256i*>(lg + 8 * w)), rw[w])));
      cb = _mm256_add_epi8(cb, ByteCounts(_mm256_xor_si256(
                                   _mm256_loadu_si256(reinterpret_cast<const __m256i*>(lg + 8 * w + 4)), rw[w])));
    }
    const __m256i da = LaneSums(ca), db = LaneSums(cb);
    const int nearer = (LaneMask(_mm256_cmpgt_epi64(best, da)) | (LaneMask(_mm256_cmpgt_epi64(best, db)) << 4)) & valid;
    const int equal = (LaneMask(_mm256_cmpeq_epi64(best, da)) | (LaneMask(_mm256_cmpeq_epi64(best, db)) << 4)) & valid;
    // Ties go to the lower query index: lanes of this group below q.
    const int below = q - 8 * g >= 8 ? 0xff : q - 8 * g <= 0 ? 0 : (1 << (q - 8 * g)) - 1;
    if (nearer | (equal & below)) return false;
  }
  return true;
}

bool CpuHasAvx2() { return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt"); }

void ScanSimd(MatcherKernel kernel, const SimdScanArgs& s) {
  if (kernel == MatcherKernel::kAvx512) ScanAvx512(s);
  else ScanAvx2(s);
}
bool MutualSimd(MatcherKernel kernel, const uint64_t* lanes, int groups, int query_count, const uint8_t* row,
                int words, int q, int d_best) {
  return kernel == MatcherKernel::kAvx512 ? MutualAvx512(lanes, groups, query_count, row, words, q, d_best)
                                          : MutualAvx2(lanes, groups, query_count, row, words, q, d_best);
}
#else
bool CpuHasAvx512Popcount() { return false; }
bool CpuHasAvx2() { return false; }
#endif

#if MAVLOC_MATCHER_NEON
// ---- NEON kernel (every AArch64 CPU: the companion computers' Cortex-A72, A76, A78) ----
//
// The layout, visiting order and comparisons of the x86 kernels (so the
// same matches, test Matcher.SimdKernelsAgreeWithThePortableOne): the eight
// transposed queries of a group as four 128-bit registers of two 64-bit
// lanes meet one database row at a time. NEON counts bits per byte (CNT);
// the byte counts of all words are summed per byte (each at most 8 x 8 = 64)
// and folded to one 16-bit distance per query by a widening pairwise add
// and two pairwise adds, which leave the eight distances in one register
// in query order.

// The eight queries' distances (16-bit lanes, in query order) from the byte
// counts of queries 0-1, 2-3, 4-5 and 6-7.
inline uint16x8_t LaneDistances(const uint8x16_t* counts) {
  const uint16x8_t low = vpaddq_u16(vpaddlq_u8(counts[0]), vpaddlq_u8(counts[1]));   // two halves per query 0-3
  const uint16x8_t high = vpaddq_u16(vpaddlq_u8(counts[2]), vpaddlq_u8(counts[3]));  // two halves per query 4-7
  return vpaddq_u16(low, high);
}

// Bit u set for each lane u of a comparison result (all ones or zero per lane).
inline unsigned LaneBits(uint16x8_t cmp) {
  static const uint16_t kBit[8] = {1, 2, 4, 8, 16, 32, 64, 128};
  return vaddvq_u16(vandq_u16(cmp, vld1q_u16(kBit)));
}

// The fourth-best distances as 16-bit lanes: an unfilled top four's INT_MAX
// becomes 65535, still above every distance (at most 512 bits).
inline uint16x8_t WorstLanes(const int64_t* worst) {
  uint16_t w[8];
  for (int u = 0; u < 8; ++u) w[u] = static_cast<uint16_t>(std::min<int64_t>(worst[u], 65535));
  return vld1q_u16(w);
}

// The byte counts of word w of the eight queries (four registers) against one row word.
inline void AddWordCounts(const uint64x2_t* query_word, uint64_t row_word, uint8x16_t* counts) {
  const uint64x2_t r = vdupq_n_u64(row_word);
  for (int k = 0; k < 4; ++k)
    counts[k] = vaddq_u8(counts[k], vcntq_u8(vreinterpretq_u8_u64(veorq_u64(query_word[k], r))));
}

template <int kWords>
void ScanNeonKernel(const SimdScanArgs& s) {
  const int n_words = kWords > 0 ? kWords : s.words;
  const uint16x8_t prefilter = vdupq_n_u16(static_cast<uint16_t>(s.prefilter_bits > 0 ? s.prefilter_bits : 64));
  for (int g = 0; g < s.groups; ++g) {
    const int q0 = 8 * g;
    const int lanes_valid = std::min(8, s.query_count - q0);
    const unsigned valid = (1u << lanes_valid) - 1u;
    const uint64_t* lg = s.lanes + static_cast<size_t>(g) * static_cast<size_t>(n_words) * 8;
    uint64x2_t qw[kWords > 0 ? kWords : 8][4];
    for (int w = 0; w < n_words; ++w)
      for (int k = 0; k < 4; ++k) qw[w][k] = vld1q_u64(lg + 8 * w + 2 * k);
    int64_t worst_init[8];
    LoadWorst(s, q0, lanes_valid, worst_init);
    uint16x8_t worst = WorstLanes(worst_init);
    const uint8_t* row = s.db + static_cast<size_t>(s.db_begin) * s.db_stride;
    for (int j = s.db_begin; j < s.db_end; ++j, row += s.db_stride) {
      uint8x16_t counts[4] = {vdupq_n_u8(0), vdupq_n_u8(0), vdupq_n_u8(0), vdupq_n_u8(0)};
      AddWordCounts(qw[0], Load64(row), counts);
      const unsigned pass = LaneBits(vcleq_u16(LaneDistances(counts), prefilter)) & valid;
      for (int w = 1; w < n_words; ++w) AddWordCounts(qw[w], Load64(row + 8 * w), counts);
      const uint16x8_t d = LaneDistances(counts);
      const unsigned better = LaneBits(vcltq_u16(d, worst)) & pass;
      if (!better) continue;
      uint16_t d16[8];
      vst1q_u16(d16, d);
      int64_t dist[8];
      for (int u = 0; u < 8; ++u) dist[u] = d16[u];
      InsertLanes(s, q0, better, dist, j, worst_init);
      worst = WorstLanes(worst_init);
    }
  }
}

void ScanSimd(MatcherKernel, const SimdScanArgs& s) {
  if (s.words == 4) ScanNeonKernel<4>(s);
  else if (s.words == 8) ScanNeonKernel<8>(s);
  else ScanNeonKernel<0>(s);
}

// MutualKernel over the transposed queries, eight distances per row word.
bool MutualSimd(MatcherKernel, const uint64_t* lanes, int groups, int query_count, const uint8_t* row, int words,
                int q, int d_best) {
  const uint16x8_t best = vdupq_n_u16(static_cast<uint16_t>(d_best));  // d_best <= 512
  for (int g = 0; g < groups; ++g) {
    const int lanes_valid = std::min(8, query_count - 8 * g);
    const unsigned valid = (1u << lanes_valid) - 1u;
    const uint64_t* lg = lanes + static_cast<size_t>(g) * static_cast<size_t>(words) * 8;
    uint8x16_t counts[4] = {vdupq_n_u8(0), vdupq_n_u8(0), vdupq_n_u8(0), vdupq_n_u8(0)};
    for (int w = 0; w < words; ++w) {
      const uint64x2_t query_word[4] = {vld1q_u64(lg + 8 * w), vld1q_u64(lg + 8 * w + 2), vld1q_u64(lg + 8 * w + 4),
                                        vld1q_u64(lg + 8 * w + 6)};
      AddWordCounts(query_word, Load64(row + 8 * w), counts);
    }
    const uint16x8_t d = LaneDistances(counts);
    const unsigned nearer = LaneBits(vcltq_u16(d, best)) & valid;
    const unsigned equal = LaneBits(vceqq_u16(d, best)) & valid;
    // Ties go to the lower query index: lanes of this group below q.
    const unsigned below = q - 8 * g >= 8 ? 0xffu : q - 8 * g <= 0 ? 0u : (1u << (q - 8 * g)) - 1u;
    if (nearer | (equal & below)) return false;
  }
  return true;
}
#endif
bool CpuHasNeon() { return MAVLOC_MATCHER_NEON; }

}  // namespace

const char* MatcherKernelName(MatcherKernel kernel) {
  switch (kernel) {
    case MatcherKernel::kBest: return "best";
    case MatcherKernel::kAvx512: return "avx512";
    case MatcherKernel::kAvx2: return "avx2";
    case MatcherKernel::kNeon: return "neon";
    case MatcherKernel::kPortable: return "portable";
  }
  return "unknown";
}

MatcherKernel MatcherKernelFromName(const std::string& name) {
  for (const MatcherKernel k : {MatcherKernel::kAvx512, MatcherKernel::kAvx2, MatcherKernel::kNeon, MatcherKernel::kPortable})
    if (name == MatcherKernelName(k)) return k;
  return MatcherKernel::kBest;
}

const char* MatchStatusName(MatchStatus status) {
  switch (status) {
    case MatchStatus::kOk: return "ok";
    case MatchStatus::kOverBudget: return "over_budget";
    case MatchStatus::kCapacity: return "capacity";
    case MatchStatus::kBadInput: return "bad_input";
  }
  return "unknown";
}

std::string MatcherOptions::Check() const {
  if (descriptor_bytes < 8 || descriptor_bytes % 8 != 0 || descriptor_bytes > 256)
    return "descriptor_bytes must be a multiple of 8 in [8, 256]";
  if (!(ratio > 0.0f && ratio <= 1.0f)) return "ratio must be in (0, 1]";
  if (!(same_place_px >= 0.0f)) return "same_place_px must be >= 0";
  if (max_distance_bits < 0) return "max_distance_bits must be >= 0";
  if (prefilter_bits < 0 || prefilter_bits > 64) return "prefilter_bits must be in [0, 64]";
  if (max_query < 1) return "max_query must be >= 1";
  if (max_db_per_cutout < 1) return "max_db_per_cutout must be >= 1";
  return "";
}

Matcher::Matcher(const MatcherOptions& options) : options_(options) {
  std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("MatcherOptions: " + why);
  hardware_popcount_ = CpuHasPopcnt();
  top_.resize(static_cast<size_t>(options.max_query) * kTop);
  const int words = options.descriptor_bytes / 8;
  const MatcherKernel want = options.kernel;
  if (words <= 8 && (want == MatcherKernel::kBest || want == MatcherKernel::kNeon) && CpuHasNeon()) {
    kernel_ = MatcherKernel::kNeon;
  } else if (words <= 8 && want != MatcherKernel::kPortable && want != MatcherKernel::kNeon) {
    if (want == MatcherKernel::kBest && CpuHasAvx512Popcount()) kernel_ = MatcherKernel::kAvx512;
    else if (want != MatcherKernel::kAvx512 && CpuHasAvx2()) kernel_ = MatcherKernel::kAvx2;
    else if (want == MatcherKernel::kAvx512 && CpuHasAvx512Popcount()) kernel_ = MatcherKernel::kAvx512;
  }
  simd_ = kernel_ != MatcherKernel::kPortable;
  if (simd_) query_lanes_.assign(static_cast<size_t>((options.max_query + 7) / 8) * static_cast<size_t>(words) * 8, 0);
}

void Matcher::TransposeQueries(const uint8_t* query, int query_count, int query_stride) {
  const int words = options_.descriptor_bytes / 8;
  for (int q = 0; q < query_count; ++q) {
    const uint8_t* d = query + static_cast<size_t>(q) * static_cast<size_t>(query_stride);
    uint64_t* lanes = &query_lanes_[static_cast<size_t>(q / 8) * static_cast<size_t>(words) * 8 + static_cast<size_t>(q % 8)];
    for (int w = 0; w < words; ++w) lanes[8 * w] = Load64(d + 8 * w);
  }
}

int Matcher::Distance(const uint8_t* a, const uint8_t* b) const {
  return Hamming<0>(a, b, options_.descriptor_bytes / 8);
}

bool Matcher::ScanCutout(const uint8_t* query, int query_count, int query_stride,
                         const DescriptorSpan& cutout, SteadyClock::time_point deadline) {
  ScanArgs s;
  s.query = query;
  s.query_stride = query_stride;
  s.query_begin = 0;
  s.query_end = query_count;
  s.db = cutout.data;
  s.db_stride = cutout.stride_bytes;
  s.words = options_.descriptor_bytes / 8;
  s.prefilter_bits = options_.prefilter_bits;
  s.top = reinterpret_cast<int32_t*>(top_.data());
  for (int q = 0; q < query_count; ++q)
    for (int k = 0; k < kTop; ++k) top_[static_cast<size_t>(q) * kTop + static_cast<size_t>(k)] = {INT_MAX, -1};
  // Database blocks of ~16 KB stay in L1 while every query passes over them;
  // streaming the whole cutout per query would be memory bound.
  const int block = std::max(1, 16384 / cutout.stride_bytes);
#if MAVLOC_MATCHER_SIMD
  SimdScanArgs v;
  v.lanes = query_lanes_.data();
  v.groups = (query_count + 7) / 8;
  v.query_count = query_count;
  v.db = cutout.data;
  v.db_stride = cutout.stride_bytes;
  v.words = s.words;
  v.prefilter_bits = s.prefilter_bits;
  v.top = s.top;
#endif
  for (int j0 = 0; j0 < cutout.count; j0 += block) {
    if (SteadyClock::now() > deadline) return false;
    s.db_begin = j0;
    s.db_end = std::min(cutout.count, j0 + block);
#if MAVLOC_MATCHER_SIMD
    if (simd_) {
      v.db_begin = s.db_begin;
      v.db_end = s.db_end;
      ScanSimd(kernel_, v);
      continue;
    }
#endif
    if (hardware_popcount_) ScanPopcnt(s);
    else ScanGeneric(s);
  }
  return true;
}

MatchReport Matcher::Match(const uint8_t* query, int query_count, int query_stride,
                           const DescriptorSpan* cutouts, int cutout_count,
                           DescriptorMatch* out, int out_capacity,
                           SteadyClock::time_point deadline) {
  static_assert(sizeof(Candidate) == 8, "top_ is read as int32 pairs");
  MatchReport report;
  if (query_count < 0 || query_count > options_.max_query || query_stride < options_.descriptor_bytes ||
      (query_count > 0 && query == nullptr)) {
    report.status = MatchStatus::kBadInput;
    return report;
  }
  const float same2 = options_.same_place_px * options_.same_place_px;
  if (simd_) TransposeQueries(query, query_count, query_stride);
  for (int c = 0; c < cutout_count; ++c) {
    const DescriptorSpan& cut = cutouts[c];
    if (cut.count < 0 || cut.count > options_.max_db_per_cutout || cut.stride_bytes < options_.descriptor_bytes ||
        cut.stride_bytes % 8 != 0 || (cut.count > 0 && cut.data == nullptr)) {
      report.status = MatchStatus::kBadInput;
      return report;
    }
    if (cut.count == 0 || query_count == 0) {
      ++report.cutouts_done;
      continue;
    }
    if (!ScanCutout(query, query_count, query_stride, cut, deadline)) {
      report.status = MatchStatus::kOverBudget;
      return report;
    }
    for (int q = 0; q < query_count; ++q) {
      const Candidate* top = &top_[static_cast<size_t>(q) * kTop];
      const int best = top[0].index;
      if (best < 0 || top[0].distance > options_.max_distance_bits) continue;
      // Second best at another place; if all kept candidates are at the best's
      // place, the fourth distance is a lower bound of the true one.
      int32_t second = INT_MAX;
      for (int k = 1; k < kTop; ++k) {
        if (top[k].index < 0) break;
        if (cut.xy != nullptr) {
          const float dx = cut.xy[2 * top[k].index] - cut.xy[2 * best];
          const float dy = cut.xy[2 * top[k].index + 1] - cut.xy[2 * best + 1];
          if (dx * dx + dy * dy <= same2) {
            if (k == kTop - 1) second = top[k].distance;
            continue;
          }
        }
        second = top[k].distance;
        break;
      }
      if (second != INT_MAX && !(static_cast<float>(top[0].distance) < options_.ratio * static_cast<float>(second)))
        continue;
      if (options_.mutual_check) {
        // Reverse scan, only for matches that passed the ratio test.
        const uint8_t* row = cut.data + static_cast<size_t>(best) * static_cast<size_t>(cut.stride_bytes);
        const int words = options_.descriptor_bytes / 8;
        bool mutual;
#if MAVLOC_MATCHER_SIMD
        if (simd_)
          mutual = MutualSimd(kernel_, query_lanes_.data(), (query_count + 7) / 8, query_count, row, words, q,
                              top[0].distance);
        else
#endif
          mutual = hardware_popcount_
                       ? MutualPopcnt(query, query_count, query_stride, row, words, q, top[0].distance)
                       : MutualGeneric(query, query_count, query_stride, row, words, q, top[0].distance);
        if (!mutual) continue;
      }
      if (report.matches >= out_capacity) {
        report.status = MatchStatus::kCapacity;
        return report;
      }
      DescriptorMatch& m = out[report.matches++];
      m.query = q;
      m.cutout = c;
      m.db = best;
      m.distance = static_cast<int16_t>(top[0].distance);
      m.second_distance = static_cast<int16_t>(std::min<int32_t>(second, INT16_MAX));
    }
    ++report.cutouts_done;
  }
  return report;
}

}  // namespace mavloc
