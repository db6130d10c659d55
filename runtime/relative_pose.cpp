#include "runtime/relative_pose.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

namespace mavloc {
namespace {

// ---- polynomials in (x, y, z) of degree <= 3 -------------------------------------
//
// 20 monomials, cubic first, then the quotient basis of the action matrix:
//   0 x^3  1 x^2y  2 x^2z  3 xy^2  4 xyz  5 xz^2  6 y^3  7 y^2z  8 yz^2  9 z^3
//  10 x^2 11 xy   12 xz   13 y^2  14 yz  15 z^2  16 x   17 y    18 z   19 1
// Monomials of degree <= d form a suffix, so products skip the leading zeros.
constexpr int kMonomials = 20;
constexpr int kExp[kMonomials][3] = {{3, 0, 0}, {2, 1, 0}, {2, 0, 1}, {1, 2, 0}, {1, 1, 1}, {1, 0, 2}, {0, 3, 0},
                                     {0, 2, 1}, {0, 1, 2}, {0, 0, 3}, {2, 0, 0}, {1, 1, 0}, {1, 0, 1}, {0, 2, 0},
                                     {0, 1, 1}, {0, 0, 2}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 0}};

struct MonomialIndex {
  int idx[4][4][4];
  constexpr MonomialIndex() : idx{} {
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b)
        for (int c = 0; c < 4; ++c) idx[a][b][c] = -1;
    for (int m = 0; m < kMonomials; ++m) idx[kExp[m][0]][kExp[m][1]][kExp[m][2]] = m;
  }
};
constexpr MonomialIndex kIndex;

// First index of the monomials of degree <= d.
constexpr int kFirstOfDegree[4] = {19, 16, 10, 0};

struct Poly {
  double c[kMonomials] = {};
};

// a (degree <= da) * b (degree <= db), da + db <= 3.
Poly Mul(const Poly& a, int da, const Poly& b, int db) {
  Poly r;
  for (int i = kFirstOfDegree[da]; i < kMonomials; ++i) {
    if (a.c[i] == 0) continue;
    for (int j = kFirstOfDegree[db]; j < kMonomials; ++j) {
      const int k = kIndex.idx[kExp[i][0] + kExp[j][0]][kExp[i][1] + kExp[j][1]][kExp[i][2] + kExp[j][2]];
      r.c[k] += a.c[i] * b.c[j];
    }
  }
  return r;
}

void AddScaled(Poly* acc, const Poly& p, double s) {
  for (int i = 0; i < kMonomials; ++i) acc->c[i] += s * p.c[i];
}

