#include "common/pose_refine.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>

namespace mavloc {
namespace {

Mat3 Skew(const Vec3& v) {
  Mat3 s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

// rho(s) and rho'(s) of the loss, s = |r|^2.
void Loss(RobustLoss loss, double k, double s, double* rho, double* weight) {
  switch (loss) {
    case RobustLoss::kHuber: {
      const double k2 = k * k;
      if (s <= k2) {
        *rho = s;
        *weight = 1;
      } else {
        const double r = std::sqrt(s);
        *rho = 2 * k * r - k2;
        *weight = k / r;
      }
      return;
    }
    case RobustLoss::kCauchy: {
      const double k2 = k * k;
      *rho = k2 * std::log1p(s / k2);
      *weight = 1.0 / (1.0 + s / k2);
      return;
    }
    case RobustLoss::kTrivial:
    default:
      *rho = s;
      *weight = 1;
      return;
  }
}

struct Normal {
  Mat6 jtj = Mat6::Zero();
  Vec6 jtr = Vec6::Zero();
  double cost = 0;        // sum rho
  double sum_wr2 = 0;     // sum w |r|^2
  double sum_r2 = 0;      // sum |r|^2
  int used = 0;
};

Normal Accumulate(const Vec2* x, const Vec3* X, const int* indices, int n,
                  const PoseRefineOptions& o, const Pose& pose, bool with_jacobian) {
  Normal ne;
  Vec2 r;
  Eigen::Matrix<double, 2, 6> j;
  for (int k = 0; k < n; ++k) {
    const int i = indices ? indices[k] : k;
    if (!ReprojectionResidual(pose, x[i], X[i], o.focal_px, &r, with_jacobian ? &j : nullptr)) continue;
    const double s = r.squaredNorm();
    double rho, w;
    Loss(o.loss, o.loss_scale_px, s, &rho, &w);
    ne.cost += rho;
    ne.sum_wr2 += w * s;
    ne.sum_r2 += s;
    ++ne.used;
    if (with_jacobian) {
      ne.jtj.noalias() += w * j.transpose() * j;
      ne.jtr.noalias() += w * j.transpose() * r;
    }
  }
  return ne;
}

}  // namespace

bool PoseRefineOptions::Check(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (!(focal_px > 0)) return fail("focal_px must be > 0");
  if (loss != RobustLoss::kTrivial && !(loss_scale_px > 0)) return fail("loss_scale_px must be > 0");
  if (!(step_tolerance >= 0)) return fail("step_tolerance must be >= 0");
  if (!std::isfinite(sigma_px)) return fail("sigma_px must be finite");
  return true;
}

Mat3 So3Exp(const Vec3& w) {
  const double theta2 = w.squaredNorm();
  const Mat3 k = Skew(w);
  double a, b;  // sin(t)/t and (1 - cos t)/t^2
  if (theta2 < 1e-10) {
    a = 1.0 - theta2 / 6.0;
    b = 0.5 - theta2 / 24.0;
  } else {
    const double t = std::sqrt(theta2);
    a = std::sin(t) / t;
    b = (1.0 - std::cos(t)) / theta2;
  }
  return Mat3::Identity() + a * k + b * k * k;
}

Pose RetractPose(const Pose& p, const Vec6& d) {
  Pose out;
  out.position = p.position + d.head<3>();
  out.world_from_cam = p.world_from_cam * So3Exp(d.tail<3>());
  return out;
}

bool ReprojectionResidual(const Pose& pose, const Vec2& x, const Vec3& X, double focal_px,
                          Vec2* residual_px, Eigen::Matrix<double, 2, 6>* jacobian) {
  const Mat3 rt = pose.world_from_cam.transpose();
  const Vec3 q = rt * (X - pose.position);
  if (!(q.z() > 0)) return false;
  const double iz = 1.0 / q.z();
  const Vec2 proj(q.x() * iz, q.y() * iz);
  *residual_px = focal_px * (proj - x);
  if (jacobian) {
    Eigen::Matrix<double, 2, 3> dpi;
    dpi << iz, 0, -proj.x() * iz, 0, iz, -proj.y() * iz;
    dpi *= focal_px;
    jacobian->leftCols<3>() = -dpi * rt;
    jacobian->rightCols<3>() = dpi * Skew(q);
  }
  return true;
}

PoseRefineResult RefinePose(const Vec2* x, const Vec3* X, const int* indices, int n,
                            const PoseRefineOptions& o, Pose* pose) {
  PoseRefineResult res;
  if (pose == nullptr || x == nullptr || X == nullptr || n < 3) return res;
  Normal ne = Accumulate(x, X, indices, n, o, *pose, true);
  res.initial_cost = ne.cost;
  if (ne.used < 3) return res;
  double lambda = 1e-4;
  for (int it = 0; it < o.max_iterations; ++it) {
    res.iterations = it + 1;
    bool accepted = false;
    for (int tries = 0; tries < 10 && !accepted; ++tries) {
      Mat6 a = ne.jtj;
      for (int d = 0; d < 6; ++d) a(d, d) += lambda * std::max(ne.jtj(d, d), 1e-12);
      const Vec6 delta = -a.ldlt().solve(ne.jtr);
      if (!delta.allFinite()) break;
      const Pose cand = RetractPose(*pose, delta);
      const Normal nc = Accumulate(x, X, indices, n, o, cand, true);
      // A candidate that pushes points behind the camera must not win by
      // dropping them from the sum.
      if (nc.used == ne.used && nc.cost <= ne.cost) {
        *pose = cand;
        const bool tiny = delta.norm() < o.step_tolerance || ne.cost - nc.cost <= 1e-14 * ne.cost;
        ne = nc;
        lambda = std::max(lambda * 0.1, 1e-10);
        accepted = true;
        if (tiny) it = o.max_iterations;  // converged
      } else {
        lambda *= 10;
      }
    }
    if (!accepted) break;
  }
  res.final_cost = ne.cost;
  res.num_points = ne.used;
  res.rms_px = std::sqrt(ne.sum_r2 / std::max(1, ne.used));
  res.success = pose->world_from_cam.allFinite() && pose->position.allFinite();
  if (res.success && o.compute_covariance && ne.used >= 4) {
    const int dof = 2 * ne.used - 6;
    res.sigma_px = o.sigma_px > 0 ? o.sigma_px : std::sqrt(ne.sum_wr2 / dof);
    Eigen::FullPivLU<Mat6> lu(ne.jtj);
    if (lu.isInvertible()) {
      res.covariance = res.sigma_px * res.sigma_px * lu.inverse();
      res.covariance = 0.5 * (res.covariance + res.covariance.transpose()).eval();
      res.covariance_valid = res.covariance.allFinite();
    }
  }
  return res;
}

}  // namespace mavloc
