// mavloc-bench solvers: robust PnP peers on IDENTICAL correspondences.
//
// Scenes like the drone's: a 640 x 360 pinhole (fx = fy = 558 px) looking
// at one or two facade planes (a street corner) 8-20 m away, turned up to
// 50 deg, with +-0.3 m relief (window recesses, balconies); every point is
// 5-30 m deep. Inliers get 1 px Gaussian pixel noise; outliers are the same
// 3D points paired with uniformly random pixels (wrong matches). Every
// method sees the same points in its natural input format (converted before
// the clock starts), the same 2 px reprojection threshold, the same
// confidence and at most 10000 iterations.
//
// Methods are interleaved trial by trial with a rotating start (trial t runs
// method (t + k) mod M as its k-th), so that machine drift and cache order
// cancel; time ratios are against OpenCV USAC MAGSAC++ in the same run.
// Failure: no pose, or a pose more than 1 m or 5 deg from the truth.
//
// Peers: OpenCV 4.6 cv::solvePnPRansac (SOLVEPNP_EPNP, SOLVEPNP_P3P,
// SOLVEPNP_SQPNP with its classic RANSAC; USAC_MAGSAC: D. Barath et al.,
// "MAGSAC++", CVPR 2020, in OpenCV's USAC framework); OpenGV (L. Kneip,
// P. Furgale, ICRA 2014) central absolute-pose RANSAC with Kneip's P3P
// (CVPR 2011), raw and followed by its non-linear refinement on the
// inliers; ours: common/absolute_pose.h (LO-RANSAC over Lambda Twist P3P or
// EPnP on 4 points, LM refinement and the analytic covariance, which is part
// of every call).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "common/absolute_pose.h"
#include "common/error.h"
#include "common/random.h"
#include "common/rotation.h"
#include "tools/bench/bench_util.h"

#ifdef MAVLOC_HAVE_OPENGV
#include <opengv/absolute_pose/CentralAbsoluteAdapter.hpp>
#include <opengv/absolute_pose/methods.hpp>
#include <opengv/sac/Ransac.hpp>
#include <opengv/sac_problems/absolute_pose/AbsolutePoseSacProblem.hpp>
#endif

