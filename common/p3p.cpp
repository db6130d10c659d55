#include "common/p3p.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace mavloc {
namespace {

// Real roots of c3 x^3 + c2 x^2 + c1 x + c0 = 0, polished by Newton.
// Returns the count (0..3) written to roots.
int SolveCubicReal(double c3, double c2, double c1, double c0, double roots[3]) {
  const double scale = std::max({std::abs(c3), std::abs(c2), std::abs(c1), std::abs(c0)});
  if (scale == 0.0) return 0;
  int count = 0;
  if (std::abs(c3) < 1e-14 * scale) {
    // Degenerates to a quadratic (or linear) polynomial.
    if (std::abs(c2) < 1e-14 * scale) {
      if (c1 == 0.0) return 0;
      roots[0] = -c0 / c1;
      return 1;
    }
    const double disc = c1 * c1 - 4 * c2 * c0;
    if (disc < 0) return 0;
    const double q = -0.5 * (c1 + std::copysign(std::sqrt(disc), c1));
    roots[count++] = q / c2;
    if (q != 0.0) roots[count++] = c0 / q;
  } else {
    const double a = c2 / c3, b = c1 / c3, c = c0 / c3;
    const double q = (a * a - 3 * b) / 9;
    const double r = (2 * a * a * a - 9 * a * b + 27 * c) / 54;
    if (r * r < q * q * q) {
      const double theta = std::acos(std::clamp(r / std::sqrt(q * q * q), -1.0, 1.0));
      const double m = -2 * std::sqrt(q);
      roots[0] = m * std::cos(theta / 3) - a / 3;
      roots[1] = m * std::cos((theta + 2 * kPi) / 3) - a / 3;
      roots[2] = m * std::cos((theta - 2 * kPi) / 3) - a / 3;
      count = 3;
    } else {
      const double big_a = -std::copysign(std::cbrt(std::abs(r) + std::sqrt(r * r - q * q * q)), r);
      const double big_b = big_a != 0.0 ? q / big_a : 0.0;
      roots[0] = big_a + big_b - a / 3;
      count = 1;
    }
  }
  for (int k = 0; k < count; ++k) {
    double x = roots[k];
    for (int it = 0; it < 3; ++it) {
      const double f = ((c3 * x + c2) * x + c1) * x + c0;
      const double df = (3 * c3 * x + 2 * c2) * x + c1;
      if (df == 0.0) break;
      x -= f / df;
    }
    roots[k] = x;
  }
  return count;
}

// Adjugate (transposed cofactor matrix) of a 3x3 matrix.
Mat3 Adjugate(const Mat3& m) {
  Mat3 adj;
  adj(0, 0) = m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1);
  adj(0, 1) = m(0, 2) * m(2, 1) - m(0, 1) * m(2, 2);
  adj(0, 2) = m(0, 1) * m(1, 2) - m(0, 2) * m(1, 1);
  adj(1, 0) = m(1, 2) * m(2, 0) - m(1, 0) * m(2, 2);
  adj(1, 1) = m(0, 0) * m(2, 2) - m(0, 2) * m(2, 0);
  adj(1, 2) = m(0, 2) * m(1, 0) - m(0, 0) * m(1, 2);
  adj(2, 0) = m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0);
  adj(2, 1) = m(0, 1) * m(2, 0) - m(0, 0) * m(2, 1);
  adj(2, 2) = m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0);
  return adj;
}

struct Quadrics {
  double a12, a13, a23;  // squared world distances
  double b12, b13, b23;  // cosines between bearings

  Vec3 Residual(const Vec3& l) const {
    return Vec3(l[0] * l[0] + l[1] * l[1] - 2 * b12 * l[0] * l[1] - a12,
                l[0] * l[0] + l[2] * l[2] - 2 * b13 * l[0] * l[2] - a13,
                l[1] * l[1] + l[2] * l[2] - 2 * b23 * l[1] * l[2] - a23);
  }
  Mat3 Jacobian(const Vec3& l) const {
    Mat3 j;
    j << 2 * (l[0] - b12 * l[1]), 2 * (l[1] - b12 * l[0]), 0,  //
        2 * (l[0] - b13 * l[2]), 0, 2 * (l[2] - b13 * l[0]),   //
        0, 2 * (l[1] - b23 * l[2]), 2 * (l[2] - b23 * l[1]);
    return j;
  }
};

