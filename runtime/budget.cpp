#include "runtime/budget.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace mavloc {

const char* StageName(Stage stage) {
  switch (stage) {
    case Stage::kCapture: return "capture";
    case Stage::kUndistort: return "undistort";
    case Stage::kFeatures: return "features";
    case Stage::kCandidates: return "candidates";
    case Stage::kMatch: return "match";
    case Stage::kVerify: return "verify";
    case Stage::kPose: return "pose";
    case Stage::kCovariance: return "covariance";
    case Stage::kOutput: return "output";
    case Stage::kOdometry: return "odometry";
    case Stage::kTracking: return "tracking";
    case Stage::kTotal: return "total";
    case Stage::kCount: break;
  }
  return "?";
}

TimingCounters::TimingCounters(size_t capacity) : capacity_(std::max<size_t>(capacity, 1)) {
  for (auto& r : ring_) r.assign(capacity_, 0.0);
}

void TimingCounters::Add(Stage stage, double ms) {
  const int s = static_cast<int>(stage);
  ring_[s][count_[s] % capacity_] = ms;
  ++count_[s];
}

void TimingCounters::Add(const StageTimes& times) {
  for (int s = 0; s < kStageCount; ++s) {
    const Stage stage = static_cast<Stage>(s);
    if (stage == Stage::kTotal || times.ms[s] > 0) Add(stage, times.ms[s]);
  }
}

TimingCounters::Summary TimingCounters::Summarise(Stage stage) const {
  const int s = static_cast<int>(stage);
  Summary out;
  out.samples = count_[s];
  const size_t n = std::min(count_[s], capacity_);
  if (n == 0) return out;
  std::vector<double> v(ring_[s].begin(), ring_[s].begin() + static_cast<std::ptrdiff_t>(n));
  std::sort(v.begin(), v.end());
  // Nearest-rank percentiles: the value at rank ceil(p n).
  auto rank = [&](double p) {
    const size_t r = static_cast<size_t>(std::ceil(p * static_cast<double>(n)));
    return v[std::min(n, std::max<size_t>(r, 1)) - 1];
  };
  out.median_ms = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  out.p99_ms = rank(0.99);
  out.max_ms = v.back();
  return out;
}

std::string TimingCounters::Table() const {
  std::string out = "stage          frames   median_ms      p99_ms      max_ms\n";
  char line[160];
  for (int s = 0; s < kStageCount; ++s) {
    const Summary sum = Summarise(static_cast<Stage>(s));
    if (sum.samples == 0) continue;
    std::snprintf(line, sizeof line, "%-12s %8zu %11.3f %11.3f %11.3f\n", StageName(static_cast<Stage>(s)),
                  sum.samples, sum.median_ms, sum.p99_ms, sum.max_ms);
    out += line;
  }
  return out;
}

}  // namespace mavloc
