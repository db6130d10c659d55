// Learning the descriptor's comparison pattern (common/features/orb.h)
// after ORB's rBRIEF (Rublee et al., ICCV 2011, section 4.3): from a large
// set of candidate point pairs in the patch, keep each test that is little
// correlated with every test already kept, so that the bits carry different
// information. ORB takes the candidates in the order of how evenly their
// bit splits the keypoint patches; here each patch has a twin, the same
// scene point in a synthetically perturbed copy of its image (a small
// homography, a change of gain and offset, noise), and the candidates whose
// bit is even enough are taken in the order of how rarely it differs
// between twins. No labelled matches of any world are used. On small (20
// runtime seeds, docs/runtime.md) the stability order gives recall@(0.5 m,
// 5 deg) 82.0% against 80.4% for ORB's order.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/features/orb.h"

namespace mavloc {

// The 31 x 31 smoothed patches around keypoints, as the descriptor sees them.
class PatchSet {
 public:
  static constexpr int kSide = 2 * kPatchRadius + 1;
  // The patch of `smoothed` centred at (x, y), at least kPatchRadius inside.
  void Add(const cv::Mat& smoothed, int x, int y);
  int size() const { return static_cast<int>(pixels_.size() / (kSide * kSide)); }
  // Pixel (u, v) of patch i, u and v in [-kPatchRadius, kPatchRadius].
  uint8_t At(int i, int u, int v) const {
    return pixels_[static_cast<size_t>(i) * kSide * kSide + static_cast<size_t>((v + kPatchRadius) * kSide + u + kPatchRadius)];
  }

 private:
  std::vector<uint8_t> pixels_;
};

struct PatternLearningOptions {
  int candidates = 30000;       // candidate pairs drawn, [kBriefPairs, 250000]
  int point_radius = 13;        // [1, kPatchRadius] px: both points within it (room to steer)
  // [1, 2 point_radius] px: the two points at least this far apart along x
  // or y (Chebyshev distance). Neighbouring pixels of the smoothed patch
  // compare nearly at random in flat regions: such a test has the ideal
  // even split and no correlation, yet flips under any noise. ORB's
  // non-overlapping 5 x 5 sub-windows exclude them the same way.
  int min_separation_px = 5;
  uint64_t seed = 20140531;     // of the candidate draw
  double start_correlation = 0.2;  // (0, 1): first bound on |correlation| with the kept tests
  double correlation_step = 0.02;  // (0, 1): by how much the bound rises when too few were kept
  double max_bit_bias = 0.15;   // (0, 0.5]: a test whose P(bit) is further from 0.5 is not considered

  // Empty if valid, else the reason.
  std::string Check() const;
};

struct PatternLearningReport {
  int patches = 0;
  int candidates = 0;
  double final_correlation_bound = 0;
  double mean_abs_bit_bias = 0;     // mean over the kept tests of |P(bit) - 0.5|
  double mean_abs_correlation = 0;  // mean over pairs of kept tests of |correlation|
  double max_abs_correlation = 0;   // the largest, <= final_correlation_bound
  double mean_flip_rate = 0;        // mean over the kept tests of P(bit differs between twins)
};

// The statistics of a pattern over patches and their twins (the report's
// last four fields).
void PatternStatistics(const std::array<BriefPair, kBriefPairs>& pattern, const PatchSet& patches,
                       const PatchSet& twins, PatternLearningReport* report);

// The learned pattern: kBriefPairs tests, in the order they were kept (the
// most stable first). twins[i] is patches[i] seen in the perturbed image.
// Throws std::invalid_argument if the options are invalid, the sets differ
// in size or there are fewer than 64 patches.
std::array<BriefPair, kBriefPairs> LearnPattern(const PatchSet& patches, const PatchSet& twins,
                                                const PatternLearningOptions& options,
                                                PatternLearningReport* report = nullptr);

// The pattern as C++ source: the initializer list of
// common/features/brief_pattern.inc, one pair per line.
std::string PatternSource(const std::array<BriefPair, kBriefPairs>& pattern);

}  // namespace mavloc
