// GCC 12 reports false -Wmaybe-uninitialized inside Eigen's fixed-size
// SelfAdjointEigenSolver (tridiagonalisation); silenced for this file only so
// that MAVLOC_WERROR builds pass.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include "common/epnp.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <limits>

namespace mavloc {
namespace {

struct PointSet {
  const Vec2* x;
  const Vec3* X;
  const int* indices;
  int n;
  int Index(int k) const { return indices ? indices[k] : k; }
};

// Principal frame of the world points: centroid and eigen-decomposition of
// their covariance (eigenvalues ascending).
struct WorldFrame {
  Vec3 centroid;
  Vec3 eigenvalues;
  Mat3 eigenvectors;
};

double ReprojectionCost(const PointSet& s, const CamFromWorld& pose) {
  double cost = 0;
  for (int k = 0; k < s.n; ++k) {
    const int i = s.Index(k);
    const Vec3 p = pose.Apply(s.X[i]);
    if (!(p.z() > 0)) {
      cost += 1e6;  // a point behind the camera rules the candidate out
      continue;
    }
    cost += (p.head<2>() / p.z() - s.x[i]).squaredNorm();
  }
  return cost;
}

// NC control points: the centroid plus NC-1 principal axes (largest first),
// each scaled by the standard deviation along it.
template <int NC>
bool SolveWithControlPoints(const PointSet& s, const WorldFrame& wf, CamFromWorld* best,
                            double* best_cost) {
  constexpr int kDim = 3 * NC;
  constexpr int kPairs = NC * (NC - 1) / 2;
  using VecD = Eigen::Matrix<double, kDim, 1>;
  using MatD = Eigen::Matrix<double, kDim, kDim>;

  Vec3 axis[NC - 1];       // world control point k+1 minus centroid
  Vec3 axis_coeff[NC - 1];  // alpha_{k+1} = axis_coeff[k] . (X - centroid)
  for (int k = 0; k < NC - 1; ++k) {
    const double var = wf.eigenvalues[2 - k];
    if (!(var > 0)) return false;
    const double sd = std::sqrt(var);
    axis[k] = sd * wf.eigenvectors.col(2 - k);
    axis_coeff[k] = wf.eigenvectors.col(2 - k) / sd;
  }

  // M^T M accumulated from two rows per point.
  MatD mtm = MatD::Zero();
  for (int k = 0; k < s.n; ++k) {
    const int i = s.Index(k);
    const Vec3 d = s.X[i] - wf.centroid;
    double alpha[NC];
    alpha[0] = 1.0;
    for (int j = 1; j < NC; ++j) {
      alpha[j] = axis_coeff[j - 1].dot(d);
      alpha[0] -= alpha[j];
    }
    VecD r1, r2;
    for (int j = 0; j < NC; ++j) {
      r1.template segment<3>(3 * j) << alpha[j], 0.0, -alpha[j] * s.x[i].x();
      r2.template segment<3>(3 * j) << 0.0, alpha[j], -alpha[j] * s.x[i].y();
    }
    mtm.noalias() += r1 * r1.transpose();
    mtm.noalias() += r2 * r2.transpose();
  }
  Eigen::SelfAdjointEigenSolver<MatD> eig(mtm);
  if (eig.info() != Eigen::Success) return false;

  // World control point distances: |C0 - Ck|^2 = |axis_k|^2 and
  // |Ck - Cm|^2 = |axis_k - axis_m|^2.
  int pair_a[kPairs], pair_b[kPairs];
  double rho[kPairs];
  {
    int p = 0;
    for (int a = 0; a < NC; ++a)
      for (int b = a + 1; b < NC; ++b) {
        pair_a[p] = a;
        pair_b[p] = b;
        const Vec3 ca = a == 0 ? Vec3::Zero() : axis[a - 1];
        const Vec3 cb = axis[b - 1];
        rho[p] = (ca - cb).squaredNorm();
        ++p;
      }
  }

  // Up to 4 null-space vectors. dots[p](k,l) = D_k . D_l with D_k the
  // difference of control points pair_a, pair_b in eigenvector k.
  constexpr int kMaxBasis = NC == 4 ? 4 : 3;
  Eigen::Matrix<double, kDim, kMaxBasis> basis = eig.eigenvectors().template leftCols<kMaxBasis>();
  Eigen::Matrix<double, kMaxBasis, kMaxBasis> dots[kPairs];
  for (int p = 0; p < kPairs; ++p) {
    Vec3 dk[kMaxBasis];
    for (int k = 0; k < kMaxBasis; ++k)
      dk[k] = basis.col(k).template segment<3>(3 * pair_a[p]) -
              basis.col(k).template segment<3>(3 * pair_b[p]);
    for (int k = 0; k < kMaxBasis; ++k)
      for (int l = 0; l < kMaxBasis; ++l) dots[p](k, l) = dk[k].dot(dk[l]);
  }

  bool any = false;
  const int max_n = NC == 4 ? 3 : 2;
  for (int num_basis = 1; num_basis <= max_n; ++num_basis) {
    Eigen::Matrix<double, kMaxBasis, 1> beta = Eigen::Matrix<double, kMaxBasis, 1>::Zero();
    if (num_basis == 1) {
      double num = 0, den = 0;
      for (int p = 0; p < kPairs; ++p) {
        num += std::sqrt(dots[p](0, 0) * rho[p]);
        den += dots[p](0, 0);
      }
      if (!(den > 0)) continue;
      beta[0] = num / den;
    } else if (num_basis == 2) {
      // Unknowns b11, b12, b22 from kPairs equations, least squares.
      Eigen::Matrix<double, kPairs, 3> l;
      Eigen::Matrix<double, kPairs, 1> r;
      for (int p = 0; p < kPairs; ++p) {
        l.row(p) << dots[p](0, 0), 2 * dots[p](0, 1), dots[p](1, 1);
        r[p] = rho[p];
      }
      const Vec3 b = (l.transpose() * l).ldlt().solve(l.transpose() * r);
      beta[0] = std::sqrt(std::abs(b[0]));
      beta[1] = std::sqrt(std::abs(b[2])) * (b[1] * (b[0] < 0 ? -1 : 1) < 0 ? -1 : 1);
    } else {
      // Unknowns b11 b12 b13 b22 b23 b33 from the 6 equations of NC = 4.
      Eigen::Matrix<double, kPairs, 6> l;
      Eigen::Matrix<double, kPairs, 1> r;
      for (int p = 0; p < kPairs; ++p) {
        const auto& d = dots[p];
        l.row(p) << d(0, 0), 2 * d(0, 1), 2 * d(0, 2), d(1, 1), 2 * d(1, 2), d(2, 2);
        r[p] = rho[p];
      }
      const Eigen::Matrix<double, 6, 1> b = (l.transpose() * l).fullPivLu().solve(l.transpose() * r);
      const double s0 = b[0] < 0 ? -1 : 1;
      beta[0] = std::sqrt(std::abs(b[0]));
      beta[1] = std::sqrt(std::abs(b[3])) * (b[1] * s0 < 0 ? -1 : 1);
      beta[2] = std::sqrt(std::abs(b[5])) * (b[2] * s0 < 0 ? -1 : 1);
    }
    if (!beta.allFinite()) continue;

    // Gauss-Newton on the distance constraints (all kMaxBasis betas for
    // NC = 4, where 6 constraints over-determine them; only the initialised
    // ones for the 3-constraint planar case).
    const int num_free = NC == 4 ? kMaxBasis : num_basis;
    auto cost_of = [&](const Eigen::Matrix<double, kMaxBasis, 1>& bt) {
      double c = 0;
      for (int p = 0; p < kPairs; ++p) {
        const double f = bt.dot(dots[p] * bt) - rho[p];
        c += f * f;
      }
      return c;
    };
    double cost = cost_of(beta);
    for (int it = 0; it < 6; ++it) {
      Eigen::Matrix<double, kMaxBasis, kMaxBasis> jtj = Eigen::Matrix<double, kMaxBasis, kMaxBasis>::Zero();
      Eigen::Matrix<double, kMaxBasis, 1> jtf = Eigen::Matrix<double, kMaxBasis, 1>::Zero();
      for (int p = 0; p < kPairs; ++p) {
        const double f = beta.dot(dots[p] * beta) - rho[p];
        Eigen::Matrix<double, kMaxBasis, 1> j = 2 * dots[p] * beta;
        for (int k = num_free; k < kMaxBasis; ++k) j[k] = 0;
        jtj.noalias() += j * j.transpose();
        jtf += j * f;
      }
      for (int k = num_free; k < kMaxBasis; ++k) jtj(k, k) = 1;
      const Eigen::Matrix<double, kMaxBasis, 1> step = jtj.fullPivLu().solve(jtf);
      const Eigen::Matrix<double, kMaxBasis, 1> cand = beta - step;
      const double cc = cost_of(cand);
      if (!(cc < cost)) break;
      beta = cand;
      cost = cc;
    }

    // Camera-frame control points, in front of the camera.
    VecD c = basis * beta;
    if (c[2] < 0) c = -c;  // c[0..2] is the centroid
    const Vec3 c0 = c.template head<3>();
    // Rigid alignment of the control points: H = sum_k axis_k dc_k^T.
    Mat3 h = Mat3::Zero();
    for (int k = 1; k < NC; ++k) h.noalias() += axis[k - 1] * (c.template segment<3>(3 * k) - c0).transpose();
    Eigen::JacobiSVD<Mat3> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Mat3 v = svd.matrixV();
    const Mat3 u = svd.matrixU();
    if ((v * u.transpose()).determinant() < 0) v.col(2) = -v.col(2);
    CamFromWorld pose;
    pose.rotation = v * u.transpose();
    pose.translation = c0 - pose.rotation * wf.centroid;
    if (!pose.rotation.allFinite() || !pose.translation.allFinite()) continue;
    const double pc = ReprojectionCost(s, pose);
    if (pc < *best_cost) {
      *best_cost = pc;
      *best = pose;
      any = true;
    }
  }
  return any;
}

}  // namespace

bool SolveEPnP(const Vec2* points_normalized, const Vec3* points_world, const int* indices, int n,
               CamFromWorld* cam_from_world) {
  if (n < 4 || points_normalized == nullptr || points_world == nullptr) return false;
  const PointSet s{points_normalized, points_world, indices, n};
  WorldFrame wf;
  wf.centroid.setZero();
  for (int k = 0; k < n; ++k) {
    const int i = s.Index(k);
    if (!s.X[i].allFinite() || !s.x[i].allFinite()) return false;
    wf.centroid += s.X[i];
  }
  wf.centroid /= n;
  Mat3 cov = Mat3::Zero();
  for (int k = 0; k < n; ++k) {
    const Vec3 d = s.X[s.Index(k)] - wf.centroid;
    cov.noalias() += d * d.transpose();
  }
  cov /= n;
  Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
  wf.eigenvalues = eig.eigenvalues();
  wf.eigenvectors = eig.eigenvectors();
  const double largest = wf.eigenvalues[2];
  // All points (nearly) on a line or coincident: the pose is not determined.
  if (!(largest > 0) || !(wf.eigenvalues[1] > 1e-10 * largest)) return false;

  // Relief ratio (smallest over largest standard deviation) chooses the
  // variant: 4 control points need real relief, 3 need near-planarity.
  const double relief = std::sqrt(std::max(0.0, wf.eigenvalues[0]) / largest);
  CamFromWorld best;
  double best_cost = std::numeric_limits<double>::infinity();
  bool ok = false;
  if (relief > 1e-5) ok |= SolveWithControlPoints<4>(s, wf, &best, &best_cost);
  if (relief < 0.1) ok |= SolveWithControlPoints<3>(s, wf, &best, &best_cost);
  if (n == 4) {
    // Four points leave a 4-dimensional null space (8 equations, 12
    // unknowns) that the N <= 3 linearisations do not cover; add the P3P
    // solutions of every triplet, scored on all four points.
    for (int skip = 0; skip < 4; ++skip) {
      std::array<Vec3, 3> y, X;
      int m = 0;
      for (int k = 0; k < 4; ++k) {
        if (k == skip) continue;
        const int i = s.Index(k);
        y[m] = Vec3(s.x[i].x(), s.x[i].y(), 1.0).normalized();
        X[m] = s.X[i];
        ++m;
      }
      P3PSolutions sols;
      const int count = SolveP3P(y, X, &sols);
      for (int c = 0; c < count; ++c) {
        const double pc = ReprojectionCost(s, sols[c]);
        if (pc < best_cost) {
          best_cost = pc;
          best = sols[c];
          ok = true;
        }
      }
    }
  }
  if (!ok) return false;
  *cam_from_world = best;
  return true;
}

}  // namespace mavloc
