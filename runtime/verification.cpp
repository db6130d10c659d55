#include "runtime/verification.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "common/ransac.h"

namespace mavloc {

namespace {

using Mat3 = Eigen::Matrix3d;

// Similarity that moves the centroid to 0 and the mean distance to sqrt(2).
struct Normaliser {
  double s = 1, tx = 0, ty = 0;
  Mat3 Matrix() const {
    Mat3 t;
    t << s, 0, -s * tx, 0, s, -s * ty, 0, 0, 1;
    return t;
  }
};

inline double Cross(double ax, double ay, double bx, double by, double cx, double cy) {
  return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
}

// True if no three of the four points are (nearly) collinear.
bool WellSpread(const double* x, const double* y) {
  constexpr double kMin = 1e-6;
  return std::abs(Cross(x[0], y[0], x[1], y[1], x[2], y[2])) > kMin &&
         std::abs(Cross(x[0], y[0], x[1], y[1], x[3], y[3])) > kMin &&
         std::abs(Cross(x[0], y[0], x[2], y[2], x[3], y[3])) > kMin &&
         std::abs(Cross(x[1], y[1], x[2], y[2], x[3], y[3])) > kMin;
}

// Exact homography through 4 normalised correspondences (h33 = 1).
bool Homography4(const double* xa, const double* ya, const double* xb, const double* yb, Mat3* h) {
  Eigen::Matrix<double, 8, 8> a;
  Eigen::Matrix<double, 8, 1> rhs;
  for (int i = 0; i < 4; ++i) {
    a.row(2 * i) << xa[i], ya[i], 1, 0, 0, 0, -xb[i] * xa[i], -xb[i] * ya[i];
    a.row(2 * i + 1) << 0, 0, 0, xa[i], ya[i], 1, -yb[i] * xa[i], -yb[i] * ya[i];
    rhs(2 * i) = xb[i];
    rhs(2 * i + 1) = yb[i];
  }
  Eigen::PartialPivLU<Eigen::Matrix<double, 8, 8>> lu(a);
  if (!(std::abs(lu.determinant()) > 1e-12)) return false;
  Eigen::Matrix<double, 8, 1> v = lu.solve(rhs);
  if (!v.allFinite()) return false;
  *h << v(0), v(1), v(2), v(3), v(4), v(5), v(6), v(7), 1;
  return true;
}

// Squared transfer error |x_b - H x_a|^2, in pixels; infinity behind.
inline double TransferError2(const Mat3& h, const PointMatch& m) {
  const double x = m.xa, y = m.ya;
  const double w = h(2, 0) * x + h(2, 1) * y + h(2, 2);
  if (!(w > 1e-12)) return INFINITY;
  const double u = (h(0, 0) * x + h(0, 1) * y + h(0, 2)) / w;
  const double v = (h(1, 0) * x + h(1, 1) * y + h(1, 2)) / w;
  return (u - m.xb) * (u - m.xb) + (v - m.yb) * (v - m.yb);
}

// Inserts (d, j) into the ascending arrays of length k (full arrays only keep
// the k smallest).
inline void InsertNearest(float d, int32_t j, float* dist, int32_t* idx, int k) {
  if (!(d < dist[k - 1])) return;
  int p = k - 1;
  while (p > 0 && dist[p - 1] > d) {
    dist[p] = dist[p - 1];
    idx[p] = idx[p - 1];
    --p;
  }
  dist[p] = d;
  idx[p] = j;
}

// The homography b_from_a of the alive matches, as an estimator of
// common/ransac.h: 4-point DLT samples and least-squares refits, both on
// coordinates normalised per image (Hartley's conditioning).
class HomographyEstimator {
 public:
  using Model = Mat3;
  static constexpr int kSampleSize = 4;
  static constexpr int kMaxModels = 1;

  HomographyEstimator(const PointMatch* matches, const int32_t* alive_index, int n)
      : m_(matches), index_(alive_index), n_(n) {
    na_ = NormaliserOf(&PointMatch::xa, &PointMatch::ya);
    nb_ = NormaliserOf(&PointMatch::xb, &PointMatch::yb);
    ta_ = na_.Matrix();
    tb_inv_ = nb_.Matrix().inverse();
  }

  int NumData() const { return n_; }

  int SolveMinimal(const int* sample, Model* models) const {
    double xa[4], ya[4], xb[4], yb[4];
    for (int k = 0; k < 4; ++k) Normalised(sample[k], &xa[k], &ya[k], &xb[k], &yb[k]);
    if (!WellSpread(xa, ya) || !WellSpread(xb, yb)) return 0;
    Mat3 hn;
    if (!Homography4(xa, ya, xb, yb, &hn)) return 0;
    return Denormalise(hn, &models[0]) ? 1 : 0;
  }

  double SquaredError(const Model& h, int i) const { return TransferError2(h, At(i)); }

