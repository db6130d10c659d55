// Robust camera pose from 2D-3D matches with many outliers: LO-RANSAC
// (ransac.h) over P3P (p3p.h) or EPnP on 4 points (epnp.h), local
// optimisation by EPnP + Levenberg-Marquardt on the inliers (pose_refine.h),
// the analytic (E, N, U, yaw) covariance of the final fix and, on request,
// the Monte Carlo one (pose_covariance.h).
//
// Built for the per-frame runtime path: an AbsolutePoseEstimator is made once
// with the largest number of correspondences it will see; Estimate() then
// does no heap allocation, never throws, checks the deadline, and returns the
// same result bit for bit for the same input and RNG state.
//
// Inputs: normalised undistorted image points (x/z, y/z); a unit bearing b
// with b.z > 0 is the same as (b.x/b.z, b.y/b.z). World points in a local
// metric world frame (doubles); they are re-centred internally, so large
// absolute coordinates do not cost precision in the solvers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/p3p.h"
#include "common/pose_covariance.h"
#include "common/pose_refine.h"
#include "common/ransac.h"

namespace mavloc {

enum class MinimalSolver { kP3P, kEPnP4 };

struct AbsolutePoseOptions {
  double max_reprojection_error_px = 2.0;  // inlier threshold
  double focal_px = 558.0;                 // converts normalised residuals to pixels
  MinimalSolver minimal_solver = MinimalSolver::kP3P;
  RansacOptions ransac;                    // ransac.max_error is overwritten by the px threshold
  int lo_refine_iterations = 5;            // LM iterations inside the local optimisation
  // Local optimisation (and RANSAC's polish) on at most this many inliers,
  // an evenly strided subset; the final refit always uses all, so it decides
  // the accuracy. 0: all. 256 (the runtime's fixes have up to ~540 inliers):
  // the solver table's 2000 points / 0% outliers 1.9 ms against 5.2 ms for
  // all at the same median error; 128 moved a tracked drift of zurich
  // flight_00 across 0.5 m.
  int lo_max_points = 256;
  int final_refine_iterations = 10;        // LM iterations on the final inliers
  // RANSAC's final polish (RansacOptions::final_polish_rounds) for the
  // pose: refit on the refitted model's inliers while it helps. 4 against 1:
  // zurich's six flights +3 points at (0.5 m, 5 deg), same gross rate. The
  // five-point VO keeps 1: polishing it changes its planar-twin choices and
  // the tracker diverges in zurich flight_04.
  int polish_rounds = 4;
  // The final refit's points, from the noise: a fixed threshold near the
  // noise (2 px for 1 px noise keeps 86% of the inliers) cuts off exactly
  // the residuals that disagree with the RANSAC pose, and the refit stays
  // where it started. So sigma is estimated from the residuals under the
  // threshold (TruncatedRayleighSigma) and the refit takes every point
  // within max(threshold, final_inlier_sigmas * sigma) (3.5: 99.8% of 2D
  // Gaussian residuals), then selects again around the refitted pose and
  // refits, final_refit_rounds more times. 0: the RANSAC inliers, refit
  // once. 3.5 against 0: the solver table's 100 points / 80% outliers 1.01x
  // USAC's position error against 1.46x; zurich's six flights +2 points at
  // (0.5 m, 5 deg).
  double final_inlier_sigmas = 3.5;
  int final_refit_rounds = 3;
  // Pixel noise for the analytic covariance; <= 0: estimated from residuals.
  double sigma_px = 1.0;
  Mat3 body_from_cam = BodyFromCamDefault();  // for the yaw of the covariance

  bool Check(std::string* why) const;
};

struct AbsolutePoseResult {
  bool success = false;
  RansacTermination termination = RansacTermination::kDegenerate;
  int iterations = 0;
  int num_inliers = 0;
  Pose world_from_cam;          // valid when success
  double rms_px = 0;            // RMS reprojection error over the inliers
  bool covariance_valid = false;
  Mat6 pose_covariance = Mat6::Zero();                        // over (dC m, omega rad)
  Eigen::Matrix4d enu_yaw_covariance = Eigen::Matrix4d::Zero();  // analytic, (E,N,U m, yaw deg)
};

// sigma of isotropic 2D Gaussian residuals from the mean of |r|^2 over the
// residuals below the threshold (|r|^2 < threshold_sq): the truncated
// Rayleigh distribution's moment, solved for sigma. 0 if mean_sq <= 0.
double TruncatedRayleighSigma(double mean_sq, double threshold_sq);

class AbsolutePoseEstimator {
 public:
  // Allocates every buffer for up to max_correspondences matches.
  explicit AbsolutePoseEstimator(int max_correspondences);

  int capacity() const { return capacity_; }

  // points_normalized[i] <-> points_world[i], i < n. match_scores (nullable,
  // higher = better) orders the sampling when options.ransac.
  // progressive_sampling is set. inlier_mask (caller-owned, n entries)
  // receives 1 for inliers. options must pass Check() (not re-checked here
  // beyond what keeps the call safe).
  AbsolutePoseResult Estimate(const Vec2* points_normalized, const Vec3* points_world, int n,
                              const float* match_scores, const AbsolutePoseOptions& options,
                              SteadyTime deadline, uint64_t& rng, uint8_t* inlier_mask);

  // Monte Carlo covariance of the last successful Estimate() over its
  // inliers. Invalid (valid = false) if there was none.
  EnuYawCovariance MonteCarloCovariance(const MonteCarloCovarianceOptions& options, SteadyTime deadline,
                                        uint64_t& rng) const;

 private:
  int capacity_;
  // Working copies in sampling order, world points re-centred on origin_.
  std::vector<Vec2> x_;
  std::vector<Vec3> X_;
  std::vector<Vec3> bearings_;
  std::vector<int> order_;          // working index -> caller index
  std::vector<int> index_buffer_;
  std::vector<int> inliers_;        // working indices of the last inliers
  std::vector<uint8_t> mask_;
  std::vector<int> lo_subset_;      // scratch of the local optimisation's subset
  int num_inliers_ = 0;
  Vec3 origin_ = Vec3::Zero();
  Pose last_pose_local_;
  Mat3 last_body_from_cam_ = BodyFromCamDefault();
  bool last_ok_ = false;
};

}  // namespace mavloc