namespace mavloc::bench {
namespace {

constexpr double kFx = 558.0, kFy = 558.0, kCx = 320.0, kCy = 180.0;
constexpr int kWidth = 640, kHeight = 360;
constexpr double kThresholdPx = 2.0;
constexpr int kMaxIterations = 10000;
constexpr double kFailPositionM = 1.0, kFailRotationDeg = 5.0;

// One trial's correspondences in every method's input format.
struct Scene {
  Pose truth;
  int n = 0;
  // ours
  std::vector<Vec2> normalized;
  std::vector<Vec3> world;
  // OpenCV
  std::vector<cv::Point3d> cv_world;
  std::vector<cv::Point2d> cv_pixels;
  // OpenGV: unit bearings in the camera frame
  std::vector<Vec3> bearings;
};

Scene MakeScene(int n, double outlier_ratio, uint64_t& rng) {
  Scene s;
  s.n = n;
  // Camera: somewhere in a local frame (points are relative to the tile
  // origin in the runtime), 5-15 m up, level-ish, any heading.
  const YawPitchRoll ypr{RandomUniform(rng, -180, 180), RandomUniform(rng, -30, 10), RandomUniform(rng, -5, 5)};
  s.truth.world_from_cam = WorldFromCamFromBody(WorldFromBody(ypr));
  s.truth.position = Vec3(RandomUniform(rng, -200, 200), RandomUniform(rng, -200, 200), RandomUniform(rng, 5, 15));
  // Facades in the camera frame: m . p = d, m = (sin a, 0, cos a).
  const int planes = RandomUniform01(rng) < 0.5 ? 1 : 2;
  Vec3 normal[2];
  double distance[2];
  for (int k = 0; k < planes; ++k) {
    const double a = DegToRad(RandomUniform(rng, -50, 50));
    normal[k] = Vec3(std::sin(a), 0, std::cos(a));
    distance[k] = RandomUniform(rng, 8, 20);
  }
  const int outliers = static_cast<int>(std::lround(outlier_ratio * n));
  s.normalized.resize(n);
  s.world.resize(n);
  s.cv_world.resize(n);
  s.cv_pixels.resize(n);
  s.bearings.resize(n);
  for (int i = 0; i < n; ++i) {
    Vec3 p_cam;
    for (int attempt = 0;; ++attempt) {
      const double u = RandomUniform(rng, 0, kWidth), v = RandomUniform(rng, 0, kHeight);
      const Vec3 ray((u - kCx) / kFx, (v - kCy) / kFy, 1.0);
      const int k = static_cast<int>(RandomIndex(rng, planes));
      const double denom = normal[k].dot(ray);
      if (denom <= 1e-3) continue;
      p_cam = ray * (distance[k] / denom) + normal[k] * RandomUniform(rng, -0.3, 0.3);
      if (p_cam.z() >= 5 && p_cam.z() <= 30) break;
      if (attempt > 1000) {  // a plane turned so that nothing is 5-30 m deep: take any depth
        p_cam = ray * RandomUniform(rng, 5, 30);
        break;
      }
    }
    const Vec3 X = s.truth.WorldFromCam(p_cam);
    double u = kFx * p_cam.x() / p_cam.z() + kCx + RandomGaussian(rng);
    double v = kFy * p_cam.y() / p_cam.z() + kCy + RandomGaussian(rng);
    s.world[i] = X;
    s.cv_world[i] = cv::Point3d(X.x(), X.y(), X.z());
    s.cv_pixels[i] = cv::Point2d(u, v);
  }
  // Outliers: random distinct indices get random pixels.
  std::vector<int> index(n);
  for (int i = 0; i < n; ++i) index[i] = i;
  for (int j = 0; j < outliers; ++j) {
    const int pick = j + static_cast<int>(RandomIndex(rng, static_cast<uint32_t>(n - j)));
    std::swap(index[j], index[pick]);
    s.cv_pixels[index[j]] = cv::Point2d(RandomUniform(rng, 0, kWidth), RandomUniform(rng, 0, kHeight));
  }
  for (int i = 0; i < n; ++i) {
    s.normalized[i] = Vec2((s.cv_pixels[i].x - kCx) / kFx, (s.cv_pixels[i].y - kCy) / kFy);
    s.bearings[i] = Vec3(s.normalized[i].x(), s.normalized[i].y(), 1.0).normalized();
  }
  return s;
}

struct Estimate {
  bool has_pose = false;
  Pose pose;
};

struct Method {
  std::string name;
  std::function<Estimate(const Scene&, uint64_t&)> run;
};

Estimate FromOpenCv(bool ok, const cv::Mat& rvec, const cv::Mat& tvec) {
  Estimate e;
  if (!ok || rvec.empty() || tvec.empty()) return e;
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Mat3 cam_from_world;
  Vec3 t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) cam_from_world(r, c) = R.at<double>(r, c);
    t(r) = tvec.at<double>(r);
  }
  if (!cam_from_world.allFinite() || !t.allFinite()) return e;
  e.has_pose = true;
  e.pose.world_from_cam = cam_from_world.transpose();
  e.pose.position = -cam_from_world.transpose() * t;
  return e;
}

