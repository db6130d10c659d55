#include "runtime/matcher.h"

#include <algorithm>
#include <climits>
#include <cstring>
#include <stdexcept>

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
  int db_count, db_stride, words;
  int32_t* top;  // (distance, index) pairs, 4 per query
  int32_t* db_best_dist;
  int32_t* db_best_query;
};

// Scans queries [query_begin, query_end) against every database row; keeps
// the four nearest per query and the nearest query per database row.
template <int kWords>
__attribute__((always_inline)) inline void ScanKernel(const ScanArgs& s) {
  for (int q = s.query_begin; q < s.query_end; ++q) {
    const uint8_t* qd = s.query + static_cast<size_t>(q) * s.query_stride;
    int32_t* top = s.top + static_cast<size_t>(q) * 8;
    int32_t d0 = INT_MAX, d1 = INT_MAX, d2 = INT_MAX, d3 = INT_MAX;
    int32_t i0 = -1, i1 = -1, i2 = -1, i3 = -1;
    const uint8_t* row = s.db;
    for (int j = 0; j < s.db_count; ++j, row += s.db_stride) {
      const int32_t d = Hamming<kWords>(qd, row, s.words);
      if (d < s.db_best_dist[j]) {
        s.db_best_dist[j] = d;
        s.db_best_query[j] = q;
      }
      if (d < d3) {
        if (d < d1) {
          d3 = d2; i3 = i2; d2 = d1; i2 = i1;
          if (d < d0) { d1 = d0; i1 = i0; d0 = d; i0 = j; }
          else { d1 = d; i1 = j; }
        } else if (d < d2) {
          d3 = d2; i3 = i2; d2 = d; i2 = j;
        } else {
          d3 = d; i3 = j;
        }
      }
    }
    top[0] = d0; top[1] = i0; top[2] = d1; top[3] = i1;
    top[4] = d2; top[5] = i2; top[6] = d3; top[7] = i3;
  }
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
bool CpuHasPopcnt() { return __builtin_cpu_supports("popcnt"); }
#else
void ScanPopcnt(const ScanArgs& s) { ScanGeneric(s); }
bool CpuHasPopcnt() { return true; }  // e.g. AArch64: the builtin is one instruction (cnt)
#endif

}  // namespace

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
  if (max_query < 1) return "max_query must be >= 1";
  if (max_db_per_cutout < 1) return "max_db_per_cutout must be >= 1";
  return "";
}

Matcher::Matcher(const MatcherOptions& options) : options_(options) {
  std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("MatcherOptions: " + why);
  hardware_popcount_ = CpuHasPopcnt();
  top_.resize(static_cast<size_t>(options.max_query) * kTop);
  db_best_dist_.resize(static_cast<size_t>(options.max_db_per_cutout));
  db_best_query_.resize(static_cast<size_t>(options.max_db_per_cutout));
}

int Matcher::Distance(const uint8_t* a, const uint8_t* b) const {
  return Hamming<0>(a, b, options_.descriptor_bytes / 8);
}

bool Matcher::ScanCutout(const uint8_t* query, int query_count, int query_stride,
                         const DescriptorSpan& cutout, SteadyClock::time_point deadline) {
  std::fill_n(db_best_dist_.begin(), cutout.count, INT_MAX);
  std::fill_n(db_best_query_.begin(), cutout.count, -1);
  ScanArgs s;
  s.query = query;
  s.query_stride = query_stride;
  s.db = cutout.data;
  s.db_count = cutout.count;
  s.db_stride = cutout.stride_bytes;
  s.words = options_.descriptor_bytes / 8;
  s.top = reinterpret_cast<int32_t*>(top_.data());
  s.db_best_dist = db_best_dist_.data();
  s.db_best_query = db_best_query_.data();
  constexpr int kBlock = 64;  // queries between clock checks
  for (int q0 = 0; q0 < query_count; q0 += kBlock) {
    if (SteadyClock::now() > deadline) return false;
    s.query_begin = q0;
    s.query_end = std::min(query_count, q0 + kBlock);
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
      if (options_.mutual_check && db_best_query_[static_cast<size_t>(best)] != q) continue;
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
