// Time budget of the runtime: per-frame deadlines that every stage checks
// (and then ends with its best so far), and per-stage timing counters whose
// samples live in rings preallocated at start-up, summarised at the end of a
// run as median and 99th percentile (docs/design.md#time-budget).
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace mavloc {

using SteadyClock = std::chrono::steady_clock;

// A frame's deadline. Unlimited (budget 0) never passes.
struct Deadline {
  SteadyClock::time_point at = SteadyClock::time_point::max();

  static Deadline Unlimited() { return {}; }
  // budget_ms <= 0: unlimited.
  static Deadline After(SteadyClock::time_point start, double budget_ms) {
    if (!(budget_ms > 0)) return {};
    return {start + std::chrono::duration_cast<SteadyClock::duration>(
                        std::chrono::duration<double, std::milli>(budget_ms))};
  }
  bool unlimited() const { return at == SteadyClock::time_point::max(); }
  bool Passed() const { return !unlimited() && SteadyClock::now() >= at; }
  bool PassedAt(SteadyClock::time_point now) const { return !unlimited() && now >= at; }
};

inline double MsBetween(SteadyClock::time_point a, SteadyClock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// The stages of the per-frame pipeline, in order (runtime/localizer.h).
enum class Stage : uint8_t {
  kCapture = 0,  // frame source: read/decode/convert to gray
  kUndistort,    // remap with the precomputed maps
  kFeatures,     // detector + descriptor
  kCandidates,   // spatial index or global index
  kMatch,        // descriptor matching against the candidates
  kVerify,       // repetitive-facade filter
  kPose,         // 2D-3D, LO-RANSAC, refinement
  kCovariance,   // Monte Carlo + analytic covariance
  kOutput,       // plausibility, geodesy, poses.csv row
  kOdometry,     // frame-to-frame matching + five-point VO (runtime/odometry.h)
  kTracking,     // filter prediction and updates, tracked pose (runtime/tracker.h)
  kTotal,        // wall time of the frame, capture to row
  kCount
};
constexpr int kStageCount = static_cast<int>(Stage::kCount);
const char* StageName(Stage stage);

// Wall times of one frame's stages, in ms (0 where a stage did not run).
struct StageTimes {
  std::array<double, kStageCount> ms{};
  double& operator[](Stage s) { return ms[static_cast<int>(s)]; }
  double operator[](Stage s) const { return ms[static_cast<int>(s)]; }
};

// Measures one stage: ms = now - start, restart. No allocation.
class StageClock {
 public:
  StageClock() : start_(SteadyClock::now()) {}
  explicit StageClock(SteadyClock::time_point start) : start_(start) {}
  // Adds the time since the last lap (or construction) to times[stage].
  void Lap(StageTimes* times, Stage stage) {
    const SteadyClock::time_point now = SteadyClock::now();
    (*times)[stage] += MsBetween(start_, now);
    start_ = now;
  }
  SteadyClock::time_point start() const { return start_; }

 private:
  SteadyClock::time_point start_;
};

// Per-stage counters over a run. Each stage keeps its last `capacity`
// samples in a ring allocated at construction (older samples are
// overwritten; the count of all samples is kept), so Add never allocates.
class TimingCounters {
 public:
  explicit TimingCounters(size_t capacity = 1 << 14);

  // Adds the stages of one frame that ran (ms > 0); kTotal always counts.
  void Add(const StageTimes& times);
  void Add(Stage stage, double ms);

  struct Summary {
    size_t samples = 0;    // all samples ever added
    double median_ms = 0;  // over the samples kept in the ring
    double p99_ms = 0;
    double max_ms = 0;
  };
  // Sorts a copy of the ring: call at the end of a run, not per frame.
  Summary Summarise(Stage stage) const;
  // A table, one line per stage that has samples: stage, n, median, p99, max.
  std::string Table() const;

 private:
  size_t capacity_;
  std::array<std::vector<double>, kStageCount> ring_;
  std::array<size_t, kStageCount> count_{};
};

}  // namespace mavloc