std::vector<Method> MakeMethods(double confidence, int capacity, bool* have_opengv) {
  std::vector<Method> methods;
  const cv::Matx33d K(kFx, 0, kCx, 0, kFy, kCy, 0, 0, 1);
  auto opencv = [&](const std::string& name, int flags) {
    methods.push_back({name, [K, flags, confidence](const Scene& s, uint64_t&) {
                         cv::Mat rvec, tvec;
                         std::vector<int> inliers;
                         bool ok = false;
                         try {
                           ok = cv::solvePnPRansac(s.cv_world, s.cv_pixels, K, cv::noArray(), rvec, tvec, false,
                                                   kMaxIterations, static_cast<float>(kThresholdPx), confidence,
                                                   inliers, flags);
                         } catch (const cv::Exception&) {
                           ok = false;  // counted as a failure (no pose)
                         }
                         return FromOpenCv(ok, rvec, tvec);
                       }});
  };
  // Ours: one estimator per minimal solver, allocated before the clock.
  auto ours = [&](const std::string& name, MinimalSolver solver) {
    auto estimator = std::make_shared<AbsolutePoseEstimator>(capacity);
    auto mask = std::make_shared<std::vector<uint8_t>>(capacity);
    AbsolutePoseOptions options;
    options.max_reprojection_error_px = kThresholdPx;
    options.focal_px = kFx;
    options.minimal_solver = solver;
    options.ransac.confidence = confidence;
    options.ransac.max_iterations = kMaxIterations;
    std::string why;
    if (!options.Check(&why)) throw InputError("solvers", "pose options: " + why);
    methods.push_back({name, [estimator, mask, options](const Scene& s, uint64_t& rng) {
                         const AbsolutePoseResult r =
                             estimator->Estimate(s.normalized.data(), s.world.data(), s.n, nullptr, options,
                                                 SteadyTime::max(), rng, mask->data());
                         Estimate e;
                         e.has_pose = r.success;
                         e.pose = r.world_from_cam;
                         return e;
                       }});
  };
  ours("mavloc P3P LO-RANSAC + LM", MinimalSolver::kP3P);
  ours("mavloc EPnP4 LO-RANSAC + LM", MinimalSolver::kEPnP4);
  opencv("OpenCV USAC MAGSAC++", cv::USAC_MAGSAC);
  opencv("OpenCV RANSAC EPnP", cv::SOLVEPNP_EPNP);
  opencv("OpenCV RANSAC P3P", cv::SOLVEPNP_P3P);
  opencv("OpenCV RANSAC SQPnP", cv::SOLVEPNP_SQPNP);
#ifdef MAVLOC_HAVE_OPENGV
  *have_opengv = true;
  auto opengv_method = [&](const std::string& name, bool refine) {
    // OpenGV's threshold is 1 - cos(angle between bearings); 2 px at fx.
    const double threshold = 1.0 - std::cos(std::atan(kThresholdPx / kFx));
    methods.push_back({name, [threshold, refine, confidence](const Scene& s, uint64_t&) {
                         using opengv::absolute_pose::CentralAbsoluteAdapter;
                         using Problem = opengv::sac_problems::absolute_pose::AbsolutePoseSacProblem;
                         opengv::bearingVectors_t bearings(s.bearings.begin(), s.bearings.end());
                         opengv::points_t points(s.world.begin(), s.world.end());
                         CentralAbsoluteAdapter adapter(bearings, points);
                         opengv::sac::Ransac<Problem> ransac;
                         ransac.sac_model_ = std::make_shared<Problem>(adapter, Problem::KNEIP);
                         ransac.threshold_ = threshold;
                         ransac.max_iterations_ = kMaxIterations;
                         ransac.probability_ = confidence;
                         Estimate e;
                         if (!ransac.computeModel()) return e;
                         opengv::transformation_t T = ransac.model_coefficients_;
                         if (refine && ransac.inliers_.size() >= 6) {
                           adapter.setR(T.block<3, 3>(0, 0));
                           adapter.sett(T.col(3));
                           T = opengv::absolute_pose::optimize_nonlinear(adapter, ransac.inliers_);
                         }
                         // OpenGV: R rotates camera into world, t is the camera centre.
                         e.pose.world_from_cam = T.block<3, 3>(0, 0);
                         e.pose.position = T.col(3);
                         e.has_pose = e.pose.world_from_cam.allFinite() && e.pose.position.allFinite();
                         return e;
                       }});
  };
  opengv_method("OpenGV RANSAC Kneip P3P", false);
  opengv_method("OpenGV RANSAC Kneip P3P + NL refine", true);
#else
  *have_opengv = false;
#endif
  return methods;
}

