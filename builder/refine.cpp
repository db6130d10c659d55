#include "builder/refine.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <set>
#include <thread>

#include <Eigen/Eigenvalues>

#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "builder/sky_segmentation.h"
#include "common/camera.h"
#include "common/csv.h"

namespace mavloc {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The 6 unknowns, offsets from the initial pose: dE, dN, dU (metres),
// dyaw, dpitch, droll (degrees, added to the initial yaw/pitch/roll).
using Params = std::array<double, 6>;

Pose ApplyParams(const Pose& initial, const YawPitchRoll& ypr0, const Params& x) {
  Pose p;
  p.position = initial.position + Vec3(x[0], x[1], x[2]);
  p.world_from_cam = WorldFromBody({ypr0.yaw_deg + x[3], ypr0.pitch_deg + x[4], ypr0.roll_deg + x[5]});
  return p;
}

// One level of the coarse-to-fine pyramid: the image skyline resampled to
// `columns` columns and the robust scale of the loss there.
struct Level {
  int columns = 0;
  double sigma_deg = 1;
  std::vector<double> image;  // elevation per column, NaN = unusable column
  int valid = 0;
};

// Image skyline of `fine` (one value per analysed column) reduced to
// `columns` columns by the median of each group (at least half valid).
Level MakeLevel(const std::vector<double>& fine, int columns, double sigma_deg) {
  Level L;
  L.columns = columns;
  L.sigma_deg = sigma_deg;
  L.image.assign(static_cast<size_t>(columns), kNaN);
  const int n = static_cast<int>(fine.size());
  std::vector<double> group;
  for (int j = 0; j < columns; ++j) {
    const int u0 = static_cast<int>(std::llround(static_cast<double>(j) * n / columns));
    const int u1 = std::max(u0 + 1, static_cast<int>(std::llround(static_cast<double>(j + 1) * n / columns)));
    group.clear();
    for (int u = u0; u < u1 && u < n; ++u)
      if (std::isfinite(fine[u])) group.push_back(fine[u]);
    if (group.empty() || 2 * static_cast<int>(group.size()) < u1 - u0) continue;
    std::nth_element(group.begin(), group.begin() + group.size() / 2, group.end());
    double m = group[group.size() / 2];
    if (group.size() % 2 == 0) {
      const double lo = *std::max_element(group.begin(), group.begin() + group.size() / 2);
      m = 0.5 * (m + lo);
    }
    L.image[j] = m;
    ++L.valid;
  }
  return L;
}

// Evaluates the robust skyline cost of poses at one level.
class CostFunction {
 public:
  CostFunction(const SkylineModel& model, const Pose& initial, const Level& level, double band_min_deg)
      : model_(model), initial_(initial), ypr0_(YawPitchRollFromWorldFromBody(initial.world_from_cam)),
        level_(level), band_min_deg_(band_min_deg), buffer_(static_cast<size_t>(level.columns)) {}

  // Mean Cauchy loss log(1 + (r/sigma)^2) over the level's usable columns.
  double operator()(const Params& x) {
    ++evaluations_;
    ModelSkyline(x);
    double sum = 0;
    const double inv_sigma = 1.0 / level_.sigma_deg;
    for (int j = 0; j < level_.columns; ++j) {
      if (!std::isfinite(level_.image[j])) continue;
      const double r = (buffer_[j] - level_.image[j]) * inv_sigma;
      sum += std::log1p(r * r);
    }
    return level_.valid > 0 ? sum / level_.valid : 0;
  }

  // Model minus image skyline per column (degrees), NaN where unusable.
  void Residuals(const Params& x, std::vector<double>* r) {
    ModelSkyline(x);
    r->resize(static_cast<size_t>(level_.columns));
    for (int j = 0; j < level_.columns; ++j)
      (*r)[j] = std::isfinite(level_.image[j]) ? buffer_[j] - level_.image[j] : kNaN;
  }
  // Share of usable columns within tolerance_deg, and the median |residual|.
  void Agreement(const Params& x, double tolerance_deg, double* score, double* median_abs_deg) {
    std::vector<double> r;
    Residuals(x, &r);
    std::vector<double> a;
    int agree = 0;
    for (double v : r)
      if (std::isfinite(v)) {
        a.push_back(std::abs(v));
        if (std::abs(v) <= tolerance_deg) ++agree;
      }
    *score = a.empty() ? 0 : static_cast<double>(agree) / a.size();
    if (a.empty()) {
      *median_abs_deg = kNaN;
    } else {
      std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
      *median_abs_deg = a[a.size() / 2];
    }
  }
  const std::vector<double>& model_skyline() const { return buffer_; }
  Pose PoseOf(const Params& x) const { return ApplyParams(initial_, ypr0_, x); }
  int evaluations() const { return evaluations_; }
  const Level& level() const { return level_; }

