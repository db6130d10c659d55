#include "common/absolute_pose.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "common/epnp.h"

namespace mavloc {
namespace {

struct PoseData {
  const Vec2* x;
  const Vec3* X;
  const Vec3* bearings;
  int n;
  double focal_px;
  double threshold_sq_px;
  int lo_iterations;
  int lo_max_points;  // local optimisation on at most this many inliers; 0: all
  int* lo_subset;     // scratch for the subset, NumData() entries
};

// The RANSAC estimator (ransac.h concept) for a camera pose; errors in px^2.
template <MinimalSolver kSolver>
struct PoseEstimator {
  using Model = CamFromWorld;
  static constexpr int kSampleSize = kSolver == MinimalSolver::kP3P ? 3 : 4;
  static constexpr int kMaxModels = kSolver == MinimalSolver::kP3P ? kP3PMaxSolutions : 1;

  PoseData d;

  int NumData() const { return d.n; }

  int SolveMinimal(const int* sample, Model* models) const {
    if constexpr (kSolver == MinimalSolver::kP3P) {
      const std::array<Vec3, 3> y{d.bearings[sample[0]], d.bearings[sample[1]], d.bearings[sample[2]]};
      const std::array<Vec3, 3> X{d.X[sample[0]], d.X[sample[1]], d.X[sample[2]]};
      P3PSolutions sols;
      const int count = SolveP3P(y, X, &sols);
      for (int k = 0; k < count; ++k) models[k] = sols[k];
      return count;
    } else {
      return SolveEPnP(d.x, d.X, sample, 4, &models[0]) ? 1 : 0;
    }
  }

  double SquaredError(const Model& m, int i) const {
    const Vec3 p = m.rotation * d.X[i] + m.translation;
    if (!(p.z() > 0)) return std::numeric_limits<double>::infinity();
    const double iz = 1.0 / p.z();
    const double ex = p.x() * iz - d.x[i].x(), ey = p.y() * iz - d.x[i].y();
    return d.focal_px * d.focal_px * (ex * ex + ey * ey);
  }

  double TruncatedCost(const Model& m, const int* idx, int k) const {
    double c = 0;
    for (int j = 0; j < k; ++j) c += std::min(SquaredError(m, idx[j]), d.threshold_sq_px);
    return c;
  }

