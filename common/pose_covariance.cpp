#include "common/pose_covariance.h"

#include <Eigen/Cholesky>
#include <cmath>

#include "common/epnp.h"
#include "common/random.h"

namespace mavloc {

double BodyYawDeg(const Mat3& world_from_cam, const Mat3& body_from_cam) {
  const Vec3 forward = world_from_cam * (body_from_cam.transpose() * Vec3(0, 1, 0));
  return WrapDeg180(RadToDeg(std::atan2(forward.x(), forward.y())));
}

Eigen::Matrix4d EnuYawCovarianceFromPoseCovariance(const Pose& pose, const Mat6& cov,
                                                   const Mat3& body_from_cam) {
  const Vec3 b = body_from_cam.transpose() * Vec3(0, 1, 0);
  const Vec3 f = pose.world_from_cam * b;
  const double h2 = f.x() * f.x() + f.y() * f.y();
  Eigen::Matrix<double, 4, 6> j = Eigen::Matrix<double, 4, 6>::Zero();
  j.block<3, 3>(0, 0).setIdentity();
  if (h2 > 1e-18) {
    const Vec3 dyaw_df = Vec3(f.y(), -f.x(), 0) / h2;
    Mat3 skew_b;
    skew_b << 0, -b.z(), b.y(), b.z(), 0, -b.x(), -b.y(), b.x(), 0;
    j.block<1, 3>(3, 3) = kDegPerRad * dyaw_df.transpose() * (-pose.world_from_cam * skew_b);
  }
  Eigen::Matrix4d out = j * cov * j.transpose();
  return 0.5 * (out + out.transpose());
}

bool MonteCarloCovarianceOptions::Check(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (num_subsets < 1) return fail("num_subsets must be >= 1");
  if (subset_size < 4 || subset_size > kMaxSubsetSize) return fail("subset_size must be in [4, 32]");
  if (min_valid_subsets < 2) return fail("min_valid_subsets must be >= 2");
  if (!(max_position_deviation_m > 0)) return fail("max_position_deviation_m must be > 0");
  if (deadline_check_every < 1) return fail("deadline_check_every must be >= 1");
  if (refine_iterations < 1) return fail("refine_iterations must be >= 1");
  if (!(focal_px > 0)) return fail("focal_px must be > 0");
  return true;
}

EnuYawCovariance MonteCarloEnuYawCovariance(const Vec2* x, const Vec3* X, const int* inliers,
                                            int num_inliers, const Pose& reference,
                                            const MonteCarloCovarianceOptions& o,
                                            std::chrono::steady_clock::time_point deadline,
                                            uint64_t& rng, const Mat3& body_from_cam) {
  EnuYawCovariance out;
  const int k = o.subset_size;
  if (k < 4 || k > MonteCarloCovarianceOptions::kMaxSubsetSize || num_inliers <= k || inliers == nullptr)
    return out;
  const double yaw_ref = BodyYawDeg(reference.world_from_cam, body_from_cam);
  // Sums of deviations from the reference, for a numerically safe covariance.
  Eigen::Vector4d sum = Eigen::Vector4d::Zero();
  Eigen::Matrix4d sum_outer = Eigen::Matrix4d::Zero();
  int subset[MonteCarloCovarianceOptions::kMaxSubsetSize];
  for (int t = 0; t < o.num_subsets; ++t) {
    if (t % o.deadline_check_every == 0 && t > 0 && std::chrono::steady_clock::now() >= deadline) {
      out.deadline_hit = true;
      break;
    }
    ++out.num_subsets_tried;
    for (int a = 0; a < k; ++a) {
      int idx;
      bool dup;
      do {
        idx = inliers[RandomIndex(rng, static_cast<uint32_t>(num_inliers))];
        dup = false;
        for (int b = 0; b < a; ++b) dup |= subset[b] == idx;
      } while (dup);
      subset[a] = idx;
    }
    Pose p = reference;
    if (o.subset_solver == SubsetSolver::kEPnP) {
      CamFromWorld cfw;
      if (!SolveEPnP(x, X, subset, k, &cfw)) continue;
      p = cfw.ToPose();
    } else {
      PoseRefineOptions ro;
      ro.max_iterations = o.refine_iterations;
      ro.focal_px = o.focal_px;
      ro.compute_covariance = false;
      if (!RefinePose(x, X, subset, k, ro, &p).success) continue;
    }
    const Vec3 dpos = p.position - reference.position;
    if (!dpos.allFinite() || dpos.norm() > o.max_position_deviation_m) continue;
    const double dyaw = WrapDeg180(BodyYawDeg(p.world_from_cam, body_from_cam) - yaw_ref);
    const Eigen::Vector4d d(dpos.x(), dpos.y(), dpos.z(), dyaw);
    sum += d;
    sum_outer.noalias() += d * d.transpose();
    ++out.num_valid_subsets;
  }
  const int m = out.num_valid_subsets;
  if (m >= 2) {
    out.covariance = (sum_outer - sum * sum.transpose() / m) / (m - 1);
    if (o.scale_to_full_set) {
      // spread = var_k - var_n with var_k = f_k var_1 / k, var_n = var_1 / n
      // and f_k = 2k / (2k - 7) (see header) => var_n = spread k / (n f_k - k).
      const double f_k = 2.0 * k / (2.0 * k - 7.0);
      const double denom = num_inliers * f_k - k;
      out.covariance *= denom > 0 ? k / denom : 1.0;
    }
  }
  out.valid = m >= o.min_valid_subsets && out.covariance.allFinite();
  return out;
}

bool InsidePositionEllipsoid95(const Vec3& e, const Eigen::Matrix4d& cov) {
  const Mat3 c = cov.topLeftCorner<3, 3>();
  Eigen::LDLT<Mat3> ldlt(c);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0)) return false;
  return e.dot(ldlt.solve(e)) <= 7.815;
}

}  // namespace mavloc