Mat3 Skew(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// ---- the RANSAC estimator (common/ransac.h concept), errors in px^2 -------------
struct RelativeData {
  const Vec3* x1;
  const Vec3* x2;
  int n;
  double focal_px;
  int lo_iterations;
};

// The vertical constraint in the units of the Sampson residuals: the
// whitened tangent components of R up1 - up2, times sigma_n (the image
// noise in normalised units), so that both kinds of residual share one
// cost and one covariance scale.
struct VerticalResidual {
  Vec3 a, b;                  // tangent basis at up2
  Eigen::Matrix2d whiten;     // sigma_n * S^-1/2
  Vec3 up1;
};

bool MakeVerticalResidual(const VerticalPair& v, const Mat3& rotation, double sigma_n, VerticalResidual* out) {
  TangentBasis(v.up2, &out->a, &out->b);
  Eigen::Matrix<double, 3, 2> T;
  T.col(0) = out->a;
  T.col(1) = out->b;
  const Eigen::Matrix2d S = T.transpose() * (rotation * v.cov1 * rotation.transpose() + v.cov2) * T;
  const Eigen::LLT<Eigen::Matrix2d> llt(S);
  if (llt.info() != Eigen::Success || !(S.determinant() > 0)) return false;
  // S^-1 = L^-T L^-1: whiten by L^-1.
  out->whiten = sigma_n * llt.matrixL().solve(Eigen::Matrix2d::Identity());
  out->up1 = v.up1;
  return out->whiten.allFinite();
}

// Residual (2) and its Jacobian (2x5) at motion m; R' = R exp(omega):
// d(R' up1)/d omega = -R [up1]x; the translation does not enter.
Eigen::Vector2d VerticalResidualWithJacobian(const VerticalResidual& v, const RelativeMotion& m, const Vec3& up2,
                                             Eigen::Matrix<double, 2, 5>* J) {
  const Vec3 d = m.rotation * v.up1 - up2;
  Eigen::Matrix<double, 2, 3> T;
  T.row(0) = v.a.transpose();
  T.row(1) = v.b.transpose();
  if (J) {
    J->setZero();
    J->leftCols<3>() = v.whiten * T * (-m.rotation * Skew(v.up1));
  }
  return v.whiten * (T * d);
}

// Levenberg-Marquardt on the signed Sampson residuals of the given points
// (and the vertical residual, if given). Returns false if the normal
// equations are singular at the start.
bool RefineMotion(const Vec3* x1, const Vec3* x2, const int* idx, int k, int iterations, RelativeMotion* m,
                  Mat5* jtj_out, double* cost_out, const VerticalResidual* vertical = nullptr,
                  const Vec3* up2 = nullptr) {
  auto normal_equations = [&](const RelativeMotion& mo, Mat5* jtj, Vec5* jtr) {
    jtj->setZero();
    jtr->setZero();
    double cost = 0;
    RowVec5 J;
    for (int j = 0; j < k; ++j) {
      const int i = idx ? idx[j] : j;
      const double r = SampsonResidualWithJacobian(mo, x1[i], x2[i], &J);
      if (!std::isfinite(r)) continue;
      jtj->noalias() += J.transpose() * J;
      jtr->noalias() += J.transpose() * r;
      cost += r * r;
    }
    if (vertical != nullptr) {
      Eigen::Matrix<double, 2, 5> Jv;
      const Eigen::Vector2d e = VerticalResidualWithJacobian(*vertical, mo, *up2, &Jv);
      jtj->noalias() += Jv.transpose() * Jv;
      jtr->noalias() += Jv.transpose() * e;
      cost += e.squaredNorm();
    }
    return cost;
  };
  Mat5 jtj;
  Vec5 jtr;
  double cost = normal_equations(*m, &jtj, &jtr);
  double lambda = 1e-3 * std::max(1e-12, jtj.diagonal().maxCoeff());
  for (int it = 0; it < iterations; ++it) {
    bool improved = false;
    for (int attempt = 0; attempt < 6 && !improved; ++attempt) {
      Mat5 a = jtj;
      a.diagonal().array() += lambda;
      const Vec5 delta = a.ldlt().solve(-jtr);
      if (!delta.allFinite()) return false;
      const RelativeMotion trial = ApplyRelativeIncrement(*m, delta);
      Mat5 tj;
      Vec5 tr;
      const double tc = normal_equations(trial, &tj, &tr);
      if (tc < cost) {
        *m = trial;
        jtj = tj;
        jtr = tr;
        const double rel = (cost - tc) / std::max(cost, 1e-300);
        cost = tc;
        lambda = std::max(lambda * 0.1, 1e-15);
        improved = true;
        if (rel < 1e-10) it = iterations;  // converged
      } else {
        lambda *= 10;
      }
    }
    if (!improved) break;
  }
  if (jtj_out) *jtj_out = jtj;
  if (cost_out) *cost_out = cost;
  return true;
}

struct RelativeEstimator {
  using Model = RelativeMotion;
  static constexpr int kSampleSize = 5;
  static constexpr int kMaxModels = kFivePointMaxSolutions;

  RelativeData d;

  int NumData() const { return d.n; }

  int SolveMinimal(const int* sample, Model* models) const {
    Vec3 a[5], b[5];
    for (int k = 0; k < 5; ++k) {
      a[k] = d.x1[sample[k]];
      b[k] = d.x2[sample[k]];
    }
    std::array<Mat3, kFivePointMaxSolutions> es;
    const int count = SolveFivePointEssential(a, b, &es);
    int out = 0;
    for (int s = 0; s < count; ++s) {
      RelativeMotion m;
      if (DecomposeEssential(es[s], a, b, 5, &m) == 5) models[out++] = m;
    }
    return out;
  }

  double SquaredError(const Model& m, int i) const {
    return d.focal_px * d.focal_px * SampsonErrorSquared(m.essential, d.x1[i], d.x2[i]);
  }

  bool Refine(const int* inliers, int k, Model* m) const {
    if (k < 6) return false;
    return RefineMotion(d.x1, d.x2, inliers, k, d.lo_iterations, m, nullptr, nullptr);
  }
};

}  // namespace