  // Local optimisation: EPnP on the inliers (kept if it fits them better),
  // then a few Levenberg-Marquardt steps. Above lo_max_points inliers an
  // evenly strided subset of them stands in: the refit only has to bring
  // the model into the inliers' basin (consider() then scores it on all
  // data, and the final refit uses every inlier), and at 2000 points the
  // full-set EPnP + LM of every step was most of the solver's time.
  bool Refine(const int* inliers, int k, Model* m) const {
    if (d.lo_max_points > 0 && k > d.lo_max_points) {
      const int64_t all = k;
      for (int j = 0; j < d.lo_max_points; ++j) d.lo_subset[j] = inliers[all * j / d.lo_max_points];
      inliers = d.lo_subset;
      k = d.lo_max_points;
    }
    if (k >= 6) {
      CamFromWorld e;
      if (SolveEPnP(d.x, d.X, inliers, k, &e) && TruncatedCost(e, inliers, k) < TruncatedCost(*m, inliers, k))
        *m = e;
    }
    PoseRefineOptions ro;
    ro.max_iterations = d.lo_iterations;
    ro.focal_px = d.focal_px;
    ro.compute_covariance = false;
    Pose pose = m->ToPose();
    const PoseRefineResult r = RefinePose(d.x, d.X, inliers, k, ro, &pose);
    if (!r.success) return false;
    *m = CamFromWorld::FromPose(pose);
    return true;
  }
};

template <MinimalSolver kSolver>
RansacReport<CamFromWorld> RunRansac(const PoseData& d, const RansacOptions& ro, SteadyTime deadline,
                                     uint64_t& rng, int* index_buffer, uint8_t* mask) {
  PoseEstimator<kSolver> est{d};
  return Ransac(est, ro, deadline, rng, index_buffer, mask);
}

}  // namespace

double TruncatedRayleighSigma(double mean_sq, double threshold_sq) {
  if (!(mean_sq > 0) || !(threshold_sq > 0)) return 0;
  // Residuals spread evenly over the disc have mean t^2 / 2 (sigma -> inf):
  // near it the data say nothing, so the estimate stays finite.
  mean_sq = std::min(mean_sq, 0.45 * threshold_sq);
  // E[r^2 | r < t] = 2 s^2 - t^2 e^-a / (1 - e^-a), a = t^2 / (2 s^2):
  // the fixed point below converges from below (the tail term grows with s).
  double s2 = 0.5 * mean_sq;
  for (int it = 0; it < 60; ++it) {
    const double a = threshold_sq / (2 * s2);
    const double tail = a > 50 ? 0.0 : threshold_sq * std::exp(-a) / -std::expm1(-a);
    s2 = 0.5 * (mean_sq + tail);
  }
  return std::sqrt(s2);
}

bool AbsolutePoseOptions::Check(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (!(max_reprojection_error_px > 0)) return fail("max_reprojection_error_px must be > 0");
  if (!(focal_px > 0)) return fail("focal_px must be > 0");
  if (lo_refine_iterations < 0 || final_refine_iterations < 0) return fail("refine iterations must be >= 0");
  if (polish_rounds < 0) return fail("polish_rounds must be >= 0");
  if (lo_max_points != 0 && lo_max_points < 6) return fail("lo_max_points must be 0 (all) or >= 6");
  if (!(final_inlier_sigmas >= 0) || !std::isfinite(final_inlier_sigmas)) return fail("final_inlier_sigmas must be >= 0");
  if (final_refit_rounds < 0) return fail("final_refit_rounds must be >= 0");
  if (!std::isfinite(sigma_px)) return fail("sigma_px must be finite");
  if (!body_from_cam.allFinite()) return fail("body_from_cam must be finite");
  RansacOptions r = ransac;
  r.max_error = max_reprojection_error_px;
  return r.Check(why);
}

AbsolutePoseEstimator::AbsolutePoseEstimator(int max_correspondences)
    : capacity_(std::max(0, max_correspondences)),
      x_(capacity_),
      X_(capacity_),
      bearings_(capacity_),
      order_(capacity_),
      index_buffer_(capacity_),
      inliers_(capacity_),
      mask_(capacity_),
      lo_subset_(capacity_) {}

AbsolutePoseResult AbsolutePoseEstimator::Estimate(const Vec2* x, const Vec3* X, int n,
                                                   const float* scores, const AbsolutePoseOptions& o,
                                                   SteadyTime deadline, uint64_t& rng,
                                                   uint8_t* inlier_mask) {
  AbsolutePoseResult res;
  last_ok_ = false;
  num_inliers_ = 0;
  if (n > capacity_) {
    res.termination = RansacTermination::kCapacityExceeded;
    return res;
  }
  if (inlier_mask && n > 0) std::fill(inlier_mask, inlier_mask + n, uint8_t{0});
  if (x == nullptr || X == nullptr || inlier_mask == nullptr || !o.Check(nullptr)) {
    res.termination = RansacTermination::kInvalidInput;
    return res;
  }
  // Four correspondences at least: three fix up to four poses, the fourth picks one.
  if (n < 4) {
    res.termination = RansacTermination::kTooFewPoints;
    return res;
  }
  for (int i = 0; i < n; ++i) {
    if (!x[i].allFinite() || !X[i].allFinite()) {
      res.termination = RansacTermination::kInvalidInput;
      return res;
    }
  }

  for (int i = 0; i < n; ++i) order_[i] = i;
  const bool progressive = o.ransac.progressive_sampling && scores != nullptr;
  if (progressive) {
    // Best score first; ties by index, so the order is deterministic.
    std::sort(order_.begin(), order_.begin() + n, [scores](int a, int b) {
      return scores[a] > scores[b] || (scores[a] == scores[b] && a < b);
    });
  }
  origin_.setZero();
  for (int i = 0; i < n; ++i) origin_ += X[i];
  origin_ /= n;
  for (int k = 0; k < n; ++k) {
    const int i = order_[k];
    x_[k] = x[i];
    X_[k] = X[i] - origin_;
    bearings_[k] = Vec3(x[i].x(), x[i].y(), 1.0).normalized();
  }

  PoseData d{x_.data(),
             X_.data(),
             bearings_.data(),
             n,
             o.focal_px,
             o.max_reprojection_error_px * o.max_reprojection_error_px,
             o.lo_refine_iterations,
             o.lo_max_points,
             lo_subset_.data()};
  RansacOptions ro = o.ransac;
  ro.max_error = o.max_reprojection_error_px;
  ro.final_polish_rounds = o.polish_rounds;
  ro.progressive_sampling = progressive;
  const RansacReport<CamFromWorld> rep =
      o.minimal_solver == MinimalSolver::kP3P
          ? RunRansac<MinimalSolver::kP3P>(d, ro, deadline, rng, index_buffer_.data(), mask_.data())
          : RunRansac<MinimalSolver::kEPnP4>(d, ro, deadline, rng, index_buffer_.data(), mask_.data());
  res.termination = rep.termination;
  res.iterations = rep.iterations;
  res.num_inliers = rep.num_inliers;
  if (!rep.success) return res;

  // Final refinement with the covariance. Round 0 refits the RANSAC
  // inliers (or, with final_inlier_sigmas, the points within that many
  // sigmas of the noise estimated from them); each further round selects
  // again around the refitted pose. A round that fails keeps the pose before it.
  PoseEstimator<MinimalSolver::kP3P> scorer{d};
  PoseRefineOptions fo;
  fo.max_iterations = o.final_refine_iterations;
  fo.focal_px = o.focal_px;
  fo.sigma_px = o.sigma_px;
  const bool adaptive = o.final_inlier_sigmas > 0;
  const int rounds = adaptive ? 1 + o.final_refit_rounds : 1;
  Pose pose = rep.model.ToPose();
  PoseRefineResult fr;
  int count = 0, previous_count = -1;
  for (int round = 0; round < rounds; ++round) {
    const CamFromWorld current = CamFromWorld::FromPose(pose);
    double select_sq_px = d.threshold_sq_px;
    if (adaptive) {
      double sum_sq_in = 0;
      int in = 0;
      for (int k = 0; k < n; ++k) {
        const double e2 = scorer.SquaredError(current, k);
        if (e2 < d.threshold_sq_px) {
          sum_sq_in += e2;
          ++in;
        }
      }
      if (in == 0) break;
      const double sigma = TruncatedRayleighSigma(sum_sq_in / in, d.threshold_sq_px);
      select_sq_px = std::max(d.threshold_sq_px, o.final_inlier_sigmas * o.final_inlier_sigmas * sigma * sigma);
    }
    count = 0;
    for (int k = 0; k < n; ++k)
      if (scorer.SquaredError(current, k) < select_sq_px) inliers_[count++] = k;
    // The same points as the last refit: it would return the same pose.
    // (index_buffer_ is free once RANSAC has returned.)
    if (round > 0 && count == previous_count &&
        std::equal(inliers_.begin(), inliers_.begin() + count, index_buffer_.begin()))
      break;
    std::copy(inliers_.begin(), inliers_.begin() + count, index_buffer_.begin());
    previous_count = count;
    Pose refitted = pose;
    const PoseRefineResult r = RefinePose(x_.data(), X_.data(), inliers_.data(), count, fo, &refitted);
    if (!r.success) break;
    pose = refitted;
    fr = r;
  }

  // Inliers of the final pose, at the threshold.
  const CamFromWorld final_model = CamFromWorld::FromPose(pose);
  count = 0;
  double sum_sq = 0;
  for (int k = 0; k < n; ++k) {
    const double e2 = scorer.SquaredError(final_model, k);
    const bool in = e2 < d.threshold_sq_px;
    mask_[k] = in ? 1 : 0;
    if (in) {
      inliers_[count++] = k;
      sum_sq += e2;
    }
    inlier_mask[order_[k]] = mask_[k];
  }
  num_inliers_ = count;
  last_pose_local_ = pose;
  last_body_from_cam_ = o.body_from_cam;
  last_ok_ = true;

  res.success = true;
  res.num_inliers = count;
  res.rms_px = count > 0 ? std::sqrt(sum_sq / count) : 0.0;
  res.world_from_cam.world_from_cam = pose.world_from_cam;
  res.world_from_cam.position = pose.position + origin_;
  res.covariance_valid = fr.success && fr.covariance_valid;
  if (res.covariance_valid) {
    res.pose_covariance = fr.covariance;
    res.enu_yaw_covariance = EnuYawCovarianceFromPoseCovariance(pose, fr.covariance, o.body_from_cam);
  }
  return res;
}

EnuYawCovariance AbsolutePoseEstimator::MonteCarloCovariance(const MonteCarloCovarianceOptions& options,
                                                             SteadyTime deadline, uint64_t& rng) const {
  if (!last_ok_) return EnuYawCovariance{};
  return MonteCarloEnuYawCovariance(x_.data(), X_.data(), inliers_.data(), num_inliers_, last_pose_local_,
                                    options, deadline, rng, last_body_from_cam_);
}

}  // namespace mavloc
