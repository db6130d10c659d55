// Uncertainty of a camera fix as the 4x4 covariance of (E, N, U, yaw), the
// quantity poses.csv reports (docs/dataset.md#poses): metres and degrees.
//
// Two estimates:
//  - Analytic: the 6x6 Gauss-Newton covariance of the refinement (see
//    pose_refine.h, tangent (dC, omega)) propagated to position and body
//    yaw by the first-order Jacobian. yaw = atan2(f_E, f_N) with f the
//    body's forward axis in the world, f = R_world_from_cam * b,
//    b = R_body_from_cam^T (0, 1, 0); under R <- R Exp(omega),
//    df/domega = -R [b]_x, dyaw/df = (f_N, -f_E, 0) / (f_E^2 + f_N^2).
//  - Monte Carlo (as the seed thesis did): EPnP on many random subsets of the
//    inliers, sample covariance of the camera positions and yaws. The spread
//    of k-point solutions is that of a k-point fix, larger than that of the
//    n-inlier fix. With scale_to_full_set it is rescaled to the n-point fix
//    in the spirit of subsampling (D. Politis, J. Romano, "Large sample
//    confidence regions based on subsamples under minimal assumptions",
//    Ann. Statist. 22(4), 1994): the spread of subset solutions around the
//    full one is var_k - var_n, with var_n = var_1 / n and, for so few
//    points, var_k = f_k var_1 / k, f_k = 2k / (2k - 7) the mean of an
//    inverse Wishart matrix (E[W^-1] = (E W)^-1 m / (m - p - 1) for m = 2k
//    residual rows and p = 6 pose parameters; a heuristic, rows are not
//    Gaussian). Hence var_n = spread * k / (n f_k - k). Measured coverage:
//    docs/pose_solvers.md.
// Both are allocation-free and deterministic; the Monte Carlo one reads the
// clock every few subsets and stops at the deadline with what it has.
#pragma once

#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <string>

#include "common/pose_refine.h"
#include "common/rotation.h"

namespace mavloc {

// Yaw of the body (docs/dataset.md#frames-and-conventions: clockwise from grid North), degrees in
// (-180, 180], from the camera rotation and the camera mounting.
double BodyYawDeg(const Mat3& world_from_cam, const Mat3& body_from_cam = BodyFromCamDefault());

// The analytic (E, N, U, yaw) covariance [m^2, m deg, deg^2] from the
// refinement's 6x6 covariance over (dC, omega).
Eigen::Matrix4d EnuYawCovarianceFromPoseCovariance(const Pose& world_from_cam, const Mat6& covariance,
                                                   const Mat3& body_from_cam = BodyFromCamDefault());

// How each subset is solved: kEPnP as the seed did (EPnP from scratch), or
// kRefineFromReference: Levenberg-Marquardt on the subset started at the
// reference fix, i.e. the subset's least-squares pose (cheaper, and the
// quantity whose spread the k / (n - k) scaling is derived for).
enum class SubsetSolver { kEPnP, kRefineFromReference };

struct MonteCarloCovarianceOptions {
  SubsetSolver subset_solver = SubsetSolver::kRefineFromReference;
  int refine_iterations = 3;    // LM iterations of kRefineFromReference
  double focal_px = 558.0;      // pixel scale of the LM (only conditions it)
  int num_subsets = 1000;
  int subset_size = 8;          // 4 (minimal for EPnP) .. kMaxSubsetSize
  int min_valid_subsets = 20;   // fewer valid solutions: not trusted
  bool scale_to_full_set = true;   // rescale to the n-inlier fix, see header
  double max_position_deviation_m = 100;  // a subset solution further off is invalid
  int deadline_check_every = 16;
  static constexpr int kMaxSubsetSize = 32;
  bool Check(std::string* why) const;
};

struct EnuYawCovariance {
  bool valid = false;          // at least min_valid_subsets valid solutions
  bool deadline_hit = false;
  int num_subsets_tried = 0;
  int num_valid_subsets = 0;
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();  // (E, N, U, yaw)
};

// Monte Carlo covariance around `reference` (the fix from all inliers) from
// subsets of correspondences inliers[0..num_inliers). Needs num_inliers >
// subset_size. Never throws.
EnuYawCovariance MonteCarloEnuYawCovariance(const Vec2* points_normalized, const Vec3* points_world,
                                            const int* inliers, int num_inliers, const Pose& reference,
                                            const MonteCarloCovarianceOptions& options,
                                            std::chrono::steady_clock::time_point deadline,
                                            uint64_t& rng,
                                            const Mat3& body_from_cam = BodyFromCamDefault());

// Share of the 95% ellipsoid test: d^T Sigma^-1 d <= 7.815 (chi-square,
// 3 dof) for the position error d and the 3x3 position block of Sigma.
bool InsidePositionEllipsoid95(const Vec3& position_error, const Eigen::Matrix4d& enu_yaw_covariance);

}  // namespace mavloc
