// Tests of the comparison-pattern learning (tools/features/pattern_learning)
// on seeded synthetic patches and twins: a learned pattern keeps its
// promises (inside the disc, points apart, no test twice, every pair of its
// tests within the correlation bound it reports), prefers the tests that
// the twins' difference does not touch, its bits are less correlated than
// those of tests drawn at random, and it is fixed by its inputs and seed;
// bad options and inputs are refused.
// Replay a failure with MAVLOC_TEST_SEED=<seed>.
#include <cmath>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <tuple>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "common/random.h"
#include "tools/features/pattern_learning.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

constexpr uint64_t kSeed = 20140531;

// Patches of smooth random texture of a contrast from nearly flat to
// strong, and twins: the same patch with noise of sigma `noise` grey levels
// added to its left half (u < 0) only. A test with both points in the right
// half never flips between twins, one that reaches into the left half often.
void MakeTwins(uint64_t seed, int count, double noise, PatchSet* patches, PatchSet* twins) {
  uint64_t rng = seed;
  const int side = PatchSet::kSide + 2;
  for (int i = 0; i < count; ++i) {
    cv::Mat texture(side, side, CV_32F);
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x) texture.at<float>(y, x) = static_cast<float>(RandomUniform(rng, 0, 255));
    cv::GaussianBlur(texture, texture, cv::Size(0, 0), RandomUniform(rng, 1.0, 3.0));
    cv::Scalar mean, sd;
    cv::meanStdDev(texture, mean, sd);
    const double contrast = RandomUniform(rng, 2.0, 50.0) / std::max(sd[0], 1e-6);
    cv::Mat a(side, side, CV_8U), b(side, side, CV_8U);
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x) {
        const double v = 128 + contrast * (texture.at<float>(y, x) - mean[0]);
        a.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(v);
        b.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(x < side / 2 ? v + noise * RandomGaussian(rng) : v);
      }
    patches->Add(a, side / 2, side / 2);
    twins->Add(b, side / 2, side / 2);
  }
}

// A pattern of candidate tests drawn uniformly (the same disc and spacing).
std::array<BriefPair, kBriefPairs> RandomPattern(uint64_t seed, const PatternLearningOptions& o) {
  std::array<BriefPair, kBriefPairs> p{};
  uint64_t rng = seed;
  const int r = o.point_radius;
  for (BriefPair& q : p) {
    for (;;) {
      const int x1 = static_cast<int>(RandomIndex(rng, 2 * r + 1)) - r, y1 = static_cast<int>(RandomIndex(rng, 2 * r + 1)) - r;
      const int x2 = static_cast<int>(RandomIndex(rng, 2 * r + 1)) - r, y2 = static_cast<int>(RandomIndex(rng, 2 * r + 1)) - r;
      if (x1 * x1 + y1 * y1 > r * r || x2 * x2 + y2 * y2 > r * r) continue;
      if (std::max(std::abs(x1 - x2), std::abs(y1 - y2)) < o.min_separation_px) continue;
      q = {static_cast<int8_t>(x1), static_cast<int8_t>(y1), static_cast<int8_t>(x2), static_cast<int8_t>(y2)};
      break;
    }
  }
  return p;
}