 private:
  void ModelSkyline(const Params& x) {
    model_.Skyline(PoseOf(x), level_.columns, band_min_deg_, buffer_.data());
    // Nothing of the model above the band: the skyline sits at its floor, as
    // in the image segmentation.
    for (double& v : buffer_)
      if (!std::isfinite(v)) v = band_min_deg_;
  }

  const SkylineModel& model_;
  Pose initial_;
  YawPitchRoll ypr0_;
  const Level& level_;
  double band_min_deg_;
  std::vector<double> buffer_;
  int evaluations_ = 0;
};

// Nelder-Mead downhill simplex (Nelder, Mead 1965; the standard reflection
// 1, expansion 2, contraction 1/2, shrink 1/2) from x0 with initial steps.
// Stops when the simplex spans less than tol (in units of the steps) or the
// budget is spent. Returns the best point; *f_best its value.
template <class F>
Params NelderMead(F& f, const Params& x0, const Params& step, double tol, int max_evals, double* f_best) {
  constexpr int n = 6;
  std::array<Params, n + 1> s;
  std::array<double, n + 1> fv;
  s[0] = x0;
  fv[0] = f(x0);
  for (int i = 0; i < n; ++i) {
    s[i + 1] = x0;
    s[i + 1][i] += step[i];
    fv[i + 1] = f(s[i + 1]);
  }
  int evals = n + 1;
  std::array<int, n + 1> order;
  while (evals < max_evals) {
    for (int i = 0; i <= n; ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](int a, int b) { return fv[a] < fv[b]; });
    const int best = order[0], worst = order[n], second = order[n - 1];
    double size = 0;
    for (int i = 0; i <= n; ++i)
      for (int k = 0; k < n; ++k) size = std::max(size, std::abs(s[i][k] - s[best][k]) / step[k]);
    if (size < tol) break;
    Params c{};
    for (int i = 0; i <= n; ++i) {
      if (i == worst) continue;
      for (int k = 0; k < n; ++k) c[k] += s[i][k] / n;
    }
    auto along = [&](double t) {
      Params p;
      for (int k = 0; k < n; ++k) p[k] = c[k] + t * (s[worst][k] - c[k]);
      return p;
    };
    const Params xr = along(-1.0);
    const double fr = f(xr);
    ++evals;
    if (fr < fv[best]) {
      const Params xe = along(-2.0);
      const double fe = f(xe);
      ++evals;
      if (fe < fr) {
        s[worst] = xe, fv[worst] = fe;
      } else {
        s[worst] = xr, fv[worst] = fr;
      }
    } else if (fr < fv[second]) {
      s[worst] = xr, fv[worst] = fr;
    } else {
      const bool outside = fr < fv[worst];
      const Params xc = along(outside ? -0.5 : 0.5);
      const double fc = f(xc);
      ++evals;
      if (fc < (outside ? fr : fv[worst])) {
        s[worst] = xc, fv[worst] = fc;
      } else {
        for (int i = 0; i <= n; ++i) {
          if (i == best) continue;
          for (int k = 0; k < n; ++k) s[i][k] = s[best][k] + 0.5 * (s[i][k] - s[best][k]);
          fv[i] = f(s[i]);
          ++evals;
        }
      }
    }
  }
  int best = 0;
  for (int i = 1; i <= n; ++i)
    if (fv[i] < fv[best]) best = i;
  *f_best = fv[best];
  return s[best];
}

// Nelder-Mead restarted from its own optimum (with the initial steps scaled
// by `shrink`) until a restart gains less than min_gain.
template <class F>
Params NelderMeadRestarts(F& f, Params x, Params step, double tol, int max_restarts, int budget, double* f_best) {
  double fx = f(x);
  for (int r = 0; r < max_restarts && budget > 0; ++r) {
    const int before = f.evaluations();
    double fn;
    const Params xn = NelderMead(f, x, step, tol, budget, &fn);
    budget -= f.evaluations() - before;
    const double gain = fx - fn;
    if (fn < fx) x = xn, fx = fn;
    if (gain < 1e-5) break;
    for (double& s : step) s *= 0.5;
  }
  *f_best = fx;
  return x;
}

