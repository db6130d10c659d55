// Descriptor matching of one frame against the binary descriptors of one or
// several database cutouts, read in place (the tile stores them contiguous,
// 64-byte aligned, with a stride that is a multiple of 8 bytes, usually 64).
//
// Brute-force Hamming distance (with a 64-bit prefilter, see prefilter_bits)
// with 64-bit popcounts: eight pairs per instruction with AVX-512 VPOPCNTDQ,
// else eight pairs per row with AVX2, else the scalar popcount instruction
// (picked once at construction: no -march=native needed); on AArch64 eight
// pairs per row with NEON byte counts (every AArch64 CPU has NEON, so the
// build picks it), a ratio test against the best candidate at a
// *different place* of the cutout (view simulation stores the same physical
// point several times; a plain second-best test would reject exactly the
// points that were simulated well), and an optional mutual best check.
//
// Allocation-free after construction: all buffers are sized from the
// options' maxima. Deadline-aware: checks the clock after every block of
// ~16 KB of database descriptors (all queries against it, ~0.3 ms), stops
// when the deadline has passed and returns the matches of the cutouts it
// finished.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace mavloc {

using SteadyClock = std::chrono::steady_clock;

// One cutout's descriptors as they lie in memory (no ownership).
struct DescriptorSpan {
  const uint8_t* data = nullptr;  // count * stride_bytes bytes
  int count = 0;
  int stride_bytes = 64;          // multiple of 8, >= MatcherOptions::descriptor_bytes
  // Optional keypoint positions in cutout pixels, x0 y0 x1 y1 ...: enables
  // the ratio test against another place. nullptr: plain second best.
  const float* xy = nullptr;
};

// The distance kernels; all return the same matches (tests compare them).
enum class MatcherKernel : uint8_t {
  kBest = 0,   // AVX-512 VPOPCNTDQ, else AVX2, else portable: what the CPU has (NEON on AArch64)
  kAvx512,     // eight pairs per VPOPCNTQ (Ice Lake, Zen 4 and later)
  kAvx2,       // eight pairs per row in two halves, nibble-table popcounts (Haswell, Zen 1-3)
  kNeon,       // eight pairs per row in four 128-bit registers, byte popcounts (every AArch64 CPU)
  kPortable,   // scalar POPCNT where the CPU has it (any CPU)
};
const char* MatcherKernelName(MatcherKernel kernel);
// From its name ("best", "avx512", "avx2", "neon", "portable"); kBest if unknown.
MatcherKernel MatcherKernelFromName(const std::string& name);

struct MatcherOptions {
  int descriptor_bytes = 32;       // bytes compared (32 ORB, 64 for AKAZE padded); multiple of 8
  float ratio = 0.9f;              // keep if best < ratio * second best (elsewhere); 0.9 measured best (docs/matcher.md)
  float same_place_px = 3.0f;      // candidates within this of the best are the same point
  bool mutual_check = true;        // the database feature's best query must be this query
  int max_distance_bits = 64;      // absolute acceptance threshold
  // Speed/recall trade: a database row gets the full distance only if its
  // first 64 bits differ from the query's in at most this many (0: exact
  // brute force). Rows skipped this way are also missing from the ratio
  // test's second best, which makes that test slightly more lenient; the
  // verification after it absorbs that (measured in docs/matcher.md).
  int prefilter_bits = 24;
  int max_query = 4096;            // capacities, fixed at construction
  int max_db_per_cutout = 32768;
  // kBest: the fastest kernel the CPU has. A kernel the CPU lacks falls back
  // to the next one down (kAvx512 -> kAvx2 -> kPortable, kNeon -> kPortable).
  MatcherKernel kernel = MatcherKernel::kBest;
  std::string Check() const;       // empty if valid, else the reason
};

struct DescriptorMatch {
  int32_t query = 0;
  int32_t cutout = 0;    // index into the cutout spans of the call
  int32_t db = 0;        // feature index within that cutout
  int16_t distance = 0;  // Hamming distance, bits
  int16_t second_distance = 0;  // best distance at another place (ratio test denominator)
};

enum class MatchStatus : uint8_t {
  kOk = 0,
  kOverBudget,   // the deadline passed; cutouts_done tells how far it got
  kCapacity,     // the output array was full; matches of later cutouts are missing
  kBadInput,     // more queries or database features than the capacities, bad stride
};
const char* MatchStatusName(MatchStatus status);

struct MatchReport {
  MatchStatus status = MatchStatus::kOk;
  int matches = 0;        // written to the output array
  int cutouts_done = 0;   // cutouts fully matched, in call order
};

class Matcher {
 public:
  explicit Matcher(const MatcherOptions& options);  // throws std::invalid_argument if !Check().empty()

  const MatcherOptions& options() const { return options_; }

  // Matches query descriptors (query_count rows of query_stride bytes)
  // against each cutout in order and writes accepted matches, grouped by
  // cutout, to out[0 .. out_capacity). Never allocates.
  MatchReport Match(const uint8_t* query, int query_count, int query_stride,
                    const DescriptorSpan* cutouts, int cutout_count,
                    DescriptorMatch* out, int out_capacity,
                    SteadyClock::time_point deadline = SteadyClock::time_point::max());

  // Hamming distance of two descriptors over options().descriptor_bytes.
  int Distance(const uint8_t* a, const uint8_t* b) const;

  // The kernel Match runs (never kBest): the SIMD ones need descriptors of
  // at most 64 bytes and the CPU's support.
  MatcherKernel kernel() const { return kernel_; }

 private:
  static constexpr int kTop = 4;  // candidates kept per query for the "other place" test
  struct Candidate {
    int32_t distance;
    int32_t index;
  };
  // Scans one cutout; false if the deadline passed.
  bool ScanCutout(const uint8_t* query, int query_count, int query_stride,
                  const DescriptorSpan& cutout, SteadyClock::time_point deadline);

  // The queries transposed for the SIMD kernels: group g of 8 queries,
  // word w, lane u at [(g * words + w) * 8 + u].
  void TransposeQueries(const uint8_t* query, int query_count, int query_stride);

  MatcherOptions options_;
  bool hardware_popcount_ = false;
  bool simd_ = false;                   // kernel_ is kAvx512, kAvx2 or kNeon
  MatcherKernel kernel_ = MatcherKernel::kPortable;
  std::vector<Candidate> top_;          // max_query * kTop
  std::vector<uint64_t> query_lanes_;   // ceil(max_query / 8) * words * 8, when simd_
};

}  // namespace mavloc