TEST(PatternLearning, KeepsItsBoundsPrefersStableTestsAndDecorrelatesTheBits) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  PatchSet patches, twins;
  MakeTwins(seed, 3000, 10.0, &patches, &twins);
  PatternLearningOptions o;
  o.candidates = 8000;
  o.seed = seed;
  PatternLearningReport report;
  const auto pattern = LearnPattern(patches, twins, o, &report);
  EXPECT_EQ(report.patches, 3000);
  EXPECT_EQ(report.candidates, 8000);

  std::set<std::tuple<int, int, int, int>> seen;
  for (const BriefPair& q : pattern) {
    EXPECT_LE(q.x1 * q.x1 + q.y1 * q.y1, o.point_radius * o.point_radius);
    EXPECT_LE(q.x2 * q.x2 + q.y2 * q.y2, o.point_radius * o.point_radius);
    EXPECT_GE(std::max(std::abs(q.x1 - q.x2), std::abs(q.y1 - q.y2)), o.min_separation_px);
    EXPECT_TRUE(seen.insert({q.x1, q.y1, q.x2, q.y2}).second) << "a test kept twice";
  }
  // The guarantee of the greedy selection, recomputed from the patches.
  EXPECT_GE(report.final_correlation_bound, o.start_correlation);
  EXPECT_LT(report.final_correlation_bound, 1.0);
  EXPECT_LE(report.max_abs_correlation, report.final_correlation_bound + 1e-9);

  // Kept in the order of stability: the first tests have both points in the
  // undisturbed right half (they never flip; in a random pattern about a
  // quarter of the tests do, so ten in a row by chance is one in 10^5). How
  // many come first depends on the correlation bound, which tests sharing a
  // point or neighbouring points exceed.
  int leading_right = 0;
  while (leading_right < kBriefPairs && pattern[static_cast<size_t>(leading_right)].x1 >= 0 &&
         pattern[static_cast<size_t>(leading_right)].x2 >= 0)
    ++leading_right;
  EXPECT_GE(leading_right, 10);

  PatternLearningReport random;
  PatternStatistics(RandomPattern(seed + 1, o), patches, twins, &random);
  SCOPED_TRACE(::testing::Message() << "learned: bias " << report.mean_abs_bit_bias << " corr "
                                    << report.mean_abs_correlation << " max " << report.max_abs_correlation
                                    << " flip " << report.mean_flip_rate << "; random: bias "
                                    << random.mean_abs_bit_bias << " corr " << random.mean_abs_correlation << " max "
                                    << random.max_abs_correlation << " flip " << random.mean_flip_rate);
  EXPECT_LT(report.mean_abs_correlation, random.mean_abs_correlation);
  EXPECT_LE(report.mean_abs_bit_bias, o.max_bit_bias);
}

// The same inputs give the same pattern (the tile format depends on it);
// another candidate draw gives another.
TEST(PatternLearning, DeterministicForItsSeed) {
  PatchSet patches, twins;
  MakeTwins(kSeed, 500, 10.0, &patches, &twins);
  PatternLearningOptions o;
  o.candidates = 2000;
  const auto a = LearnPattern(patches, twins, o);
  const auto b = LearnPattern(patches, twins, o);
  EXPECT_EQ(PatternSource(a), PatternSource(b));
  o.seed += 1;
  EXPECT_NE(PatternSource(LearnPattern(patches, twins, o)), PatternSource(a));
}

TEST(PatternLearning, BadOptionsAndInputsAreRefused) {
  PatternLearningOptions o;
  EXPECT_TRUE(o.Check().empty());
  auto refused = [](auto change) {
    PatternLearningOptions bad;
    change(bad);
    return !bad.Check().empty();
  };
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.candidates = 100; }));
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.point_radius = 16; }));
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.min_separation_px = 0; }));
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.start_correlation = 0; }));
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.correlation_step = 1; }));
  EXPECT_TRUE(refused([](PatternLearningOptions& b) { b.max_bit_bias = 0.6; }));
  PatchSet few, few_twins, more, more_twins;
  MakeTwins(kSeed, 10, 10.0, &few, &few_twins);
  EXPECT_THROW(LearnPattern(few, few_twins, o), std::invalid_argument);
  MakeTwins(kSeed, 100, 10.0, &more, &more_twins);
  EXPECT_THROW(LearnPattern(more, few_twins, o), std::invalid_argument);
  // Flat patches: every test's bit is always 0, none within the bias bound.
  PatchSet flat;
  const cv::Mat grey(PatchSet::kSide, PatchSet::kSide, CV_8U, cv::Scalar(100));
  for (int i = 0; i < 100; ++i) flat.Add(grey, kPatchRadius, kPatchRadius);
  EXPECT_THROW(LearnPattern(flat, flat, o), std::invalid_argument);
}

}  // namespace
}  // namespace mavloc