bool TriangulateDepths(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double* d1, double* d2) {
  const Vec3 a = R * x1;  // d2 x2 - d1 a = t
  const double aa = a.dot(a), bb = x2.dot(x2), ab = a.dot(x2);
  const double det = aa * bb - ab * ab;
  if (!(std::abs(det) > 1e-12 * aa * bb)) return false;
  const double at = a.dot(t), bt = x2.dot(t);
  // [bb -ab; ab -aa] [d2; d1] = [bt; at]
  *d2 = (aa * bt - ab * at) / det;
  *d1 = (ab * bt - bb * at) / det;
  return true;
}

// ---- minimal solver ----------------------------------------------------------------

int SolveFivePointEssential(const Vec3* x1, const Vec3* x2, std::array<Mat3, kFivePointMaxSolutions>* out) {
  // Epipolar constraints: sum_rc x2_r x1_c E_rc = 0, E row-major. Padded to
  // 9x9 so that the SVD gives the full right null space (last 4 columns).
  Eigen::Matrix<double, 9, 9> q = Eigen::Matrix<double, 9, 9>::Zero();
  for (int i = 0; i < 5; ++i) {
    const Vec3 a = x1[i].normalized(), b = x2[i].normalized();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) q(i, 3 * r + c) = b[r] * a[c];
  }
  if (!q.allFinite()) return 0;
  const Eigen::JacobiSVD<Eigen::Matrix<double, 9, 9>> svd(q, Eigen::ComputeFullV);
  const auto& sv = svd.singularValues();
  // A rank-deficient 5x9 system (repeated or collinear points) has a larger
  // null space: the solutions are not isolated.
  if (!(sv(4) > 1e-10 * std::max(sv(0), 1e-300))) return 0;
  const Eigen::Matrix<double, 9, 9>& V = svd.matrixV();

  // E = x X + y Y + z Z + W: each entry a linear polynomial.
  Poly e[3][3];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      const int k = 3 * r + c;
      e[r][c].c[16] = V(k, 5);
      e[r][c].c[17] = V(k, 6);
      e[r][c].c[18] = V(k, 7);
      e[r][c].c[19] = V(k, 8);
    }
  }
  // E E^T (quadratic).
  Poly eet[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = i; j < 3; ++j) {
      Poly s;
      for (int k = 0; k < 3; ++k) AddScaled(&s, Mul(e[i][k], 1, e[j][k], 1), 1.0);
      eet[i][j] = s;
      eet[j][i] = s;
    }
  Poly trace;
  for (int i = 0; i < 3; ++i) AddScaled(&trace, eet[i][i], 1.0);

  // Ten cubic constraints: 9 of the trace constraint, then det(E).
  Eigen::Matrix<double, 10, 20> A;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      Poly p = Mul(trace, 2, e[i][j], 1);
      for (double& v : p.c) v = -v;
      for (int k = 0; k < 3; ++k) AddScaled(&p, Mul(eet[i][k], 2, e[k][j], 1), 2.0);
      for (int m = 0; m < kMonomials; ++m) A(3 * i + j, m) = p.c[m];
    }
  {
    Poly m0 = Mul(e[1][1], 1, e[2][2], 1);
    AddScaled(&m0, Mul(e[1][2], 1, e[2][1], 1), -1.0);
    Poly m1 = Mul(e[1][0], 1, e[2][2], 1);
    AddScaled(&m1, Mul(e[1][2], 1, e[2][0], 1), -1.0);
    Poly m2 = Mul(e[1][0], 1, e[2][1], 1);
    AddScaled(&m2, Mul(e[1][1], 1, e[2][0], 1), -1.0);
    Poly det = Mul(e[0][0], 1, m0, 2);
    AddScaled(&det, Mul(e[0][1], 1, m1, 2), -1.0);
    AddScaled(&det, Mul(e[0][2], 1, m2, 2), 1.0);
    for (int m = 0; m < kMonomials; ++m) A(9, m) = det.c[m];
  }

  // Gauss-Jordan on the ten cubic monomials (partial pivoting).
  for (int col = 0; col < 10; ++col) {
    int piv = col;
    for (int r = col + 1; r < 10; ++r)
      if (std::abs(A(r, col)) > std::abs(A(piv, col))) piv = r;
    if (!(std::abs(A(piv, col)) > 1e-14)) return 0;
    if (piv != col) A.row(piv).swap(A.row(col));
    A.row(col) /= A(col, col);
    for (int r = 0; r < 10; ++r)
      if (r != col && A(r, col) != 0) A.row(r) -= A(r, col) * A.row(col);
  }
  // Row i now reads m_i + sum_j B(i, j) b_j = 0 with b the basis
  // {x^2, xy, xz, y^2, yz, z^2, x, y, z, 1}. Action matrix of x: row i
  // expresses x * b_i in the basis.
  const Eigen::Matrix<double, 10, 10> B = A.rightCols<10>();
  Eigen::Matrix<double, 10, 10> M = Eigen::Matrix<double, 10, 10>::Zero();
  for (int i = 0; i < 6; ++i) M.row(i) = -B.row(i);  // x*x^2=x^3 ... x*z^2=xz^2 are m_0..m_5
  M(6, 0) = 1;  // x*x = x^2
  M(7, 1) = 1;  // x*y = xy
  M(8, 2) = 1;  // x*z = xz
  M(9, 6) = 1;  // x*1 = x
  if (!M.allFinite()) return 0;
  const Eigen::EigenSolver<Eigen::Matrix<double, 10, 10>> eig(M, true);
  if (eig.info() != Eigen::Success) return 0;
  const auto& values = eig.eigenvalues();
  const auto& vectors = eig.eigenvectors();
  int count = 0;
  for (int s = 0; s < 10; ++s) {
    if (std::abs(values(s).imag()) > 1e-8 * std::max(1.0, std::abs(values(s).real()))) continue;
    const auto v = vectors.col(s);
    const double w = v(9).real();
    if (!(std::abs(w) > 1e-12 * v.norm())) continue;
    const double x = v(6).real() / w, y = v(7).real() / w, z = v(8).real() / w;
    Mat3 E;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        const int k = 3 * r + c;
        E(r, c) = x * V(k, 5) + y * V(k, 6) + z * V(k, 7) + V(k, 8);
      }
    const double norm = E.norm();
    if (!(norm > 0) || !E.allFinite()) continue;
    (*out)[static_cast<size_t>(count++)] = E / norm;
  }
  return count;
}