// Columns whose model skyline is smooth around them (no building corner or
// step within a neighbour): only those give meaningful derivatives.
std::vector<bool> SmoothColumns(const std::vector<double>& skyline, double max_jump_deg) {
  const int n = static_cast<int>(skyline.size());
  std::vector<bool> ok(static_cast<size_t>(n), false);
  for (int j = 0; j < n; ++j) {
    const double a = skyline[(j + n - 1) % n], b = skyline[j], c = skyline[(j + 1) % n];
    ok[j] = std::abs(a - b) < max_jump_deg && std::abs(c - b) < max_jump_deg;
  }
  return ok;
}

struct Curvature {
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();  // J^T W J
  Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();     // J^T W r
  double weighted_sq = 0;  // sum w r^2
  double weight_sum = 0;
  int used = 0;
};

// Gauss-Newton quantities of the robust (IRLS, Cauchy weights) skyline
// residuals at x, by central differences of steps h (m, m, m, deg, deg, deg).
Curvature Linearize(CostFunction& f, const Params& x, const Params& h) {
  std::vector<double> r0, rp, rm;
  f.Residuals(x, &r0);
  const std::vector<bool> smooth = SmoothColumns(f.model_skyline(), 1.0);
  std::array<std::vector<double>, 6> J;
  for (int k = 0; k < 6; ++k) {
    Params xp = x, xm = x;
    xp[k] += h[k];
    xm[k] -= h[k];
    f.Residuals(xp, &rp);
    f.Residuals(xm, &rm);
    J[k].resize(r0.size());
    for (size_t j = 0; j < r0.size(); ++j) J[k][j] = (rp[j] - rm[j]) / (2 * h[k]);
  }
  Curvature c;
  const double sigma = f.level().sigma_deg;
  for (size_t j = 0; j < r0.size(); ++j) {
    if (!std::isfinite(r0[j]) || !smooth[j]) continue;
    Eigen::Matrix<double, 6, 1> g;
    bool finite = true;
    for (int k = 0; k < 6; ++k) {
      g[k] = J[k][j];
      finite = finite && std::isfinite(g[k]);
    }
    if (!finite) continue;
    const double z = r0[j] / sigma;
    const double w = 1.0 / (1.0 + z * z);
    c.information += w * g * g.transpose();
    c.gradient += w * r0[j] * g;
    c.weighted_sq += w * r0[j] * r0[j];
    c.weight_sum += w;
    ++c.used;
  }
  return c;
}

