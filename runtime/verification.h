// Verification of the matches between a frame and ONE cutout: removes the
// wrong matches that repetitive facades (window grids) produce, before the
// pooled PnP RANSAC (the final filter, in the pose stage).
//
// Two stages, both allocation-free after construction:
//  1. Neighbourhood consistency, after "Locality Preserving Matching"
//     (Ma, Zhao, Jiang, Zhou, Guo, IJCV 2019): a correct match keeps its
//     neighbourhood, i.e. several of its K nearest matches in image A are
//     also among its K nearest matches in image B. A match to the window one
//     period over has the right descriptor but the wrong neighbours. Needs no
//     keypoint scale or angle, so it survives view simulation (whose
//     keypoints keep the scale of their simulated view) and strong affine
//     change; run twice, the second pass on the survivors of the first.
//  2. A homography RANSAC with local optimisation (normalised 4-point DLT,
//     Hartley & Zisserman ch. 4; the project's LO-RANSAC, common/ransac.h):
//     keeps the largest planar-consistent set. A cutout showing several
//     facades is only piecewise planar: use a loose threshold there (the PnP
//     RANSAC after it is exact) or switch the stage off.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/ransac.h"

namespace mavloc {

struct PointMatch {
  float xa = 0, ya = 0;  // pixel in image A (the frame)
  float xb = 0, yb = 0;  // pixel in image B (the cutout)
};

struct VerificationOptions {
  bool neighbourhood_check = true;
  int neighbours = 10;              // K of the nearest-neighbour sets
  int min_shared_first = 2;         // pass 1: keep if >= this many of K neighbours are shared
  int min_shared_second = 3;        // pass 2 (on the survivors of pass 1)
  int min_matches_for_neighbourhood = 15;  // fewer matches: too sparse to judge, stage skipped
  bool homography_check = true;
  double homography_threshold_px = 3.0;  // transfer error in image B
  int ransac_max_iterations = 2000;
  double ransac_confidence = 0.999;
  int min_inliers = 8;              // fewer: no homography, nothing kept
  uint64_t seed = 0x9e3779b97f4a7c15ull;  // RANSAC sampling; the same seed gives the same result
  int max_matches = 8192;           // capacity, fixed at construction
  std::string Check() const;        // empty if valid, else the reason
};

enum class VerifyStatus : uint8_t {
  kOk = 0,
  kTooFew,      // fewer than min_inliers survived: nothing kept
  kOverBudget,  // the deadline passed: nothing kept
  kBadInput,    // more matches than the capacity
};
const char* VerifyStatusName(VerifyStatus status);

struct VerifyReport {
  VerifyStatus status = VerifyStatus::kOk;
  int input = 0;
  int after_neighbourhood = 0;
  int kept = 0;
  int ransac_iterations = 0;
  bool has_homography = false;
  Eigen::Matrix3d b_from_a = Eigen::Matrix3d::Identity();  // x_b ~ H x_a, if has_homography
};

class Verifier {
 public:
  explicit Verifier(const VerificationOptions& options);  // throws std::invalid_argument if !Check().empty()
  const VerificationOptions& options() const { return options_; }

  // keep[i] is set to 1 for the matches that pass, 0 otherwise.
  VerifyReport Verify(const PointMatch* matches, int count, uint8_t* keep,
                      std::chrono::steady_clock::time_point deadline =
                          std::chrono::steady_clock::time_point::max());

 private:
  // Marks alive[i] = 0 for matches sharing fewer than min_shared neighbours.
  void NeighbourhoodPass(const PointMatch* matches, int count, int min_shared);
  // Homography RANSAC over the alive matches; false on deadline.
  bool HomographyRansac(const PointMatch* matches, int count, VerifyReport* report,
                        std::chrono::steady_clock::time_point deadline);

  VerificationOptions options_;
  std::vector<int32_t> alive_index_;   // indices of alive matches
  std::vector<uint8_t> alive_;
  std::vector<uint8_t> next_alive_;
  std::vector<int32_t> neighbours_a_;  // max_matches * K
  std::vector<int32_t> neighbours_b_;
  std::vector<float> neighbour_dist_;  // K scratch
  std::vector<uint8_t> inlier_;        // RANSAC's inlier mask over the alive matches
  std::vector<int> ransac_index_;      // RANSAC's index scratch
  RansacOptions ransac_options_;
};

}  // namespace mavloc