std::vector<double> ParseList(const std::string& text) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0') throw InputError("arguments", "not a number list: '" + text + "'");
    out.push_back(v);
  }
  return out;
}

// CPU time of the whole process (all threads, so that a peer's hidden
// worker threads count), in ms: steadier than wall time on a shared machine.
double ProcessCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

struct Samples {
  std::vector<double> ms, wall_ms, rotation_deg, position_m;
  int failures = 0, trials = 0;
};

}  // namespace

int RunSolvers(const Args& args) {
  const int trials = static_cast<int>(args.Number("trials", 30));
  const uint64_t seed = static_cast<uint64_t>(args.Number("seed", 1));
  const double confidence = args.Number("confidence", 0.99);
  const std::vector<double> sizes = ParseList(args.Get("points", "100,500,2000"));
  const std::vector<double> outlier_pcts = ParseList(args.Get("outliers", "0,20,50,80"));
  if (trials < 1) throw InputError("arguments", "--trials must be >= 1");
  int capacity = 0;
  for (double n : sizes) capacity = std::max(capacity, static_cast<int>(n));

  bool have_opengv = false;
  std::vector<Method> methods = MakeMethods(confidence, capacity, &have_opengv);
  if (!have_opengv)
    std::fprintf(stderr, "mavloc-bench solvers: OpenGV not found at configure time (libopengv-dev): its rows are skipped\n");
  const int M = static_cast<int>(methods.size());
  const int reference = 2;  // OpenCV USAC MAGSAC++

  Table table;
  table.header = {"points", "outliers", "method", "median CPU ms", "p99 CPU ms", "median wall ms", "time / USAC",
                  "median rot err deg",
                  "median pos err m", "failures"};
  Table summary;
  summary.header = {"points", "outliers", "best mavloc", "CPU ms", "USAC CPU ms", "mavloc / USAC time", "failures mavloc",
                    "failures USAC", "pos err mavloc / USAC", "target: as fast, as accurate"};
  int targets_met = 0, targets_total = 0;
  for (double n_d : sizes) {
    for (double pct : outlier_pcts) {
      const int n = static_cast<int>(n_d);
      uint64_t scene_rng = seed * 1000003ULL + static_cast<uint64_t>(n) * 101 + static_cast<uint64_t>(pct);
      std::vector<Samples> samples(M);
      const int warmup = 2;
      for (int t = 0; t < trials + warmup; ++t) {
        const Scene scene = MakeScene(n, pct / 100.0, scene_rng);
        for (int k = 0; k < M; ++k) {
          const int m = (t + k) % M;
          uint64_t rng = seed ^ (static_cast<uint64_t>(t) * 0x9E3779B97F4A7C15ULL);
          const double cpu0 = ProcessCpuMs();
          const auto t0 = std::chrono::steady_clock::now();
          const Estimate e = methods[m].run(scene, rng);
          const auto t1 = std::chrono::steady_clock::now();
          const double cpu1 = ProcessCpuMs();
          if (t < warmup) continue;
          Samples& s = samples[m];
          ++s.trials;
          s.ms.push_back(cpu1 - cpu0);
          s.wall_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
          if (!e.has_pose) {
            ++s.failures;
            continue;
          }
          const double rot = RotationAngleDeg(e.pose.world_from_cam, scene.truth.world_from_cam);
          const double pos = (e.pose.position - scene.truth.position).norm();
          s.rotation_deg.push_back(rot);
          s.position_m.push_back(pos);
          if (!(rot <= kFailRotationDeg && pos <= kFailPositionM)) ++s.failures;
        }
      }
      const double ref_ms = QuantileOf(samples[reference].ms, 0.5);
      auto fail_pct = [](const Samples& s) { return 100.0 * s.failures / std::max(1, s.trials); };
      auto med = [](const std::vector<double>& v) { return v.empty() ? std::nan("") : QuantileOf(v, 0.5); };
      for (int m = 0; m < M; ++m) {
        const Samples& s = samples[m];
        const double ms = QuantileOf(s.ms, 0.5);
        table.rows.push_back({Fmt("%d", n), Fmt("%.0f%%", pct), methods[m].name, Fmt("%.3f", ms),
                              Fmt("%.3f", QuantileOf(s.ms, 0.99)), Fmt("%.3f", QuantileOf(s.wall_ms, 0.5)),
                              Fmt("%.2fx", ms / ref_ms),
                              Fmt("%.3f", med(s.rotation_deg)), Fmt("%.3f", med(s.position_m)),
                              Fmt("%.0f%%", fail_pct(s))});
      }
      // The better of our two minimal solvers (by failures, then time).
      int best = 0;
      for (int m = 1; m < 2; ++m) {
        const double fm = fail_pct(samples[m]), fb = fail_pct(samples[best]);
        if (fm < fb || (fm == fb && QuantileOf(samples[m].ms, 0.5) < QuantileOf(samples[best].ms, 0.5))) best = m;
      }
      const double ours_ms = QuantileOf(samples[best].ms, 0.5);
      const double ratio = ours_ms / ref_ms;
      const double pos_ratio = med(samples[best].position_m) / med(samples[reference].position_m);
      const bool faster = ratio <= 1.0;
      const bool accurate = fail_pct(samples[best]) <= fail_pct(samples[reference]) &&
                            !(pos_ratio > 1.1);  // 10% slack: medians of 1 px noise scatter that much
      ++targets_total;
      targets_met += faster && accurate;
      std::string verdict = faster && accurate ? "met" : "missed:";
      if (!faster) verdict += Fmt(" %.2fx slower", ratio);
      if (!accurate) verdict += Fmt(" less accurate (failures %.0f%% vs %.0f%%, pos err x%.2f)",
                                    fail_pct(samples[best]), fail_pct(samples[reference]), pos_ratio);
      summary.rows.push_back({Fmt("%d", n), Fmt("%.0f%%", pct), methods[best].name, Fmt("%.3f", ours_ms),
                              Fmt("%.3f", ref_ms), Fmt("%.2fx", ratio), Fmt("%.0f%%", fail_pct(samples[best])),
                              Fmt("%.0f%%", fail_pct(samples[reference])), Fmt("%.2f", pos_ratio), verdict});
      std::fprintf(stderr, "mavloc-bench solvers: %d points, %.0f%% outliers done\n", n, pct);
    }
  }
  std::ostringstream text;
  text << "### Robust PnP on identical correspondences\n\n"
       << Fmt("%d trials per row (after 2 warm-up trials), seed %llu; 640x360 pinhole fx 558, facade points 5-30 m "
              "deep, 1 px noise, times are process CPU time per call (all threads; the machine is shared, wall times "
              "carry other jobs' preemption, median wall ms shown for reference), threshold %.0f px, confidence %.2f, at most %d iterations for every method; "
              "methods interleaved trial by trial with a rotating start; time / USAC is the ratio of median CPU times to "
              "OpenCV USAC MAGSAC++ in the same run; median errors over the trials that returned a pose; "
              "failure = no pose or > %.0f m / %.0f deg.%s\n\n",
              trials, static_cast<unsigned long long>(seed), kThresholdPx, confidence, kMaxIterations, kFailPositionM,
              kFailRotationDeg, have_opengv ? "" : " OpenGV rows skipped: libopengv-dev not found at configure time.")
       << "Summary: the better of our two minimal solvers against OpenCV USAC MAGSAC++ (target: at least as fast at "
          "equal or better accuracy; accuracy = failure rate no higher and median position error at most 10% "
          "higher)\n\n"
       << summary.Markdown() << "\n"
       << Fmt("Target met in %d of %d configurations.\n\n", targets_met, targets_total) << "All methods\n\n"
       << table.Markdown() << "\n";
  Publish(args.Get("out"), "solvers", text.str());
  return 0;
}

}  // namespace mavloc::bench
