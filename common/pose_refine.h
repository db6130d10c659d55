// Camera pose refinement: Levenberg-Marquardt on the reprojection error in
// pixels, with an optional robust loss and the analytic 6x6 pose covariance.
//
// Residual of correspondence i, in pixels:
//   r_i = focal_px * (pi(q_i) - x_i),  q_i = R_world_from_cam^T (X_i - C),
// pi(q) = (q.x/q.z, q.y/q.z), x_i the normalised undistorted image point.
// Tangent space (6): delta = (dC, omega), applied as
//   C <- C + dC (world frame, metres),  R_world_from_cam <- R_world_from_cam Exp(omega)
// (omega in the camera frame, radians): the SO(3) local parametrisation.
// Analytic Jacobian: dr/dq = focal [[1/z, 0, -x/z^2], [0, 1/z, -y/z^2]],
// dq/dC = -R^T, dq/domega = [q]_x.
//
// Robust losses act by iteratively reweighted least squares: the cost is
// sum rho(|r_i|^2) and each residual is weighted by rho'(|r_i|^2).
// Huber: rho(s) = s for s <= k^2, 2 k sqrt(s) - k^2 beyond; Cauchy:
// rho(s) = k^2 log(1 + s / k^2).
//
// Covariance (Gauss-Newton approximation at the optimum):
//   Sigma = sigma_px^2 (J^T W J)^-1 over delta = (dC, omega),
// with sigma_px given, or estimated as sum w r^2 / (2n - 6).
// No heap allocation: J^T W J and J^T W r are accumulated point by point.
#pragma once

#include <Eigen/Core>
#include <string>

#include "common/rotation.h"

namespace mavloc {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

enum class RobustLoss { kTrivial, kHuber, kCauchy };

struct PoseRefineOptions {
  int max_iterations = 10;
  double focal_px = 1.0;  // scales normalised residuals into pixels
  RobustLoss loss = RobustLoss::kTrivial;
  double loss_scale_px = 2.0;  // k of Huber / Cauchy, pixels
  double sigma_px = 0.0;       // pixel noise for the covariance; <= 0: estimate
  double step_tolerance = 1e-10;  // stop when |delta| (m, rad) falls below
  bool compute_covariance = true;  // off inside RANSAC's local optimisation
  // Returns false and says why when an option is out of range.
  bool Check(std::string* why) const;
};

struct PoseRefineResult {
  bool success = false;       // enough points and a finite pose
  int iterations = 0;
  int num_points = 0;
  double initial_cost = 0;    // sum rho(|r|^2), px^2
  double final_cost = 0;
  double rms_px = 0;          // RMS of the unweighted residuals at the end
  double sigma_px = 0;        // the sigma used for the covariance
  bool covariance_valid = false;
  Mat6 covariance = Mat6::Zero();  // over (dC m, omega rad); see above
};

// Exp map of SO(3) (Rodrigues), exact also for tiny angles.
Mat3 So3Exp(const Vec3& omega);

// The pose moved by delta = (dC, omega) as in the header comment.
Pose RetractPose(const Pose& world_from_cam, const Vec6& delta);

// Pixel residual and its 2x6 Jacobian (nullable) w.r.t. delta. Returns false
// when the point is not in front of the camera (residual left unset).
bool ReprojectionResidual(const Pose& world_from_cam, const Vec2& point_normalized,
                          const Vec3& point_world, double focal_px, Vec2* residual_px,
                          Eigen::Matrix<double, 2, 6>* jacobian);

// Refines *world_from_cam in place over correspondences indices[0..n) (all
// 0..n-1 if indices is null). Needs n >= 3 for a step and n >= 4 for the
// covariance. Points behind the camera are skipped. Never throws.
PoseRefineResult RefinePose(const Vec2* points_normalized, const Vec3* points_world,
                            const int* indices, int n, const PoseRefineOptions& options,
                            Pose* world_from_cam);

}  // namespace mavloc
