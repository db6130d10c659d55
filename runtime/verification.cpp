#include "runtime/verification.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace mavloc {

namespace {

using Mat3 = Eigen::Matrix3d;

// splitmix64: a tiny deterministic generator, state passed explicitly.
inline uint64_t NextRandom(uint64_t* state) {
  uint64_t z = (*state += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
inline int RandomIndex(uint64_t* state, int n) {
  return static_cast<int>(NextRandom(state) % static_cast<uint64_t>(n));
}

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
  best_inlier_.resize(n);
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

bool Verifier::Ransac(const PointMatch* m, int count, VerifyReport* report,
                      std::chrono::steady_clock::time_point deadline) {
  int n = 0;
  for (int i = 0; i < count; ++i)
    if (alive_[static_cast<size_t>(i)]) alive_index_[static_cast<size_t>(n++)] = i;
  if (n < std::max(4, options_.min_inliers)) return true;

  // Normalisers of both point sets (conditioning of the DLT).
  Normaliser na, nb;
  double sxa = 0, sya = 0, sxb = 0, syb = 0;
  for (int a = 0; a < n; ++a) {
    const PointMatch& p = m[alive_index_[static_cast<size_t>(a)]];
    sxa += p.xa; sya += p.ya; sxb += p.xb; syb += p.yb;
  }
  na.tx = sxa / n; na.ty = sya / n; nb.tx = sxb / n; nb.ty = syb / n;
  double ra = 0, rb = 0;
  for (int a = 0; a < n; ++a) {
    const PointMatch& p = m[alive_index_[static_cast<size_t>(a)]];
    ra += std::hypot(p.xa - na.tx, p.ya - na.ty);
    rb += std::hypot(p.xb - nb.tx, p.yb - nb.ty);
  }
  na.s = std::sqrt(2.0) / std::max(ra / n, 1e-9);
  nb.s = std::sqrt(2.0) / std::max(rb / n, 1e-9);
  const Mat3 ta = na.Matrix();
  const Mat3 tb_inv = nb.Matrix().inverse();
  const double thr2 = options_.homography_threshold_px * options_.homography_threshold_px;

  // Scores H: marks inlier_ over the alive matches, returns the count.
  auto score = [&](const Mat3& h) {
    int inliers = 0;
    for (int a = 0; a < n; ++a) {
      const bool in = TransferError2(h, m[alive_index_[static_cast<size_t>(a)]]) < thr2;
      inlier_[static_cast<size_t>(a)] = in ? 1 : 0;
      inliers += in ? 1 : 0;
    }
    return inliers;
  };
  // Least-squares DLT on the current inlier_ set, in normalised coordinates.
  auto refit = [&](Mat3* h) {
    Eigen::Matrix<double, 9, 9> ata = Eigen::Matrix<double, 9, 9>::Zero();
    Eigen::Matrix<double, 9, 1> r1, r2;
    int used = 0;
    for (int a = 0; a < n; ++a) {
      if (!inlier_[static_cast<size_t>(a)]) continue;
      const PointMatch& p = m[alive_index_[static_cast<size_t>(a)]];
      const double x = na.s * (p.xa - na.tx), y = na.s * (p.ya - na.ty);
      const double u = nb.s * (p.xb - nb.tx), v = nb.s * (p.yb - nb.ty);
      r1 << x, y, 1, 0, 0, 0, -u * x, -u * y, -u;
      r2 << 0, 0, 0, x, y, 1, -v * x, -v * y, -v;
      ata.noalias() += r1 * r1.transpose();
      ata.noalias() += r2 * r2.transpose();
      ++used;
    }
    if (used < 4) return false;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> eig(ata);
    if (eig.info() != Eigen::Success) return false;
    Eigen::Matrix<double, 9, 1> hv = eig.eigenvectors().col(0);
    Mat3 hn;
    hn << hv(0), hv(1), hv(2), hv(3), hv(4), hv(5), hv(6), hv(7), hv(8);
    Mat3 hp = tb_inv * hn * ta;
    if (!hp.allFinite() || std::abs(hp(2, 2)) < 1e-15) return false;
    hp /= hp(2, 2);
    *h = hp;
    return true;
  };

  uint64_t rng = options_.seed;
  int best_count = 0;
  Mat3 best_h = Mat3::Identity();
  int needed = options_.ransac_max_iterations;
  int it = 0;
  double xa[4], ya[4], xb[4], yb[4];
  for (; it < needed; ++it) {
    if ((it & 31) == 0 && std::chrono::steady_clock::now() > deadline) {
      report->ransac_iterations = it;
      return false;
    }
    int s[4];
    for (int k = 0; k < 4; ++k) {
      bool fresh;
      do {
        s[k] = RandomIndex(&rng, n);
        fresh = true;
        for (int q = 0; q < k; ++q) fresh = fresh && s[q] != s[k];
      } while (!fresh);
      const PointMatch& p = m[alive_index_[static_cast<size_t>(s[k])]];
      xa[k] = na.s * (p.xa - na.tx); ya[k] = na.s * (p.ya - na.ty);
      xb[k] = nb.s * (p.xb - nb.tx); yb[k] = nb.s * (p.yb - nb.ty);
    }
    if (!WellSpread(xa, ya) || !WellSpread(xb, yb)) continue;
    Mat3 hn;
    if (!Homography4(xa, ya, xb, yb, &hn)) continue;
    Mat3 h = tb_inv * hn * ta;
    if (!h.allFinite() || std::abs(h(2, 2)) < 1e-15) continue;
    h /= h(2, 2);
    int c = score(h);
    if (c <= best_count) continue;
    // Local optimisation: least squares on the inliers, repeated while it helps.
    for (int lo = 0; lo < 4 && c >= 8; ++lo) {
      Mat3 hr;
      if (!refit(&hr)) break;
      std::copy_n(inlier_.begin(), n, best_inlier_.begin());  // keep the set that hr came from
      const int cr = score(hr);
      if (cr <= c) {
        std::copy_n(best_inlier_.begin(), n, inlier_.begin());
        break;
      }
      c = cr;
      h = hr;
    }
    best_count = c;
    best_h = h;
    std::copy_n(inlier_.begin(), n, best_inlier_.begin());
    const double w = static_cast<double>(best_count) / n;
    const double p_fail = 1.0 - std::pow(w, 4);
    if (p_fail <= 1e-12) {
      needed = it + 1;
    } else {
      const double k = std::log(1.0 - options_.ransac_confidence) / std::log(p_fail);
      needed = static_cast<int>(std::min<double>(options_.ransac_max_iterations, std::ceil(k)));
    }
  }
  report->ransac_iterations = it;
  if (best_count < options_.min_inliers) {
    for (int a = 0; a < n; ++a) alive_[static_cast<size_t>(alive_index_[static_cast<size_t>(a)])] = 0;
    return true;
  }
  report->has_homography = true;
  report->b_from_a = best_h;
  for (int a = 0; a < n; ++a)
    alive_[static_cast<size_t>(alive_index_[static_cast<size_t>(a)])] = best_inlier_[static_cast<size_t>(a)];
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
  if (options_.homography_check && !Ransac(matches, count, &report, deadline)) {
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