// Levenberg-Marquardt polish with IRLS weights; keeps steps that lower the cost.
Params Polish(CostFunction& f, Params x, const Params& h, int iterations, double* fx) {
  *fx = f(x);
  double lambda = 1e-3;
  for (int it = 0; it < iterations; ++it) {
    const Curvature c = Linearize(f, x, h);
    if (c.used < 12) break;
    Eigen::Matrix<double, 6, 6> A = c.information;
    bool improved = false;
    for (int tries = 0; tries < 6 && !improved; ++tries) {
      Eigen::Matrix<double, 6, 6> Ad = A;
      for (int k = 0; k < 6; ++k) Ad(k, k) += lambda * std::max(A(k, k), 1e-9);
      const Eigen::Matrix<double, 6, 1> d = Ad.ldlt().solve(-c.gradient);
      if (!d.allFinite()) break;
      Params xn = x;
      for (int k = 0; k < 6; ++k) xn[k] += d[k];
      const double fn = f(xn);
      if (fn < *fx) {
        x = xn;
        *fx = fn;
        lambda = std::max(lambda * 0.3, 1e-6);
        improved = true;
      } else {
        lambda *= 10;
      }
    }
    if (!improved) break;
  }
  return x;
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Panorama with the model outline (red, rendered with Embree) and the
// segmented image skyline (green) drawn on it.
cv::Mat DrawOverlay(const cv::Mat& image, const RayCaster& caster, const Pose& pose, double band_min_deg,
                    const std::vector<double>& image_skyline_deg) {
  cv::Mat out = image.clone();
  const cv::Mat mask = RenderModelMask(caster, pose, image.cols, band_min_deg);
  const int W = image.cols, H = image.rows;
  const int line_px = std::max(1, W / 1000);
  cv::Mat edge = cv::Mat::zeros(H, W, CV_8UC1);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const uint8_t m = mask.at<uint8_t>(v, u);
      if (m == 128) continue;
      const uint8_t right = mask.at<uint8_t>(v, (u + 1) % W);
      const uint8_t down = v + 1 < H ? mask.at<uint8_t>(v + 1, u) : m;
      if ((right != 128 && right != m) || (down != 128 && down != m)) edge.at<uint8_t>(v, u) = 255;
    }
  if (line_px > 1) cv::dilate(edge, edge, cv::Mat::ones(line_px, line_px, CV_8UC1));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      cv::Vec3b& p = out.at<cv::Vec3b>(v, u);
      if (mask.at<uint8_t>(v, u) == 255) p = cv::Vec3b(p[0] * 3 / 4, p[1] * 3 / 4, std::min(255, p[2] * 3 / 4 + 64));
      if (edge.at<uint8_t>(v, u)) p = cv::Vec3b(0, 0, 255);
    }
  const int n = static_cast<int>(image_skyline_deg.size());
  for (int j = 0; j < n; ++j) {
    if (!std::isfinite(image_skyline_deg[j])) continue;
    const double u = (j + 0.5) * W / n - 0.5;
    const double v = (0.5 - image_skyline_deg[j] / 180.0) * H - 0.5;
    cv::circle(out, cv::Point(static_cast<int>(std::lround(u)), static_cast<int>(std::lround(v))),
               std::max(1, line_px / 2), cv::Scalar(0, 255, 0), cv::FILLED);
  }
  return out;
}

}  // namespace

std::string RefineOptions::Check() const {
  if (analysis_width < 0 || (analysis_width > 0 && (analysis_width < 64 || analysis_width % 2 != 0)))
    return "analysis_width must be 0 or an even number >= 64";
  if (coarse_columns < 16 || fine_columns < coarse_columns) return "need 16 <= coarse_columns <= fine_columns";
  if (!(band_min_elevation_deg >= -30 && band_min_elevation_deg < band_max_elevation_deg &&
        band_max_elevation_deg <= 90))
    return "need -30 <= band_min_elevation_deg < band_max_elevation_deg <= 90";
  if (!(robust_scale_coarse_deg > 0 && robust_scale_fine_deg > 0)) return "robust scales must be > 0";
  if (!(max_position_offset_m > 0 && max_rotation_offset_deg > 0)) return "search offsets must be > 0";
  if (max_evaluations < 200) return "max_evaluations must be >= 200";
  if (!(agree_tolerance_deg > 0)) return "agree_tolerance_deg must be > 0";
  if (!(min_score_after >= 0 && min_score_after <= 1)) return "min_score_after must be in [0, 1]";
  if (!(max_median_residual_deg > 0)) return "max_median_residual_deg must be > 0";
  if (!(max_position_sigma_m > 0 && max_rotation_sigma_deg > 0)) return "sigma limits must be > 0";
  if (!(min_sky_fraction >= 0 && min_sky_fraction <= 1)) return "min_sky_fraction must be in [0, 1]";
  if (!(correlated_columns >= 1)) return "correlated_columns must be >= 1";
  return "";
}

SkylineModel::SkylineModel(const Mesh& mesh, const RayCaster& caster) : origin_(caster.local_origin()), caster_(&caster) {
  // Unique undirected edges: the upper envelope of the projected edges is the
  // skyline (the top of a planar triangle's slice lies on its boundary).
  std::set<std::pair<int, int>> seen;
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      int a = t[k], b = t[(k + 1) % 3];
      if (a > b) std::swap(a, b);
      if (a == b || !seen.insert({a, b}).second) continue;
      edges_.push_back({mesh.vertices[a] - origin_, mesh.vertices[b] - origin_});
    }
}