  // Least-squares DLT on the given matches.
  bool Refine(const int* inliers, int count, Model* h) const {
    if (count < 4) return false;
    Eigen::Matrix<double, 9, 9> ata = Eigen::Matrix<double, 9, 9>::Zero();
    Eigen::Matrix<double, 9, 1> r1, r2;
    for (int k = 0; k < count; ++k) {
      double x, y, u, v;
      Normalised(inliers[k], &x, &y, &u, &v);
      r1 << x, y, 1, 0, 0, 0, -u * x, -u * y, -u;
      r2 << 0, 0, 0, x, y, 1, -v * x, -v * y, -v;
      ata.noalias() += r1 * r1.transpose();
      ata.noalias() += r2 * r2.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> eig(ata);
    if (eig.info() != Eigen::Success) return false;
    const Eigen::Matrix<double, 9, 1> hv = eig.eigenvectors().col(0);
    Mat3 hn;
    hn << hv(0), hv(1), hv(2), hv(3), hv(4), hv(5), hv(6), hv(7), hv(8);
    return Denormalise(hn, h);
  }

 private:
  const PointMatch& At(int i) const { return m_[index_[i]]; }

  Normaliser NormaliserOf(float PointMatch::*x, float PointMatch::*y) const {
    Normaliser nz;
    double sx = 0, sy = 0;
    for (int i = 0; i < n_; ++i) {
      sx += At(i).*x;
      sy += At(i).*y;
    }
    nz.tx = sx / n_;
    nz.ty = sy / n_;
    double r = 0;
    for (int i = 0; i < n_; ++i) r += std::hypot(At(i).*x - nz.tx, At(i).*y - nz.ty);
    nz.s = std::sqrt(2.0) / std::max(r / n_, 1e-9);
    return nz;
  }

  void Normalised(int i, double* xa, double* ya, double* xb, double* yb) const {
    const PointMatch& p = At(i);
    *xa = na_.s * (p.xa - na_.tx);
    *ya = na_.s * (p.ya - na_.ty);
    *xb = nb_.s * (p.xb - nb_.tx);
    *yb = nb_.s * (p.yb - nb_.ty);
  }

  // Pixel homography from a normalised one, scaled to h33 = 1.
  bool Denormalise(const Mat3& hn, Mat3* h) const {
    Mat3 hp = tb_inv_ * hn * ta_;
    if (!hp.allFinite() || std::abs(hp(2, 2)) < 1e-15) return false;
    *h = hp / hp(2, 2);
    return true;
  }

  const PointMatch* m_;
  const int32_t* index_;
  int n_;
  Normaliser na_, nb_;
  Mat3 ta_, tb_inv_;
};

}  // namespace

const char* VerifyStatusName(VerifyStatus status) {
  switch (status) {
    case VerifyStatus::kOk: return "ok";
    case VerifyStatus::kTooFew: return "too_few";
    case VerifyStatus::kOverBudget: return "over_budget";
    case VerifyStatus::kBadInput: return "bad_input";
  }
  return "unknown";
}

std::string VerificationOptions::Check() const {
  if (neighbours < 2 || neighbours > 64) return "neighbours must be in [2, 64]";
  if (min_shared_first < 0 || min_shared_first > neighbours) return "min_shared_first must be in [0, neighbours]";
  if (min_shared_second < 0 || min_shared_second > neighbours) return "min_shared_second must be in [0, neighbours]";
  if (min_matches_for_neighbourhood < 0) return "min_matches_for_neighbourhood must be >= 0";
  if (!(homography_threshold_px > 0)) return "homography_threshold_px must be > 0";
  if (ransac_max_iterations < 1) return "ransac_max_iterations must be >= 1";
  if (!(ransac_confidence > 0 && ransac_confidence < 1)) return "ransac_confidence must be in (0, 1)";
  if (min_inliers < 4) return "min_inliers must be >= 4";
  if (max_matches < 1) return "max_matches must be >= 1";
  return "";
}

Verifier::Verifier(const VerificationOptions& options) : options_(options) {
  std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("VerificationOptions: " + why);
  const size_t n = static_cast<size_t>(options.max_matches);
  const size_t k = static_cast<size_t>(options.neighbours);
  alive_index_.resize(n);
  alive_.resize(n);
  next_alive_.resize(n);
  neighbours_a_.resize(n * k);
  neighbours_b_.resize(n * k);
  neighbour_dist_.resize(2 * k);
  inlier_.resize(n);
  ransac_index_.resize(n);
  ransac_options_.max_error = options.homography_threshold_px;
  ransac_options_.confidence = options.ransac_confidence;
  ransac_options_.max_iterations = options.ransac_max_iterations;
  ransac_options_.min_iterations = std::min(10, options.ransac_max_iterations);
  ransac_options_.deadline_check_every = 32;
  ransac_options_.max_lo_steps = 4;
}

void Verifier::NeighbourhoodPass(const PointMatch* m, int count, int min_shared) {
  int n = 0;
  for (int i = 0; i < count; ++i)
    if (alive_[static_cast<size_t>(i)]) alive_index_[static_cast<size_t>(n++)] = i;
  if (n < options_.min_matches_for_neighbourhood) return;
  const int k = std::min(options_.neighbours, n - 1);
  float* da = neighbour_dist_.data();
  float* db = da + options_.neighbours;
  for (int a = 0; a < n; ++a) {
    const int i = alive_index_[static_cast<size_t>(a)];
    int32_t* na = &neighbours_a_[static_cast<size_t>(a) * static_cast<size_t>(options_.neighbours)];
    int32_t* nb = &neighbours_b_[static_cast<size_t>(a) * static_cast<size_t>(options_.neighbours)];
    std::fill_n(da, k, INFINITY);
    std::fill_n(db, k, INFINITY);
    std::fill_n(na, k, -1);
    std::fill_n(nb, k, -1);
    for (int b = 0; b < n; ++b) {
      if (b == a) continue;
      const int j = alive_index_[static_cast<size_t>(b)];
      const float dxa = m[j].xa - m[i].xa, dya = m[j].ya - m[i].ya;
      const float dxb = m[j].xb - m[i].xb, dyb = m[j].yb - m[i].yb;
      InsertNearest(dxa * dxa + dya * dya, b, da, na, k);
      InsertNearest(dxb * dxb + dyb * dyb, b, db, nb, k);
    }
    int shared = 0;
    for (int p = 0; p < k; ++p)
      for (int q = 0; q < k; ++q) shared += (na[p] == nb[q]) ? 1 : 0;
    next_alive_[static_cast<size_t>(a)] = shared >= min_shared ? 1 : 0;
  }
  for (int a = 0; a < n; ++a)
    alive_[static_cast<size_t>(alive_index_[static_cast<size_t>(a)])] = next_alive_[static_cast<size_t>(a)];
}

bool Verifier::HomographyRansac(const PointMatch* m, int count, VerifyReport* report,
                              std::chrono::steady_clock::time_point deadline) {
  int n = 0;
  for (int i = 0; i < count; ++i)
    if (alive_[static_cast<size_t>(i)]) alive_index_[static_cast<size_t>(n++)] = i;
  if (n < std::max(4, options_.min_inliers)) return true;
  HomographyEstimator estimator(m, alive_index_.data(), n);
  uint64_t rng = options_.seed;
  const RansacReport<Mat3> r = mavloc::Ransac(estimator, ransac_options_, deadline, rng, ransac_index_.data(),
                                              inlier_.data());
  report->ransac_iterations = r.iterations;
  if (r.termination == RansacTermination::kDeadline) return false;
  const bool found = r.success && r.num_inliers >= options_.min_inliers;
  if (found) {
    report->has_homography = true;
    report->b_from_a = r.model;
  }
  for (int a = 0; a < n; ++a)
    alive_[static_cast<size_t>(alive_index_[static_cast<size_t>(a)])] = found ? inlier_[static_cast<size_t>(a)] : 0;
  return true;
}

VerifyReport Verifier::Verify(const PointMatch* matches, int count, uint8_t* keep,
                              std::chrono::steady_clock::time_point deadline) {
  VerifyReport report;
  report.input = count;
  if (count < 0 || count > options_.max_matches) {
    report.status = VerifyStatus::kBadInput;
    for (int i = 0; i < std::max(count, 0); ++i) keep[i] = 0;
    return report;
  }
  for (int i = 0; i < count; ++i) {
    const PointMatch& p = matches[i];
    alive_[static_cast<size_t>(i)] =
        (std::isfinite(p.xa) && std::isfinite(p.ya) && std::isfinite(p.xb) && std::isfinite(p.yb)) ? 1 : 0;
  }
  if (options_.neighbourhood_check) {
    NeighbourhoodPass(matches, count, options_.min_shared_first);
    if (std::chrono::steady_clock::now() > deadline) {
      report.status = VerifyStatus::kOverBudget;
      std::fill_n(keep, count, 0);
      return report;
    }
    NeighbourhoodPass(matches, count, options_.min_shared_second);
  }
  for (int i = 0; i < count; ++i) report.after_neighbourhood += alive_[static_cast<size_t>(i)];
  if (options_.homography_check && !HomographyRansac(matches, count, &report, deadline)) {
    report.status = VerifyStatus::kOverBudget;
    std::fill_n(keep, count, 0);
    return report;
  }
  for (int i = 0; i < count; ++i) {
    keep[i] = alive_[static_cast<size_t>(i)];
    report.kept += keep[i];
  }
  if (report.kept < options_.min_inliers) {
    report.status = VerifyStatus::kTooFew;
    std::fill_n(keep, count, 0);
    report.kept = 0;
  }
  return report;
}

}  // namespace mavloc
