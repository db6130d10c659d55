#include "tools/features/pattern_learning.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <stdexcept>

#include "common/random.h"

namespace mavloc {
namespace {

// One test's bit over every patch, 64 patches a word, its share of ones
// and how often its twin's bit differs.
struct TestBits {
  BriefPair pair{};
  std::vector<uint64_t> words;
  double p = 0;
  double flip = 0;
};

TestBits Evaluate(const BriefPair& pair, const PatchSet& patches, const PatchSet& twins) {
  TestBits t;
  t.pair = pair;
  const int n = patches.size();
  t.words.assign(static_cast<size_t>((n + 63) / 64), 0);
  long ones = 0, flips = 0;
  for (int i = 0; i < n; ++i) {
    const bool bit = patches.At(i, pair.x1, pair.y1) < patches.At(i, pair.x2, pair.y2);
    const bool twin = twins.At(i, pair.x1, pair.y1) < twins.At(i, pair.x2, pair.y2);
    if (bit) {
      t.words[static_cast<size_t>(i / 64)] |= uint64_t{1} << (i % 64);
      ++ones;
    }
    flips += bit != twin;
  }
  t.p = static_cast<double>(ones) / n;
  t.flip = static_cast<double>(flips) / n;
  return t;
}

// Pearson correlation of two binary tests over the same patches.
double Correlation(const TestBits& a, const TestBits& b, int n) {
  long both = 0;
  for (size_t w = 0; w < a.words.size(); ++w) both += std::popcount(a.words[w] & b.words[w]);
  const double var = a.p * (1 - a.p) * b.p * (1 - b.p);
  if (var <= 0) return 1.0;
  return (static_cast<double>(both) / n - a.p * b.p) / std::sqrt(var);
}

// Unordered pairs of integer points in the disc, at least the separation
// apart: all of them, or a uniform random subset of the wanted size.
std::vector<BriefPair> DrawCandidates(const PatternLearningOptions& o) {
  const int r = o.point_radius;
  std::vector<std::pair<int8_t, int8_t>> disc;
  for (int y = -r; y <= r; ++y)
    for (int x = -r; x <= r; ++x)
      if (x * x + y * y <= r * r) disc.emplace_back(static_cast<int8_t>(x), static_cast<int8_t>(y));
  std::vector<BriefPair> all;
  for (size_t a = 0; a < disc.size(); ++a)
    for (size_t b = a + 1; b < disc.size(); ++b)
      if (std::max(std::abs(disc[a].first - disc[b].first), std::abs(disc[a].second - disc[b].second)) >=
          o.min_separation_px)
        all.push_back({disc[a].first, disc[a].second, disc[b].first, disc[b].second});
  const size_t wanted = std::min(static_cast<size_t>(o.candidates), all.size());
  uint64_t state = o.seed;
  for (size_t i = 0; i < wanted; ++i) {
    const size_t j = i + RandomIndex(state, static_cast<uint32_t>(all.size() - i));
    std::swap(all[i], all[j]);
  }
  all.resize(wanted);
  return all;
}

}  // namespace

void PatchSet::Add(const cv::Mat& smoothed, int x, int y) {
  for (int v = -kPatchRadius; v <= kPatchRadius; ++v) {
    const uint8_t* row = smoothed.ptr<uint8_t>(y + v) + x;
    pixels_.insert(pixels_.end(), row - kPatchRadius, row + kPatchRadius + 1);
  }
}

std::string PatternLearningOptions::Check() const {
  if (candidates < kBriefPairs || candidates > 250000) return "candidates must be in [256, 250000]";
  if (point_radius < 1 || point_radius > kPatchRadius) return "point_radius must be in [1, 15]";
  if (min_separation_px < 1 || min_separation_px > 2 * point_radius) return "min_separation_px must be in [1, 2 point_radius]";
  if (!(start_correlation > 0 && start_correlation < 1)) return "start_correlation must be in (0, 1)";
  if (!(correlation_step > 0 && correlation_step < 1)) return "correlation_step must be in (0, 1)";
  if (!(max_bit_bias > 0 && max_bit_bias <= 0.5)) return "max_bit_bias must be in (0, 0.5]";
  return "";
}

void PatternStatistics(const std::array<BriefPair, kBriefPairs>& pattern, const PatchSet& patches,
                       const PatchSet& twins, PatternLearningReport* report) {
  std::vector<TestBits> tests;
  tests.reserve(pattern.size());
  for (const BriefPair& p : pattern) tests.push_back(Evaluate(p, patches, twins));
  double bias = 0, corr = 0, worst = 0, flip = 0;
  long pairs = 0;
  for (size_t i = 0; i < tests.size(); ++i) {
    bias += std::abs(tests[i].p - 0.5);
    flip += tests[i].flip;
    for (size_t j = 0; j < i; ++j, ++pairs) {
      const double c = std::abs(Correlation(tests[i], tests[j], patches.size()));
      corr += c;
      worst = std::max(worst, c);
    }
  }
  report->mean_abs_bit_bias = bias / static_cast<double>(tests.size());
  report->mean_abs_correlation = corr / static_cast<double>(pairs);
  report->max_abs_correlation = worst;
  report->mean_flip_rate = flip / static_cast<double>(tests.size());
}

std::array<BriefPair, kBriefPairs> LearnPattern(const PatchSet& patches, const PatchSet& twins,
                                                const PatternLearningOptions& options,
                                                PatternLearningReport* report) {
  const std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("PatternLearningOptions: " + why);
  if (patches.size() < 64) throw std::invalid_argument("LearnPattern: at least 64 patches are needed");
  if (twins.size() != patches.size()) throw std::invalid_argument("LearnPattern: one twin per patch");
  const int n = patches.size();
  std::vector<TestBits> candidates;
  for (const BriefPair& pair : DrawCandidates(options)) candidates.push_back(Evaluate(pair, patches, twins));
  // The most stable first among the even enough; the draw order breaks
  // ties, so the result is fixed.
  std::vector<size_t> order;
  for (size_t c = 0; c < candidates.size(); ++c)
    if (std::abs(candidates[c].p - 0.5) <= options.max_bit_bias) order.push_back(c);
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return candidates[a].flip < candidates[b].flip; });
  // Greedy passes: a test joins when it is below the bound with every kept
  // one; a pass that leaves the pattern short raises the bound.
  std::vector<size_t> kept;
  std::vector<uint8_t> taken(candidates.size(), 0);
  double bound = options.start_correlation;
  while (kept.size() < static_cast<size_t>(kBriefPairs) && bound < 1.0) {
    for (size_t c : order) {
      if (kept.size() == static_cast<size_t>(kBriefPairs)) break;
      if (taken[c]) continue;
      bool independent = true;
      for (size_t k : kept) {
        if (std::abs(Correlation(candidates[c], candidates[k], n)) > bound) {
          independent = false;
          break;
        }
      }
      if (!independent) continue;
      kept.push_back(c);
      taken[c] = 1;
    }
    if (kept.size() < static_cast<size_t>(kBriefPairs)) bound += options.correlation_step;
  }
  if (kept.size() < static_cast<size_t>(kBriefPairs))
    throw std::invalid_argument("LearnPattern: fewer than 256 candidate tests within the bias bound");
  std::array<BriefPair, kBriefPairs> pattern{};
  for (size_t i = 0; i < pattern.size(); ++i) pattern[i] = candidates[kept[i]].pair;
  if (report) {
    report->patches = n;
    report->candidates = static_cast<int>(candidates.size());
    report->final_correlation_bound = bound;
    PatternStatistics(pattern, patches, twins, report);
  }
  return pattern;
}

std::string PatternSource(const std::array<BriefPair, kBriefPairs>& pattern) {
  std::string out;
  char line[64];
  for (const BriefPair& p : pattern) {
    std::snprintf(line, sizeof line, "{%d, %d, %d, %d},\n", p.x1, p.y1, p.x2, p.y2);
    out += line;
  }
  return out;
}

}  // namespace mavloc
