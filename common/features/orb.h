// The ORB-like parts around FAST (Rublee et al., "ORB: an efficient
// alternative to SIFT or SURF", ICCV 2011): the Harris corner measure that
// ranks FAST corners, the intensity-centroid orientation, and a steered
// binary descriptor of 256 intensity comparisons in a 31 x 31 patch.
//
// The comparison pattern is this project's own, learned by
// mavloc-learn-pattern (tools/features/pattern_learning.h: tests that split
// keypoint patches evenly, are little correlated with each other and flip
// rarely between a patch and its twin in a perturbed copy of the image)
// from the keypoints of the test photographs, described as tiles describe
// them:
//   mavloc-learn-pattern --out common/features/brief_pattern.inc \
//     tests/data/oxford/boat/img*.png tests/data/oxford/bark/img*.png \
//     tests/data/strecha/Herz-Jesus-P8/images/*.png
// (ctest LearnedPatternIsReproducible reruns it). On the small world's
// oracle pairs it gives 81.0 correct matches per pair against 67.4 for
// pairs drawn from a Gaussian (docs/matcher.md). Both points of every pair
// lie within 13 px of the centre, so a steered pattern stays in the patch.
#pragma once

#include <array>
#include <cstdint>

#include <opencv2/core.hpp>

namespace mavloc {

constexpr int kBriefPairs = 256;
constexpr int kBriefBytes = kBriefPairs / 8;
constexpr int kPatchRadius = 15;  // the 31 x 31 patch

struct BriefPair {
  int8_t x1, y1, x2, y2;
};
// The pattern (common/features/brief_pattern.inc).
const std::array<BriefPair, kBriefPairs>& BriefPattern();
// FNV-1a over the pattern's coordinates: what a tile's descriptors were
// made with (the builder's cache keys on it).
uint64_t BriefPatternHash();

// Harris measure det(M) - k trace(M)^2 of the 3 x 3 Sobel gradients summed
// over the block_size x block_size window centred at (x, y); the gradients
// are scaled so that the value does not depend on block_size or the 8-bit
// range. (x, y) must be at least block_size / 2 + 1 inside the image.
float HarrisResponse(const cv::Mat& image, int x, int y, int block_size = 7, float k = 0.04f);

// The intensity-centroid orientation in degrees [0, 360) of the disc of
// radius kPatchRadius at (x, y) (at least kPatchRadius inside the image).
float CentroidAngleDeg(const cv::Mat& image, int x, int y);

// The descriptor at (x, y) of `smoothed` (at least kPatchRadius + 1 inside)
// with the pattern rotated by angle_deg (0: upright, the image's x axis):
// bit i (byte i / 8, bit i % 8) is set when the first point of pair i is
// darker than the second.
void DescribeBrief(const cv::Mat& smoothed, int x, int y, float angle_deg, uint8_t* out);

}  // namespace mavloc