void SkylineModel::Skyline(const Pose& world_from_pano, int columns, double band_min_elevation_deg,
                           double* elevation_deg) const {
  if (columns <= 0) return;
  const int n = columns;
  // Per-thread scratch: column directions and the running maximum of
  // tan(elevation); reused between calls of the same size.
  thread_local std::vector<double> sin_phi, cos_phi, best_tan;
  if (static_cast<int>(sin_phi.size()) != n) {
    sin_phi.resize(n);
    cos_phi.resize(n);
    for (int j = 0; j < n; ++j) {
      const double phi = ((j + 0.5) / n - 0.5) * 2 * kPi;
      sin_phi[j] = std::sin(phi);
      cos_phi[j] = std::cos(phi);
    }
  }
  best_tan.assign(n, -std::numeric_limits<double>::infinity());
  const Mat3 body_from_world = world_from_pano.world_from_cam.transpose();
  const Vec3 offset = origin_ - world_from_pano.position;  // double: small numbers from here on
  const bool cull_below = band_min_elevation_deg >= 0;
  const double cols_per_rad = n / (2 * kPi);
  for (const Edge& e : edges_) {
    const Vec3 a = body_from_world * (e.a + offset);
    const Vec3 b = body_from_world * (e.b + offset);
    if (cull_below && a.z() <= 0 && b.z() <= 0) continue;
    const double pa = std::atan2(a.x(), a.y());
    double dphi = std::atan2(b.x(), b.y()) - pa;
    if (dphi > kPi) dphi -= 2 * kPi;
    if (dphi < -kPi) dphi += 2 * kPi;
    // Continuous column coordinate of azimuth phi: (phi / 2pi + 0.5) n - 0.5.
    const double ca = (pa / (2 * kPi) + 0.5) * n - 0.5;
    const double cb = ca + dphi * cols_per_rad;
    const int j0 = static_cast<int>(std::ceil(std::min(ca, cb)));
    const int j1 = static_cast<int>(std::floor(std::max(ca, cb)));
    const Vec3 ab = b - a;
    for (int jj = j0; jj <= j1; ++jj) {
      const int j = ((jj % n) + n) % n;
      const double s = sin_phi[j], c = cos_phi[j];
      // The vertical half-plane of column j: normal (c, -s, 0), forward (s, c, 0).
      const double na = c * a.x() - s * a.y();
      const double nab = c * ab.x() - s * ab.y();
      if (nab == 0) continue;
      const double t = std::clamp(-na / nab, 0.0, 1.0);
      const Vec3 p = a + t * ab;
      const double r = s * p.x() + c * p.y();
      if (r <= 1e-9) continue;
      best_tan[j] = std::max(best_tan[j], p.z() / r);
    }
  }
  for (int j = 0; j < n; ++j) {
    const double el = RadToDeg(std::atan(best_tan[j]));
    elevation_deg[j] = (std::isfinite(best_tan[j]) && el >= band_min_elevation_deg) ? el : kNaN;
  }
}