namespace {

// The decomposition of E with the most of the points idx[0..n) (nullptr:
// 0..n) in front of both cameras.
int DecomposeEssentialIndexed(const Mat3& essential, const Vec3* x1, const Vec3* x2, const int* idx, int n,
                              RelativeMotion* out) {
  const Eigen::JacobiSVD<Mat3> svd(essential, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 U = svd.matrixU(), V = svd.matrixV();
  if (U.determinant() < 0) U = -U;
  if (V.determinant() < 0) V = -V;
  Mat3 W;
  W << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  const Mat3 Ra = U * W * V.transpose(), Rb = U * W.transpose() * V.transpose();
  const Vec3 t = U.col(2).normalized();
  const Mat3 Rs[4] = {Ra, Ra, Rb, Rb};
  const Vec3 ts[4] = {t, -t, t, -t};
  int best = -1, best_count = 0;
  for (int c = 0; c < 4; ++c) {
    int count = 0;
    for (int j = 0; j < n; ++j) {
      const int i = idx ? idx[j] : j;
      double d1, d2;
      if (TriangulateDepths(Rs[c], ts[c], x1[i], x2[i], &d1, &d2) && d1 > 0 && d2 > 0) ++count;
    }
    if (count > best_count) {
      best_count = count;
      best = c;
    }
  }
  if (best < 0) return 0;
  out->rotation = Rs[best];
  out->translation = ts[best];
  out->essential = Skew(out->translation) * out->rotation;
  return best_count;
}

}  // namespace

int DecomposeEssential(const Mat3& essential, const Vec3* x1, const Vec3* x2, int n, RelativeMotion* out) {
  return DecomposeEssentialIndexed(essential, x1, x2, nullptr, n, out);
}

double SampsonErrorSquared(const Mat3& E, const Vec3& x1, const Vec3& x2) {
  const Vec3 a = E * x1, c = E.transpose() * x2;
  const double e = x2.dot(a);
  const double d = a.x() * a.x() + a.y() * a.y() + c.x() * c.x() + c.y() * c.y();
  if (!(d > 0)) return std::numeric_limits<double>::infinity();
  return e * e / d;
}

void TangentBasis(const Vec3& t, Vec3* b1, Vec3* b2) {
  const Vec3 u = t.normalized();
  Vec3 axis = Vec3::UnitX();
  if (std::abs(u.y()) < std::abs(u.x()) && std::abs(u.y()) <= std::abs(u.z())) axis = Vec3::UnitY();
  else if (std::abs(u.z()) < std::abs(u.x())) axis = Vec3::UnitZ();
  *b1 = u.cross(axis).normalized();
  *b2 = u.cross(*b1);
}

bool CentreMotionPerRotation(const RelativePoseResult& r, Mat3* out) {
  out->setZero();
  if (r.status != RelativePoseStatus::kOk || !r.covariance_valid) return false;
  const Mat3 C_ww = r.covariance.topLeftCorner<3, 3>();
  const Eigen::LDLT<Mat3> ww(C_ww);
  if (ww.info() != Eigen::Success || !ww.isPositive()) return false;
  // d = C_d,omega C_omega,omega^-1 omega: the translation's regression on the rotation.
  const Eigen::Matrix<double, 2, 3> d_per_omega = ww.solve(r.covariance.block<3, 2>(0, 3)).transpose();
  Vec3 b1, b2;
  TangentBasis(r.motion.translation, &b1, &b2);
  Eigen::Matrix<double, 3, 2> B;
  B.col(0) = b1;
  B.col(1) = b2;
  const Mat3& R = r.motion.rotation;
  const Vec3 c = -(R.transpose() * r.motion.translation);
  // c(omega, d) = -(R exp(omega))^T (t + B d) = c + [c]x omega - R^T B d to first order.
  const Mat3 k = Skew(c) - R.transpose() * B * d_per_omega;
  if (!k.allFinite()) return false;
  *out = k;
  return true;
}

RelativeMotion ApplyRelativeIncrement(const RelativeMotion& m, const Vec5& p) {
  RelativeMotion r;
  const Vec3 omega = p.head<3>();
  const double angle = omega.norm();
  const Mat3 exp_omega =
      angle > 1e-300 ? Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix() : Mat3::Identity();
  r.rotation = m.rotation * exp_omega;
  Vec3 b1, b2;
  TangentBasis(m.translation, &b1, &b2);
  r.translation = (m.translation + p(3) * b1 + p(4) * b2).normalized();
  r.essential = Skew(r.translation) * r.rotation;
  return r;
}

double SampsonResidual(const Mat3& E, const Vec3& x1, const Vec3& x2) {
  const Vec3 a = E * x1, c = E.transpose() * x2;
  const double d = a.x() * a.x() + a.y() * a.y() + c.x() * c.x() + c.y() * c.y();
  if (!(d > 0)) return std::numeric_limits<double>::quiet_NaN();
  return x2.dot(a) / std::sqrt(d);
}

double SampsonResidualWithJacobian(const RelativeMotion& m, const Vec3& x1, const Vec3& x2, RowVec5* J) {
  const Mat3& E = m.essential;
  const Vec3 a = E * x1, c = E.transpose() * x2;
  const double e = x2.dot(a);
  const double d = a.x() * a.x() + a.y() * a.y() + c.x() * c.x() + c.y() * c.y();
  if (!(d > 0)) {
    if (J) J->setZero();
    return std::numeric_limits<double>::quiet_NaN();
  }
  const double sd = std::sqrt(d);
  const double r = e / sd;
  if (J) {
    Vec3 b1, b2;
    TangentBasis(m.translation, &b1, &b2);
    const Mat3 tx_r = Skew(m.translation) * m.rotation;
    for (int k = 0; k < 5; ++k) {
      Mat3 dE;
      if (k < 3) dE = tx_r * Skew(Vec3::Unit(k));
      else dE = Skew(k == 3 ? b1 : b2) * m.rotation;
      const Vec3 da = dE * x1, dc = dE.transpose() * x2;
      const double de = x2.dot(da);
      const double dd = 2 * (a.x() * da.x() + a.y() * da.y() + c.x() * dc.x() + c.y() * dc.y());
      (*J)(k) = de / sd - 0.5 * e * dd / (d * sd);
    }
  }
  return r;
}

const char* ToString(RelativePoseStatus s) {
  switch (s) {
    case RelativePoseStatus::kOk: return "ok";
    case RelativePoseStatus::kNoParallax: return "no_parallax";
    case RelativePoseStatus::kTooFewPoints: return "too_few_points";
    case RelativePoseStatus::kInvalidInput: return "invalid_input";
    case RelativePoseStatus::kCapacity: return "capacity";
    case RelativePoseStatus::kFailed: return "failed";
  }
  return "?";
}

std::string RelativePoseOptions::Check() const {
  if (!(max_error_px > 0)) return "max_error_px must be > 0";
  if (!(focal_px > 0)) return "focal_px must be > 0";
  if (min_inliers < 5) return "min_inliers must be >= 5";
  if (lo_refine_iterations < 0 || final_refine_iterations < 0) return "refine iterations must be >= 0";
  if (!std::isfinite(sigma_px)) return "sigma_px must be finite";
  if (!(rotation_only_inlier_ratio > 0 && rotation_only_inlier_ratio <= 1))
    return "rotation_only_inlier_ratio must be in (0, 1]";
  if (ambiguity_samples < 0) return "ambiguity_samples must be >= 0";
  if (!(ambiguity_support_ratio > 0 && ambiguity_support_ratio <= 1)) return "ambiguity_support_ratio must be in (0, 1]";
  RansacOptions r = ransac;
  r.max_error = max_error_px;
  std::string why;
  if (!r.Check(&why)) return "ransac: " + why;
  return {};
}

RelativePoseEstimator::RelativePoseEstimator(int max_correspondences)
    : capacity_(std::max(0, max_correspondences)),
      h1_(capacity_),
      h2_(capacity_),
      index_buffer_(capacity_),
      inliers_(capacity_),
      mask_(capacity_) {}

RelativePoseResult RelativePoseEstimator::Estimate(const Vec2* x1, const Vec2* x2, int n,
                                                   const RelativePoseOptions& o, SteadyTime deadline,
                                                   uint64_t& rng, uint8_t* inlier_mask, const RelativeMotion* prior,
                                                   const VerticalPair* vertical) {
  RelativePoseResult res;
  if (n > capacity_) {
    res.status = RelativePoseStatus::kCapacity;
    return res;
  }
  if (inlier_mask && n > 0) std::fill(inlier_mask, inlier_mask + n, uint8_t{0});
  if (x1 == nullptr || x2 == nullptr || inlier_mask == nullptr || n < 0 || !o.Check().empty()) {
    res.status = RelativePoseStatus::kInvalidInput;
    return res;
  }
  if (n < 5) {
    res.status = RelativePoseStatus::kTooFewPoints;
    res.termination = RansacTermination::kTooFewPoints;
    return res;
  }
  for (int i = 0; i < n; ++i) {
    if (!x1[i].allFinite() || !x2[i].allFinite()) {
      res.status = RelativePoseStatus::kInvalidInput;
      res.termination = RansacTermination::kInvalidInput;
      return res;
    }
    h1_[i] = Vec3(x1[i].x(), x1[i].y(), 1.0);
    h2_[i] = Vec3(x2[i].x(), x2[i].y(), 1.0);
  }
  const RelativeData d{h1_.data(), h2_.data(), n, o.focal_px, o.lo_refine_iterations};
  RelativeEstimator est{d};
  RansacOptions ro = o.ransac;
  ro.max_error = o.max_error_px;
  ro.progressive_sampling = false;
  const RansacReport<RelativeMotion> rep = Ransac(est, ro, deadline, rng, index_buffer_.data(), mask_.data());
  res.termination = rep.termination;
  res.iterations = rep.iterations;
  res.num_inliers = rep.num_inliers;
  if (!rep.success) {
    res.status = rep.termination == RansacTermination::kTooFewPoints ? RelativePoseStatus::kTooFewPoints
                                                                      : RelativePoseStatus::kFailed;
    return res;
  }

  const double t2 = o.max_error_px * o.max_error_px;
  int count = 0;
  for (int i = 0; i < n; ++i)
    if (mask_[i]) inliers_[count++] = i;
  RelativeMotion m = rep.model;
  // Cheirality over all inliers: the sample's five may have picked the
  // wrong one of the four decompositions.
  {
    RelativeMotion d;
    if (DecomposeEssentialIndexed(m.essential, h1_.data(), h2_.data(), inliers_.data(), count, &d) > 0) m = d;
  }

  // A second motion with about the same support (planar scene)?
  if (o.ambiguity_samples > 0 && count >= 10) {
    auto support = [&](const RelativeMotion& mo) {
      int c = 0;
      for (int i = 0; i < n; ++i) c += est.SquaredError(mo, i) < t2 ? 1 : 0;
      return c;
    };
    // Points of the inliers in front of both cameras (cheirality over all
    // of them, not only the sample's five).
    auto in_front = [&](const RelativeMotion& mo) {
      int c = 0;
      for (int j = 0; j < count; ++j) {
        double d1, d2;
        const int i = inliers_[j];
        if (TriangulateDepths(mo.rotation, mo.translation, h1_[i], h2_[i], &d1, &d2) && d1 > 0 && d2 > 0) ++c;
      }
      return c;
    };
    const int best_support = support(m);
    const int best_front = in_front(m);
    // Distinct well-supported motions besides m (fixed capacity).
    constexpr int kMaxAlternatives = 8;
    RelativeMotion alts[kMaxAlternatives];
    int num_alts = 0;
    auto distinct = [](const RelativeMotion& a, const RelativeMotion& b) {
      return RotationAngleDeg(a.rotation, b.rotation) > 2.0 || a.translation.dot(b.translation) < std::cos(DegToRad(10.0));
    };
    RelativeMotion models[kFivePointMaxSolutions];
    for (int k = 0; k < o.ambiguity_samples && num_alts < kMaxAlternatives; ++k) {
      int sample[5];
      for (int j = 0; j < 5; ++j) {
        bool dup;
        do {
          sample[j] = inliers_[RandomIndex(rng, static_cast<uint32_t>(count))];
          dup = false;
          for (int q = 0; q < j; ++q) dup |= sample[q] == sample[j];
        } while (dup);
      }
      const int sols = est.SolveMinimal(sample, models);
      for (int q = 0; q < sols && num_alts < kMaxAlternatives; ++q) {
        const RelativeMotion& c = models[q];
        if (!distinct(c, m)) continue;
        bool seen = false;
        for (int a = 0; a < num_alts; ++a) seen |= !distinct(c, alts[a]);
        if (seen) continue;
        if (in_front(c) < 0.9 * best_front) continue;  // puts inliers behind a camera
        if (support(c) < o.ambiguity_support_ratio * best_support) continue;
        alts[num_alts++] = c;
      }
    }
    if (num_alts > 0) {
      res.ambiguous = true;
      if (prior != nullptr) {
        // A prior without translation (zero vector) compares rotations only.
        const bool use_t = prior->translation.norm() > 0;
        const Vec3 pt = use_t ? Vec3(prior->translation.normalized()) : Vec3::Zero();
        auto cost = [&](const RelativeMotion& c) {
          return (use_t ? std::acos(std::clamp(pt.dot(c.translation), -1.0, 1.0)) : 0.0) +
                 DegToRad(RotationAngleDeg(prior->rotation, c.rotation));
        };
        res.resolved_by_prior = true;
        int best_alt = -1;
        double best_cost = cost(m);
        for (int a = 0; a < num_alts; ++a) {
          const double c = cost(alts[a]);
          if (c < best_cost) {
            best_cost = c;
            best_alt = a;
          }
        }
        if (best_alt >= 0) {
          m = alts[best_alt];
          count = 0;
          for (int i = 0; i < n; ++i)
            if (est.SquaredError(m, i) < t2) inliers_[count++] = i;
        }
      }
    }
  }

  // Final refinement on the inliers, then the inliers of the refined model.
  Mat5 jtj = Mat5::Zero();
  double cost = 0;
  RelativeMotion refined = m;
  const double sigma_n = (o.sigma_px > 0 ? o.sigma_px : 0.7) / o.focal_px;
  VerticalResidual vres;
  bool use_vertical = false;
  if (vertical != nullptr && MakeVerticalResidual(*vertical, m.rotation, sigma_n, &vres)) {
    const Eigen::Vector2d e = VerticalResidualWithJacobian(vres, m, vertical->up2, nullptr) / sigma_n;
    use_vertical = e.squaredNorm() <= o.vertical_gate_chi2;
  }
  if (count >= 6 && RefineMotion(h1_.data(), h2_.data(), inliers_.data(), count, o.final_refine_iterations,
                                 &refined, &jtj, &cost, use_vertical ? &vres : nullptr,
                                 use_vertical ? &vertical->up2 : nullptr)) {
    m = refined;
  }
  res.vertical_used = use_vertical;
  count = 0;
  double sum_sq = 0;
  for (int i = 0; i < n; ++i) {
    const double e2 = est.SquaredError(m, i);
    mask_[i] = e2 < t2 ? 1 : 0;
    if (mask_[i]) {
      inliers_[count++] = i;
      sum_sq += e2;
    }
    inlier_mask[i] = mask_[i];
  }
  res.motion = m;
  res.num_inliers = count;
  res.rms_px = count > 0 ? std::sqrt(sum_sq / count) : 0.0;
  if (count < o.min_inliers) {
    res.status = RelativePoseStatus::kTooFewPoints;
    return res;
  }

  // Covariance from the Jacobian at the final model, over its inliers.
  RowVec5 J;
  jtj.setZero();
  double rss = 0;
  for (int j = 0; j < count; ++j) {
    const int i = inliers_[j];
    const double r = SampsonResidualWithJacobian(m, h1_[i], h2_[i], &J);
    if (!std::isfinite(r)) continue;
    jtj.noalias() += J.transpose() * J;
    rss += r * r;
  }
  if (use_vertical) {
    Eigen::Matrix<double, 2, 5> Jv;
    VerticalResidualWithJacobian(vres, m, vertical->up2, &Jv);
    jtj.noalias() += Jv.transpose() * Jv;
  }
  const double sigma_n2 = o.sigma_px > 0 ? (o.sigma_px / o.focal_px) * (o.sigma_px / o.focal_px)
                                         : rss / std::max(1, count - 5);
  const Eigen::LDLT<Mat5> ldlt(jtj);
  if (ldlt.info() == Eigen::Success && ldlt.isPositive() && jtj.diagonal().minCoeff() > 0) {
    res.covariance = sigma_n2 * ldlt.solve(Mat5::Identity());
    res.covariance_valid = res.covariance.allFinite() && res.covariance.diagonal().minCoeff() > 0;
    Vec3 b1, b2;
    TangentBasis(m.translation, &b1, &b2);
    Eigen::Matrix<double, 3, 2> Bm;
    Bm.col(0) = b1;
    Bm.col(1) = b2;
    res.translation_covariance = Bm * res.covariance.bottomRightCorner<2, 2>() * Bm.transpose();
  }

  // Parallax check: a rotation-only model x2 ~ R x1 fitted to the inliers
  // (Kabsch on bearings); transfer error threshold sqrt(2) * max_error_px
  // (noise in both images).
  const double rot_t2 = 2.0 * t2;
  auto kabsch = [&](const int* idx, int k) {
    Mat3 H = Mat3::Zero();
    for (int j = 0; j < k; ++j) H.noalias() += h2_[idx[j]].normalized() * h1_[idx[j]].normalized().transpose();
    const Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Mat3 S = Mat3::Identity();
    S(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
    return Mat3(svd.matrixU() * S * svd.matrixV().transpose());
  };
  // Rotation-only inliers of R into index_buffer_; returns their count.
  auto rotation_inliers = [&](const Mat3& R) {
    int c = 0;
    for (int i = 0; i < n; ++i) {
      const Vec3 p = R * h1_[i];
      if (!(p.z() > 0)) continue;
      const double ex = p.x() / p.z() - h2_[i].x(), ey = p.y() / p.z() - h2_[i].y();
      if (o.focal_px * o.focal_px * (ex * ex + ey * ey) < rot_t2) index_buffer_[c++] = i;
    }
    return c;
  };
  Mat3 R_rot = kabsch(inliers_.data(), count);
  int rot_count = rotation_inliers(R_rot);
  if (rotation_inliers(m.rotation) > rot_count) {
    R_rot = m.rotation;
    rot_count = rotation_inliers(R_rot);
  }
  for (int round = 0; round < 3 && rot_count >= 3; ++round) {
    const Mat3 R_new = kabsch(index_buffer_.data(), rot_count);
    const int c_new = rotation_inliers(R_new);
    if (c_new < rot_count) {
      rotation_inliers(R_rot);  // restore the buffer of the better one
      break;
    }
    R_rot = R_new;
    rot_count = c_new;
  }
  Mat3 info = Mat3::Zero();
  for (int j = 0; j < rot_count; ++j) {
    const Vec3 b = h1_[index_buffer_[j]].normalized();  // omega perturbs R on the camera-1 side
    info.noalias() += Mat3::Identity() - b * b.transpose();
  }
  res.rotation_only_inliers = rot_count;
  if (rot_count >= o.rotation_only_inlier_ratio * count) {
    res.status = RelativePoseStatus::kNoParallax;
    res.motion.rotation = R_rot;
    res.motion.translation.setZero();
    res.motion.essential.setZero();
    res.covariance.setZero();
    res.translation_covariance.setZero();
    res.covariance_valid = false;
    // Rotation-only information: every bearing constrains the two rotation
    // axes orthogonal to it, noise from both images.
    const double s2 = 2.0 * (o.sigma_px > 0 ? (o.sigma_px / o.focal_px) * (o.sigma_px / o.focal_px) : sigma_n2);
    const Eigen::LDLT<Mat3> l(info);
    if (rot_count >= 3 && l.info() == Eigen::Success && l.isPositive()) {
      res.covariance.topLeftCorner<3, 3>() = s2 * l.solve(Mat3::Identity());
      res.covariance_valid = res.covariance.topLeftCorner<3, 3>().allFinite();
    }
    return res;
  }
  res.status = RelativePoseStatus::kOk;
  return res;
}

}  // namespace mavloc
