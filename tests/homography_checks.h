// Ground-truth checks of image matches against a known homography (a
// planar scene, a warped image, the Oxford sequences' H1toNp): which
// matches land within a few pixels of where the homography sends them.
#pragma once

#include <cmath>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "tools/cli/match_pair.h"

namespace mavloc::testing {

// Distance from (u, v) to h * (x, y), pixels.
inline double TransferError(const Eigen::Matrix3d& h, double x, double y, double u, double v) {
  const Eigen::Vector3d p = h * Eigen::Vector3d(x, y, 1);
  return std::hypot(p.x() / p.z() - u, p.y() / p.z() - v);
}

// Correct = |x_a - H x_b| < tol_px, with H mapping B pixels to A pixels.
inline int CountCorrect(const std::vector<PairMatch>& m, const Eigen::Matrix3d& a_from_b, double tol_px = 3.0) {
  int ok = 0;
  for (const auto& p : m) ok += TransferError(a_from_b, p.xb, p.yb, p.xa, p.ya) < tol_px ? 1 : 0;
  return ok;
}

inline cv::Mat ToCv(const Eigen::Matrix3d& h) {
  cv::Mat m(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = h(r, c);
  return m;
}

}  // namespace mavloc::testing