cv::Mat RenderModelMask(const RayCaster& caster, const Pose& world_from_pano, int width,
                        double band_min_elevation_deg) {
  const int W = width, H = width / 2;
  cv::Mat mask(H, W, CV_8UC1, cv::Scalar(128));
  const Equirectangular eq{W, H};
  const int rows = std::clamp(
      static_cast<int>(std::floor((0.5 - band_min_elevation_deg / 180.0) * H - 0.5)) + 1, 0, H);
  const int threads = std::max(1u, std::min(8u, std::thread::hardware_concurrency()));
  auto work = [&](int t) {
    std::vector<Ray> rays(static_cast<size_t>(W));
    std::vector<RayHit> hits(static_cast<size_t>(W));
    for (int v = t; v < rows; v += threads) {
      for (int u = 0; u < W; ++u) {
        rays[u].origin = world_from_pano.position;
        rays[u].direction = world_from_pano.world_from_cam * eq.BodyRay(Vec2(u, v));
      }
      caster.CastMany(rays.data(), rays.size(), hits.data());
      uint8_t* m = mask.ptr<uint8_t>(v);
      for (int u = 0; u < W; ++u) m[u] = hits[u].hit ? 255 : 0;
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work, t);
  work(0);
  for (auto& th : pool) th.join();
  return mask;
}

RefineReport RefinePanoramaPose(const cv::Mat& equirect_bgr, const Pose& world_from_pano_initial,
                                const SkylineModel& model, const RefineOptions& options, cv::Mat* overlay_before,
                                cv::Mat* overlay_after) {
  const auto t0 = std::chrono::steady_clock::now();
  RefineReport rep;
  rep.initial = rep.final = rep.optimised = world_from_pano_initial;
  auto fail = [&](const std::string& why) {
    rep.refined = false;
    rep.reason = why;
    rep.final = rep.initial;
    rep.seconds = Seconds(t0);
    return rep;
  };
  if (const std::string why = options.Check(); !why.empty()) return fail("bad options: " + why);
  if (equirect_bgr.empty() || equirect_bgr.type() != CV_8UC3 || equirect_bgr.cols != 2 * equirect_bgr.rows)
    return fail("panorama is not an 8-bit BGR image of width = 2 height");

  cv::Mat image = equirect_bgr;
  if (options.analysis_width > 0 && equirect_bgr.cols > options.analysis_width)
    cv::resize(equirect_bgr, image, cv::Size(options.analysis_width, options.analysis_width / 2), 0, 0,
               cv::INTER_AREA);
  const double band_min = options.band_min_elevation_deg;
  const SkyLine sky = SegmentSky(image, band_min);
  // Above the band the image skyline is not trusted (a column that is not sky
  // near the zenith is under something the model does not have).
  std::vector<double> fine = sky.elevation_deg;
  for (double& e : fine)
    if (std::isfinite(e) && e > options.band_max_elevation_deg) e = kNaN;
  auto draw = [&](const Pose& pose) { return DrawOverlay(image, model.caster(), pose, band_min, fine); };
  if (overlay_before) *overlay_before = draw(rep.initial);
  if (sky.valid_fraction < options.min_sky_fraction) {
    if (overlay_after) *overlay_after = overlay_before ? overlay_before->clone() : draw(rep.initial);
    return fail("too little sky segmented (" + FormatFixed(100 * sky.valid_fraction, 0) + "% of the columns)");
  }

  const int fine_columns = std::min(options.fine_columns, static_cast<int>(fine.size()));
  const Level coarse_wide = MakeLevel(fine, options.coarse_columns, 2 * options.robust_scale_coarse_deg);
  const Level coarse = MakeLevel(fine, options.coarse_columns, options.robust_scale_coarse_deg);
  const Level fine_level = MakeLevel(fine, fine_columns, options.robust_scale_fine_deg);

  int budget = options.max_evaluations;
  Params x{};
  double fx = 0;
  // Coarse to fine: a wide loss and large steps against the 3.7 m / 1.9 deg
  // geotag error, then tighter. Steps in m, m, m, deg, deg, deg.
  struct Stage {
    const Level* level;
    Params step;
    double tol;
    int restarts;
  };
  const Stage stages[] = {
      {&coarse_wide, {3, 3, 1.5, 2, 1, 1}, 0.02, 4},
      {&coarse, {1, 1, 0.5, 0.7, 0.4, 0.4}, 0.02, 3},
      {&fine_level, {0.3, 0.3, 0.15, 0.2, 0.1, 0.1}, 0.01, 3},
  };
  for (const Stage& st : stages) {
    CostFunction f(model, rep.initial, *st.level, band_min);
    x = NelderMeadRestarts(f, x, st.step, st.tol, st.restarts, budget, &fx);
    budget -= f.evaluations();
    rep.iterations += f.evaluations();
  }
  CostFunction f(model, rep.initial, fine_level, band_min);
  const Params h{0.02, 0.02, 0.02, 0.02, 0.02, 0.02};
  x = Polish(f, x, h, 8, &fx);
  const double cost_before = f(Params{});
  f.Agreement(Params{}, options.agree_tolerance_deg, &rep.score_before, &rep.median_residual_before_deg);
  f.Agreement(x, options.agree_tolerance_deg, &rep.score_after, &rep.median_residual_after_deg);
  rep.iterations += f.evaluations();
  rep.optimised = f.PoseOf(x);

  // Uncertainty from the curvature: cov = s^2 (J^T W J)^-1, inflated because
  // neighbouring columns are not independent measurements.
  const Curvature c = Linearize(f, x, h);
  rep.position_sigma_m = rep.rotation_sigma_deg = std::numeric_limits<double>::infinity();
  if (c.used > 12) {
    const double s2 = c.weighted_sq / std::max(1.0, c.weight_sum - 6);
    Eigen::Matrix<double, 6, 6> cov =
        (c.information + 1e-12 * Eigen::Matrix<double, 6, 6>::Identity()).inverse() * s2 * options.correlated_columns;
    if (cov.allFinite()) {
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> ep(cov.topLeftCorner<3, 3>());
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> er(cov.bottomRightCorner<3, 3>());
      rep.position_sigma_m = std::sqrt(std::max(0.0, ep.eigenvalues().maxCoeff()));
      rep.rotation_sigma_deg = std::sqrt(std::max(0.0, er.eigenvalues().maxCoeff()));
      const Vec3 weak = ep.eigenvectors().col(2);
      rep.weakest_direction = weak;
    }
  }

  const double dpos = (rep.optimised.position - rep.initial.position).norm();
  const double drot = RotationAngleDeg(rep.initial.world_from_cam, rep.optimised.world_from_cam);
  if (overlay_after) *overlay_after = draw(rep.optimised);
  rep.seconds = Seconds(t0);
  if (!(fx < cost_before)) return fail("no improvement over the geotag");
  if (dpos > options.max_position_offset_m || drot > options.max_rotation_offset_deg)
    return fail("optimum too far from the geotag (" + FormatFixed(dpos, 2) + " m, " + FormatFixed(drot, 2) + " deg)");
  if (rep.score_after < options.min_score_after)
    return fail("outlines disagree: only " + FormatFixed(100 * rep.score_after, 0) + "% of the columns agree");
  if (!(rep.median_residual_after_deg <= options.max_median_residual_deg))
    return fail("outlines agree poorly: median residual " + FormatFixed(rep.median_residual_after_deg, 3) + " deg");
  if (!(rep.position_sigma_m <= options.max_position_sigma_m))
    return fail("weakly observed: position sigma " + FormatFixed(rep.position_sigma_m, 2) + " m along (" +
                FormatFixed(rep.weakest_direction.x(), 2) + " " + FormatFixed(rep.weakest_direction.y(), 2) + " " +
                FormatFixed(rep.weakest_direction.z(), 2) + ")");
  if (!(rep.rotation_sigma_deg <= options.max_rotation_sigma_deg))
    return fail("weakly observed: rotation sigma " + FormatFixed(rep.rotation_sigma_deg, 2) + " deg");
  rep.refined = true;
  rep.reason = "ok";
  rep.final = rep.optimised;
  return rep;
}

void WriteRefineReport(const std::string& csv_path, const std::vector<std::pair<std::string, RefineReport>>& reports) {
  CsvWriter w(csv_path, {"pano_id", "refined", "reason", "score_before", "score_after", "residual_before_deg",
                         "residual_after_deg", "iterations", "E", "N", "U", "qw", "qx", "qy", "qz", "yaw_deg",
                         "pitch_deg", "roll_deg", "dpos_m", "drot_deg", "position_sigma_m", "rotation_sigma_deg",
                         "seconds"});
  for (const auto& [id, r] : reports) {
    const Pose& p = r.optimised;
    const Quat q = p.Quaternion();
    const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(p.world_from_cam);
    std::string reason = r.reason;
    std::replace(reason.begin(), reason.end(), ',', ';');  // CSV without quoting
    w.Row({id, r.refined ? "1" : "0", reason, FormatFixed(r.score_before, 4), FormatFixed(r.score_after, 4),
           FormatFixed(r.median_residual_before_deg, 4), FormatFixed(r.median_residual_after_deg, 4),
           std::to_string(r.iterations), FormatFixed(p.position.x(), 4), FormatFixed(p.position.y(), 4),
           FormatFixed(p.position.z(), 4), FormatFixed(q.w(), 9), FormatFixed(q.x(), 9), FormatFixed(q.y(), 9),
           FormatFixed(q.z(), 9), FormatFixed(ypr.yaw_deg, 4), FormatFixed(ypr.pitch_deg, 4),
           FormatFixed(ypr.roll_deg, 4), FormatFixed((p.position - r.initial.position).norm(), 4),
           FormatFixed(RotationAngleDeg(r.initial.world_from_cam, p.world_from_cam), 4),
           FormatFixed(r.position_sigma_m, 4), FormatFixed(r.rotation_sigma_deg, 4), FormatFixed(r.seconds, 3)});
  }
  w.Close();
}

}  // namespace mavloc