// Gauss-Newton on the three quadrics; keeps a step only if it helps.
void PolishDepths(const Quadrics& q, Vec3* lambda) {
  Vec3 r = q.Residual(*lambda);
  double cost = r.squaredNorm();
  for (int it = 0; it < 5 && cost > 0.0; ++it) {
    const Mat3 j = q.Jacobian(*lambda);
    const Vec3 step = j.partialPivLu().solve(r);
    const Vec3 candidate = *lambda - step;
    const Vec3 rc = q.Residual(candidate);
    const double cc = rc.squaredNorm();
    if (!(cc < cost)) break;
    *lambda = candidate;
    r = rc;
    cost = cc;
  }
}

}  // namespace

int SolveP3P(const std::array<Vec3, 3>& y, const std::array<Vec3, 3>& x, P3PSolutions* solutions) {
  const Vec3 d12 = x[0] - x[1], d13 = x[0] - x[2], d23 = x[1] - x[2];
  const Vec3 world_normal = d12.cross(d13);
  // Collinear or coincident world points: no unique pose.
  if (!(world_normal.norm() > 1e-10 * d12.norm() * d13.norm())) return 0;

  Quadrics q;
  q.a12 = d12.squaredNorm();
  q.a13 = d13.squaredNorm();
  q.a23 = d23.squaredNorm();
  q.b12 = y[0].dot(y[1]);
  q.b13 = y[0].dot(y[2]);
  q.b23 = y[1].dot(y[2]);

  // lambda^T M_ij lambda = a_ij with the M_ij below; D1, D2 are homogeneous
  // combinations (lambda^T D lambda = 0 at every solution).
  Mat3 m12, m13, m23;
  m12 << 1, -q.b12, 0, -q.b12, 1, 0, 0, 0, 0;
  m13 << 1, 0, -q.b13, 0, 0, 0, -q.b13, 0, 1;
  m23 << 0, 0, 0, 0, 1, -q.b23, 0, -q.b23, 1;
  const Mat3 d1 = q.a23 * m12 - q.a12 * m23;
  const Mat3 d2 = q.a23 * m13 - q.a13 * m23;

  // det(D1 + g D2) = det D1 + g tr(adj(D1) D2) + g^2 tr(D1 adj(D2)) + g^3 det D2.
  const double c0 = d1.determinant();
  const double c1 = (Adjugate(d1) * d2).trace();
  const double c2 = (d1 * Adjugate(d2)).trace();
  const double c3 = d2.determinant();
  double gammas[3];
  const int num_gammas = SolveCubicReal(c3, c2, c1, c0, gammas);

  // Pick the degenerate member whose two planes are best separated: one
  // positive and one negative eigenvalue, of similar size.
  double best_quality = 0.0;
  Vec3 e_pos = Vec3::Zero(), e_neg = Vec3::Zero(), e_null = Vec3::Zero();
  double sigma_pos = 0, sigma_neg = 0;
  for (int g = 0; g < num_gammas; ++g) {
    const Mat3 d0 = d1 + gammas[g] * d2;
    Eigen::SelfAdjointEigenSolver<Mat3> eig(d0);
    const Vec3 ev = eig.eigenvalues();  // ascending
    // The null eigenvalue is the one of smallest magnitude.
    int null_idx = 0;
    for (int k = 1; k < 3; ++k)
      if (std::abs(ev[k]) < std::abs(ev[null_idx])) null_idx = k;
    const int i_lo = null_idx == 0 ? 1 : 0;
    const int i_hi = null_idx == 2 ? 1 : 2;
    if (!(ev[i_lo] < 0 && ev[i_hi] > 0)) continue;
    const double quality = std::min(-ev[i_lo], ev[i_hi]) / std::max(-ev[i_lo], ev[i_hi]);
    if (quality > best_quality) {
      best_quality = quality;
      e_pos = eig.eigenvectors().col(i_hi);
      e_neg = eig.eigenvectors().col(i_lo);
      e_null = eig.eigenvectors().col(null_idx);
      sigma_pos = ev[i_hi];
      sigma_neg = -ev[i_lo];
    }
  }
  if (best_quality <= 0.0) return 0;

  const Mat3 m_ij[3] = {m12, m13, m23};
  const double a_ij[3] = {q.a12, q.a13, q.a23};
  const double scale_a = std::max({q.a12, q.a13, q.a23});
  const Mat3 world_frame_inv = [&] {
    Mat3 w;
    w << d12, d13, world_normal;
    return Mat3(w.inverse());
  }();

  int count = 0;
  Vec3 found[kP3PMaxSolutions];
  for (int plane = 0; plane < 2; ++plane) {
    // lambda^T D0 lambda = (sqrt(sp) e_pos.l)^2 - (sqrt(sn) e_neg.l)^2 = 0.
    const double sign = plane == 0 ? 1.0 : -1.0;
    const Vec3 normal = std::sqrt(sigma_pos) * e_pos + sign * std::sqrt(sigma_neg) * e_neg;
    const Vec3 u = e_null;
    const Vec3 v = normal.cross(e_null).normalized();
    // Restrict the better-conditioned of D1, D2 to the plane: a binary
    // quadratic q00 al^2 + 2 q01 al be + q11 be^2 = 0 in lambda = al u + be v.
    double q00 = 0, q01 = 0, q11 = 0, best_score = -1;
    for (const Mat3* d : {&d1, &d2}) {
      const double r00 = u.dot(*d * u), r01 = u.dot(*d * v), r11 = v.dot(*d * v);
      const double norm2 = r00 * r00 + 2 * r01 * r01 + r11 * r11;
      if (norm2 == 0.0) continue;
      const double score = std::abs(r01 * r01 - r00 * r11) / norm2;
      if (score > best_score) {
        best_score = score;
        q00 = r00;
        q01 = r01;
        q11 = r11;
      }
    }
    if (best_score < 0) continue;
    double disc = q01 * q01 - q00 * q11;
    if (disc < 0) {
      // Tangency can make a real double root slightly negative.
      if (disc < -1e-12 * (q00 * q00 + q01 * q01 + q11 * q11)) continue;
      disc = 0;
    }
    const double t = -q01 - std::copysign(std::sqrt(disc), q01);
    Vec2 dirs[2];
    int num_dirs = 0;
    if (t != 0.0) {
      dirs[num_dirs++] = Vec2(t, q00);
      dirs[num_dirs++] = Vec2(q11, t);
    } else {
      dirs[num_dirs++] = std::abs(q00) > std::abs(q11) ? Vec2(0, 1) : Vec2(1, 0);
    }
    for (int k = 0; k < num_dirs; ++k) {
      Vec3 lambda = (dirs[k][0] * u + dirs[k][1] * v);
      const double lnorm = lambda.norm();
      if (!(lnorm > 0)) continue;
      lambda /= lnorm;
      if (lambda.sum() < 0) lambda = -lambda;
      if (!(lambda.minCoeff() > 0)) continue;
      // Scale from the quadric with the largest denominator.
      int best_ij = 0;
      double best_den = -1;
      for (int ij = 0; ij < 3; ++ij) {
        const double den = lambda.dot(m_ij[ij] * lambda);
        if (den > best_den) {
          best_den = den;
          best_ij = ij;
        }
      }
      if (!(best_den > 0)) continue;
      lambda *= std::sqrt(a_ij[best_ij] / best_den);
      PolishDepths(q, &lambda);
      if (!(lambda.minCoeff() > 0)) continue;
      if (!(q.Residual(lambda).cwiseAbs().maxCoeff() <= 1e-6 * scale_a)) continue;
      bool duplicate = false;
      for (int s = 0; s < count; ++s)
        if ((found[s] - lambda).norm() <= 1e-9 * lambda.norm()) duplicate = true;
      if (duplicate || count == kP3PMaxSolutions) continue;
      found[count] = lambda;

      // Congruent triangles: camera-frame edges = R * world edges.
      const Vec3 p1 = lambda[0] * y[0], p2 = lambda[1] * y[1], p3 = lambda[2] * y[2];
      const Vec3 e12 = p1 - p2, e13 = p1 - p3;
      Mat3 cam_frame;
      cam_frame << e12, e13, e12.cross(e13);
      CamFromWorld& sol = (*solutions)[count];
      sol.rotation = cam_frame * world_frame_inv;
      sol.translation = p1 - sol.rotation * x[0];
      if (!sol.rotation.allFinite() || !sol.translation.allFinite()) continue;
      ++count;
    }
  }
  return count;
}

}  // namespace mavloc
