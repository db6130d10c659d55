// Tests of the robust absolute pose: LO-RANSAC (ransac.h) over P3P / EPnP
// through AbsolutePoseEstimator (absolute_pose.h): pose recovery under 0-80%
// outliers, refusal of degenerate input, termination reasons, determinism
// and zero heap allocation per call. Seeds are printed on failure;
// MAVLOC_TEST_SEED=<n> replays from another base seed.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <new>
#include <string>
#include <vector>

#include "common/absolute_pose.h"
#include "common/random.h"
#include "common/ransac.h"
#include "common/rotation.h"
#include "tests/support/alloc_counter.h"

namespace {
int* volatile g_sink = nullptr;
}

namespace mavloc {
namespace {

uint64_t BaseSeed() {
  const char* s = std::getenv("MAVLOC_TEST_SEED");
  return s ? std::strtoull(s, nullptr, 10) : 20261213ull;
}
std::string SeedTrace(uint64_t seed) {
  return "seed=" + std::to_string(seed) + " (MAVLOC_TEST_SEED base " + std::to_string(BaseSeed()) + ")";
}

constexpr double kFocalPx = 558.0;
constexpr double kCx = 319.5, kCy = 179.5;

struct Scene {
  Pose truth;
  std::vector<Vec3> X;
  std::vector<Vec2> x;
  std::vector<uint8_t> is_inlier;
  std::vector<float> score;
};

Vec2 RandomImagePointNormalized(uint64_t& rng) {
  return Vec2((RandomUniform(rng, 0, 639) - kCx) / kFocalPx, (RandomUniform(rng, 0, 359) - kCy) / kFocalPx);
}

// n matches, a share of outliers (random image point for a true 3D point,
// as a wrong descriptor match gives), pixel noise on the inliers. World
// coordinates near a Swiss LV03 origin, to exercise the re-centring.
// planar: all points on one facade plane.
Scene MakeScene(uint64_t& rng, int n, double outlier_ratio, double noise_px, bool planar) {
  Scene s;
  const YawPitchRoll ypr{RandomUniform(rng, -180, 180), RandomUniform(rng, -20, 20), RandomUniform(rng, -8, 8)};
  s.truth.world_from_cam = WorldFromCamFromBody(WorldFromBody(ypr));
  s.truth.position = Vec3(683000 + RandomUniform(rng, -500, 500), 247000 + RandomUniform(rng, -500, 500),
                          400 + RandomUniform(rng, 5, 15));
  const double dist = RandomUniform(rng, 8, 30);
  const Vec3 normal_cam = Eigen::AngleAxisd(DegToRad(RandomUniform(rng, -50, 50)), Vec3(0, 1, 0)) * Vec3(0, 0, -1);
  const int num_out = static_cast<int>(std::lround(outlier_ratio * n));
  for (int i = 0; i < n; ++i) {
    const Vec2 xn = RandomImagePointNormalized(rng);
    const Vec3 ray(xn.x(), xn.y(), 1);
    const double depth = planar ? normal_cam.dot(Vec3(0, 0, dist)) / normal_cam.dot(ray) : RandomUniform(rng, 5, 40);
    s.X.push_back(s.truth.WorldFromCam(depth * ray));
    const bool outlier = i < num_out;
    s.x.push_back(outlier ? RandomImagePointNormalized(rng)
                          : Vec2(xn + Vec2(RandomGaussian(rng), RandomGaussian(rng)) * (noise_px / kFocalPx)));
    s.is_inlier.push_back(outlier ? 0 : 1);
    // Match scores: inliers tend to score higher (for progressive sampling).
    s.score.push_back(static_cast<float>(RandomUniform01(rng) + (outlier ? 0.0 : 0.7)));
  }
  // Shuffle so that outliers are not a prefix.
  for (int i = n - 1; i > 0; --i) {
    const int j = static_cast<int>(RandomIndex(rng, static_cast<uint32_t>(i + 1)));
    std::swap(s.X[i], s.X[j]);
    std::swap(s.x[i], s.x[j]);
    std::swap(s.is_inlier[i], s.is_inlier[j]);
    std::swap(s.score[i], s.score[j]);
  }
  return s;
}

SteadyTime FarDeadline() { return std::chrono::steady_clock::now() + std::chrono::seconds(30); }

AbsolutePoseOptions DefaultOptions() {
  AbsolutePoseOptions o;
  o.focal_px = kFocalPx;
  o.max_reprojection_error_px = 2.0;
  o.ransac.confidence = 0.99;
  return o;
}

TEST(Ransac, RequiredIterationsFollowTheFormula) {
  EXPECT_EQ(RansacRequiredIterations(100, 100, 3, 0.99, 10000), 1);
  // w = 0.5, s = 3: log(0.01) / log(1 - 0.125) = 34.5
  EXPECT_EQ(RansacRequiredIterations(50, 100, 3, 0.99, 10000), 35);
  // w = 0.2, s = 3: log(0.01) / log(0.992) = 573.3
  EXPECT_EQ(RansacRequiredIterations(20, 100, 3, 0.99, 10000), 574);
  EXPECT_EQ(RansacRequiredIterations(0, 100, 3, 0.99, 777), 777);
  RansacOptions o;
  std::string why;
  EXPECT_TRUE(o.Check(&why));
  o.confidence = 1.0;
  EXPECT_FALSE(o.Check(&why));
  EXPECT_FALSE(why.empty());
}

// A stand-in estimator for the scoring: the "model" is which data points
// it fits (1: inlier, error 0; 0: outlier, error inf); counts the
// evaluations.
struct MaskModelEstimator {
  using Model = const std::vector<uint8_t>*;
  static constexpr int kSampleSize = 1;
  static constexpr int kMaxModels = 1;
  int n = 0;
  mutable long evaluations = 0;
  int NumData() const { return n; }
  double SquaredError(const Model& m, int i) const {
    ++evaluations;
    return (*m)[static_cast<size_t>(i)] ? 0.0 : std::numeric_limits<double>::infinity();
  }
};

std::vector<uint8_t> RandomMask(uint64_t& rng, int n, double inlier_ratio, bool grouped_at_end) {
  std::vector<uint8_t> m(static_cast<size_t>(n), 0);
  const int k = static_cast<int>(std::lround(inlier_ratio * n));
  if (grouped_at_end) {
    for (int i = n - k; i < n; ++i) m[static_cast<size_t>(i)] = 1;
  } else {
    for (int i = 0; i < n; ++i) m[static_cast<size_t>(i)] = RandomUniform01(rng) < inlier_ratio ? 1 : 0;
  }
  return m;
}

// The statistical bail-out (Capel, BMVC 2005): a bad model is given up after
// a few dozen points instead of most of the data, a clearly better model
// than the best is not, even when its inliers are grouped at the end of the
// data (matches pooled cutout by cutout): the scoring order is scrambled.
TEST(Ransac, BailOutDropsBadModelsEarlyButNeverABetterOne) {
  const uint64_t seed = BaseSeed() + 17;
  SCOPED_TRACE(SeedTrace(seed));
  uint64_t rng = seed;
  MaskModelEstimator est;
  est.n = 2000;
  const double t2 = 4.0;
  const int best_inliers = 400;                    // 20%: the 80%-outlier case
  const double best_score = (2000 - 400) * t2;     // MSAC: outliers cost t^2
  long bad_evaluations = 0;
  for (int trial = 0; trial < 50; ++trial) {
    const std::vector<uint8_t> bad = RandomMask(rng, est.n, 0.02, false);
    const MaskModelEstimator::Model m = &bad;
    int count = 0;
    est.evaluations = 0;
    const double score = ransac_detail::Score(est, m, t2, best_score, &count, best_inliers);
    EXPECT_FALSE(score < best_score);
    bad_evaluations += est.evaluations;
  }
  std::printf("a 2%%-inlier model scored on %.0f of 2000 points on average\n", bad_evaluations / 50.0);
  EXPECT_LT(bad_evaluations / 50.0, 100.0);
  // A model a little better (23% against 20%) is lost now and then (each
  // check fails it with a probability below 0.1%: about 0.5% of such
  // models over the 120 checks); a clearly better one (30%) never.
  int slightly_lost = 0, clearly_lost = 0;
  for (int trial = 0; trial < 200; ++trial) {
    for (const double ratio : {0.23, 0.30}) {
      const std::vector<uint8_t> better = RandomMask(rng, est.n, ratio, trial % 2 == 0);
      const MaskModelEstimator::Model m = &better;
      int count = 0;
      const double score = ransac_detail::Score(est, m, t2, best_score, &count, best_inliers);
      if (!(score < best_score)) ++(ratio < 0.25 ? slightly_lost : clearly_lost);
    }
  }
  EXPECT_LE(slightly_lost, 4);  // 2% of 200
  EXPECT_EQ(clearly_lost, 0);
  // Without a best model the test is off: every point is scored.
  const std::vector<uint8_t> bad = RandomMask(rng, est.n, 0.02, false);
  const MaskModelEstimator::Model m = &bad;
  int count = 0;
  est.evaluations = 0;
  ransac_detail::Score(est, m, t2, std::numeric_limits<double>::infinity(), &count, 0);
  EXPECT_EQ(est.evaluations, est.n);
}

struct Case {
  double outlier_ratio;
  bool planar;
  MinimalSolver solver;
};

TEST(AbsolutePose, RecoversThePoseUnderOutliers) {
  AbsolutePoseEstimator est(500);
  std::vector<uint8_t> mask(500);
  const Case cases[] = {{0.0, false, MinimalSolver::kP3P},   {0.5, false, MinimalSolver::kP3P},
                        {0.8, false, MinimalSolver::kP3P},   {0.8, true, MinimalSolver::kP3P},
                        {0.5, false, MinimalSolver::kEPnP4}, {0.5, true, MinimalSolver::kEPnP4}};
  for (const Case& c : cases) {
    int ok = 0;
    double worst_pos = 0, worst_rot = 0, sum_iters = 0;
    const int trials = 30;
    for (int t = 0; t < trials; ++t) {
      uint64_t seed = BaseSeed() * 3 + 100 * static_cast<int>(10 * c.outlier_ratio) + t + (c.planar ? 7000 : 0),
               rng = seed;
      SCOPED_TRACE(SeedTrace(seed) + " outliers=" + std::to_string(c.outlier_ratio) +
                   (c.planar ? " planar" : "") + (c.solver == MinimalSolver::kP3P ? " P3P" : " EPnP4"));
      const int n = 200;
      const Scene s = MakeScene(rng, n, c.outlier_ratio, 0.7, c.planar);
      AbsolutePoseOptions o = DefaultOptions();
      o.minimal_solver = c.solver;
      const AbsolutePoseResult r = est.Estimate(s.x.data(), s.X.data(), n, nullptr, o, FarDeadline(), rng, mask.data());
      ASSERT_TRUE(r.success) << ToString(r.termination);
      EXPECT_EQ(r.termination, RansacTermination::kConverged);
      const double pos = (r.world_from_cam.position - s.truth.position).norm();
      const double rot = RotationAngleDeg(r.world_from_cam.world_from_cam, s.truth.world_from_cam);
      worst_pos = std::max(worst_pos, pos);
      worst_rot = std::max(worst_rot, rot);
      sum_iters += r.iterations;
      EXPECT_LT(pos, 0.5);
      EXPECT_LT(rot, 1.0);
      // Inlier mask: most true inliers found, almost no outlier accepted.
      int true_pos = 0, false_pos = 0, num_true = 0;
      for (int i = 0; i < n; ++i) {
        num_true += s.is_inlier[i];
        true_pos += mask[i] && s.is_inlier[i];
        false_pos += mask[i] && !s.is_inlier[i];
      }
      EXPECT_GE(true_pos, 0.85 * num_true);
      EXPECT_LE(false_pos, 0.05 * n);
      EXPECT_EQ(r.num_inliers, true_pos + false_pos);
      EXPECT_TRUE(r.covariance_valid);
      ok += pos < 0.5;
    }
    std::printf("outliers %.0f%% %s %s: %d/%d within 0.5 m, worst %.3f m %.3f deg, mean iterations %.0f\n",
                100 * c.outlier_ratio, c.planar ? "planar " : "general", c.solver == MinimalSolver::kP3P ? "P3P  " : "EPnP4",
                ok, trials, worst_pos, worst_rot, sum_iters / trials);
  }
}

// Mean position errors of two option sets on the same random scenes (n
// points, this share of outliers, 1 px noise), each run from the same RNG
// state; scene t's seed is seed_base + t. check, if given, sees every
// scene's pair of results.
struct PairedErrors {
  double first = 0, second = 0;  // means over the trials
};
PairedErrors MeanPositionErrors(
    int n, double outliers, int trials, uint64_t seed_base, const AbsolutePoseOptions& first,
    const AbsolutePoseOptions& second,
    const std::function<void(const Scene&, const AbsolutePoseResult&, const AbsolutePoseResult&)>& check = {}) {
  AbsolutePoseEstimator est(n);
  std::vector<uint8_t> mask(static_cast<size_t>(n));
  PairedErrors e;
  for (int t = 0; t < trials; ++t) {
    const uint64_t seed = seed_base + static_cast<uint64_t>(t);
    SCOPED_TRACE(SeedTrace(seed));
    uint64_t rng = seed;
    const Scene s = MakeScene(rng, n, outliers, 1.0, false);
    uint64_t r1 = seed, r2 = seed;
    const AbsolutePoseResult a = est.Estimate(s.x.data(), s.X.data(), n, nullptr, first, FarDeadline(), r1, mask.data());
    const AbsolutePoseResult b = est.Estimate(s.x.data(), s.X.data(), n, nullptr, second, FarDeadline(), r2, mask.data());
    if (!a.success || !b.success) {
      ADD_FAILURE() << "no pose";
      continue;
    }
    if (check) check(s, a, b);
    e.first += (a.world_from_cam.position - s.truth.position).norm() / trials;
    e.second += (b.world_from_cam.position - s.truth.position).norm() / trials;
  }
  return e;
}

// The final polish repeated on the polished model's inliers (the pose's
// default, AbsolutePoseOptions::polish_rounds) is more accurate than one
// polish, over random scenes with 20% outliers and 100 points (where one
// polish was 1.21x USAC MAGSAC++'s position error); negative counts are
// refused.
TEST(AbsolutePose, RepeatedFinalPolishIsMoreAccurate) {
  AbsolutePoseOptions once = DefaultOptions();
  once.final_inlier_sigmas = 0;  // the polish alone, before the final refit's own reselection
  once.polish_rounds = 1;
  AbsolutePoseOptions repeated = once;
  repeated.polish_rounds = 4;
  const PairedErrors e = MeanPositionErrors(100, 0.2, 120, BaseSeed() * 7, once, repeated);
  std::printf("mean position error: one polish %.4f m, repeated %.4f m\n", e.first, e.second);
  EXPECT_LT(e.second, 0.95 * e.first);  // measured: 11-15% lower at seeds 1-8
  AbsolutePoseOptions bad = DefaultOptions();
  bad.polish_rounds = -1;
  EXPECT_FALSE(bad.Check(nullptr));
  RansacOptions r;
  r.final_polish_rounds = -1;
  EXPECT_FALSE(r.Check(nullptr));
}

TEST(AbsolutePose, TruncatedRayleighSigmaRecoversTheNoise) {
  // Residuals of 2D Gaussian noise cut at a threshold, as a RANSAC inlier
  // set is: the truncation's moment gives sigma back from the mean |r|^2.
  uint64_t rng = BaseSeed() * 13 + 1;
  SCOPED_TRACE(SeedTrace(BaseSeed() * 13 + 1));
  for (double sigma : {0.3, 0.6, 1.0, 1.3}) {
    const double t2 = 4.0;  // a 2 px threshold
    double sum = 0;
    int kept = 0;
    for (int i = 0; i < 20000; ++i) {
      const double ex = sigma * RandomGaussian(rng), ey = sigma * RandomGaussian(rng);
      const double r2 = ex * ex + ey * ey;
      if (r2 < t2) {
        sum += r2;
        ++kept;
      }
    }
    const double naive = std::sqrt(sum / kept / 2);  // ignores the cut: biased low
    const double estimate = TruncatedRayleighSigma(sum / kept, t2);
    EXPECT_NEAR(estimate, sigma, 0.03 * sigma) << "sigma " << sigma;
    if (sigma >= 1.0) EXPECT_LT(naive, 0.9 * sigma);  // the cut matters here
  }
  EXPECT_EQ(TruncatedRayleighSigma(0.0, 4.0), 0.0);
  // Residuals spread over the whole disc carry no scale: finite, not infinite.
  EXPECT_TRUE(std::isfinite(TruncatedRayleighSigma(2.0, 4.0)));
}

// The final refit over the points within 3.5 sigma of the estimated noise
// (AbsolutePoseOptions::final_inlier_sigmas) against the RANSAC inliers at
// the 2 px threshold, with 1 px noise (where the threshold cuts 14% of the
// inliers): random scenes of 100 points with 20% and 80% outliers.
TEST(AbsolutePose, NoiseAdaptiveFinalRefitIsMoreAccurate) {
  AbsolutePoseOptions fixed = DefaultOptions();
  fixed.final_inlier_sigmas = 0;
  AbsolutePoseOptions adaptive = DefaultOptions();
  adaptive.final_inlier_sigmas = 3.5;
  adaptive.final_refit_rounds = 3;
  for (double outliers : {0.2, 0.8}) {
    const PairedErrors e = MeanPositionErrors(
        100, outliers, outliers > 0.5 ? 60 : 120, BaseSeed() * 11 + static_cast<uint64_t>(1000 * outliers), fixed,
        adaptive, [](const Scene& s, const AbsolutePoseResult&, const AbsolutePoseResult& b) {
          EXPECT_LT((b.world_from_cam.position - s.truth.position).norm(), 1.0);
        });
    std::printf("%.0f%% outliers: mean position error fixed set %.4f m, noise-adaptive %.4f m\n", 100 * outliers,
                e.first, e.second);
    EXPECT_LT(e.second, 0.9 * e.first) << 100 * outliers << "% outliers";
  }
  AbsolutePoseOptions bad = DefaultOptions();
  bad.final_inlier_sigmas = -1;
  EXPECT_FALSE(bad.Check(nullptr));
  bad = DefaultOptions();
  bad.final_refit_rounds = -1;
  EXPECT_FALSE(bad.Check(nullptr));
}

// Local optimisation on a strided subset of the inliers
// (AbsolutePoseOptions::lo_max_points): the final refit over every inlier
// decides the accuracy, so a small subset costs none. 1000 points, 0% and
// 50% outliers, 1 px noise; a cap of 24 (the default is 256) to make any
// loss show.
TEST(AbsolutePose, LocalOptimisationOnASubsetIsAsAccurate) {
  AbsolutePoseOptions all = DefaultOptions();
  all.lo_max_points = 0;
  AbsolutePoseOptions subset = DefaultOptions();
  subset.lo_max_points = 24;
  for (double outliers : {0.0, 0.5}) {
    const PairedErrors e = MeanPositionErrors(
        1000, outliers, 30, BaseSeed() * 17 + static_cast<uint64_t>(1000 * outliers), all, subset,
        [](const Scene&, const AbsolutePoseResult& a, const AbsolutePoseResult& b) {
          // The same inliers: at most a few at the threshold's edge differ.
          EXPECT_NEAR(b.num_inliers, a.num_inliers, 0.01 * a.num_inliers);
        });
    std::printf("%.0f%% outliers: mean position error LO on all inliers %.4f m, on 24 %.4f m\n", 100 * outliers,
                e.first, e.second);
    EXPECT_LT(e.second, 1.1 * e.first) << 100 * outliers << "% outliers";
  }
  AbsolutePoseOptions bad = DefaultOptions();
  bad.lo_max_points = 5;  // EPnP needs 6
  EXPECT_FALSE(bad.Check(nullptr));
  bad.lo_max_points = 0;
  EXPECT_TRUE(bad.Check(nullptr));
}

TEST(AbsolutePose, ProgressiveSamplingUsesMatchScores) {
  AbsolutePoseEstimator est(300);
  std::vector<uint8_t> mask(300);
  long uniform_iters = 0, progressive_iters = 0;
  for (int t = 0; t < 10; ++t) {
    uint64_t seed = BaseSeed() * 5 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const Scene s = MakeScene(rng, 300, 0.85, 0.7, false);
    AbsolutePoseOptions o = DefaultOptions();
    uint64_t r1 = seed, r2 = seed;
    const AbsolutePoseResult a = est.Estimate(s.x.data(), s.X.data(), 300, s.score.data(), o, FarDeadline(), r1, mask.data());
    o.ransac.progressive_sampling = true;
    const AbsolutePoseResult b = est.Estimate(s.x.data(), s.X.data(), 300, s.score.data(), o, FarDeadline(), r2, mask.data());
    ASSERT_TRUE(a.success);
    ASSERT_TRUE(b.success);
    EXPECT_LT((b.world_from_cam.position - s.truth.position).norm(), 0.5);
    uniform_iters += a.iterations;
    progressive_iters += b.iterations;
  }
  std::printf("85%% outliers: mean iterations uniform %ld, progressive %ld\n", uniform_iters / 10,
              progressive_iters / 10);
  EXPECT_LE(progressive_iters, uniform_iters);
}

TEST(AbsolutePose, RefusesDegenerateInput) {
  AbsolutePoseEstimator est(100);
  std::vector<uint8_t> mask(100, 7);
  uint64_t seed = BaseSeed() + 11, rng = seed;
  SCOPED_TRACE(SeedTrace(seed));
  Scene s = MakeScene(rng, 100, 0.0, 0.5, false);
  const AbsolutePoseOptions o = DefaultOptions();

  // Fewer than needed.
  AbsolutePoseResult r = est.Estimate(s.x.data(), s.X.data(), 3, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, RansacTermination::kTooFewPoints);
  EXPECT_EQ(mask[0], 0);

  // More than the capacity.
  std::vector<Vec2> many_x(101, Vec2(0, 0));
  std::vector<Vec3> many_X(101, Vec3(0, 0, 1));
  r = est.Estimate(many_x.data(), many_X.data(), 101, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_EQ(r.termination, RansacTermination::kCapacityExceeded);

  // Collinear world points.
  std::vector<Vec3> line(100);
  for (int i = 0; i < 100; ++i) line[i] = s.truth.position + Vec3(i, 0.5 * i, 10);
  r = est.Estimate(s.x.data(), line.data(), 100, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, RansacTermination::kDegenerate);

  // All correspondences duplicates of one.
  std::vector<Vec2> same_x(100, s.x[0]);
  std::vector<Vec3> same_X(100, s.X[0]);
  r = est.Estimate(same_x.data(), same_X.data(), 100, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, RansacTermination::kDegenerate);

  // NaN anywhere.
  s.X[42].z() = std::numeric_limits<double>::quiet_NaN();
  r = est.Estimate(s.x.data(), s.X.data(), 100, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.termination, RansacTermination::kInvalidInput);
  s.X[42].z() = 0;
  s.x[7].x() = std::numeric_limits<double>::infinity();
  r = est.Estimate(s.x.data(), s.X.data(), 100, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_EQ(r.termination, RansacTermination::kInvalidInput);

  // Bad options.
  AbsolutePoseOptions bad = o;
  bad.max_reprojection_error_px = -1;
  std::string why;
  EXPECT_FALSE(bad.Check(&why));
  EXPECT_FALSE(why.empty());
  r = est.Estimate(s.x.data(), s.X.data(), 100, nullptr, bad, FarDeadline(), rng, mask.data());
  EXPECT_EQ(r.termination, RansacTermination::kInvalidInput);
}

TEST(AbsolutePose, DeadlineAndIterationCapEndTheSearch) {
  AbsolutePoseEstimator est(400);
  std::vector<uint8_t> mask(400);
  uint64_t seed = BaseSeed() + 13, rng = seed;
  SCOPED_TRACE(SeedTrace(seed));
  const Scene s = MakeScene(rng, 400, 0.9, 0.7, false);
  AbsolutePoseOptions o = DefaultOptions();
  o.ransac.deadline_check_every = 4;
  // A deadline already past: stops at the first clock check.
  AbsolutePoseResult r =
      est.Estimate(s.x.data(), s.X.data(), 400, nullptr, o, std::chrono::steady_clock::now(), rng, mask.data());
  EXPECT_EQ(r.termination, RansacTermination::kDeadline);
  EXPECT_EQ(r.iterations, 4);
  // An iteration cap below what 90% outliers need.
  o.ransac.max_iterations = 20;
  o.ransac.min_iterations = 0;
  r = est.Estimate(s.x.data(), s.X.data(), 400, nullptr, o, FarDeadline(), rng, mask.data());
  EXPECT_EQ(r.iterations, 20);
  // A lucky early sample may still converge within 20 iterations.
  EXPECT_TRUE(r.termination == RansacTermination::kMaxIterations || r.termination == RansacTermination::kDegenerate ||
              (r.termination == RansacTermination::kConverged && r.success))
      << ToString(r.termination) << " inliers " << r.num_inliers;
}

TEST(AbsolutePose, SameSeedSameResultBitForBit) {
  AbsolutePoseEstimator est(300);
  std::vector<uint8_t> mask_a(300), mask_b(300);
  uint64_t seed = BaseSeed() + 17, rng = seed;
  SCOPED_TRACE(SeedTrace(seed));
  const Scene s = MakeScene(rng, 300, 0.7, 1.0, false);
  const AbsolutePoseOptions o = DefaultOptions();
  uint64_t r1 = 12345, r2 = 12345;
  const AbsolutePoseResult a = est.Estimate(s.x.data(), s.X.data(), 300, nullptr, o, FarDeadline(), r1, mask_a.data());
  const EnuYawCovariance ca = est.MonteCarloCovariance(MonteCarloCovarianceOptions{}, FarDeadline(), r1);
  const AbsolutePoseResult b = est.Estimate(s.x.data(), s.X.data(), 300, nullptr, o, FarDeadline(), r2, mask_b.data());
  const EnuYawCovariance cb = est.MonteCarloCovariance(MonteCarloCovarianceOptions{}, FarDeadline(), r2);
  ASSERT_TRUE(a.success);
  EXPECT_EQ(r1, r2);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.num_inliers, b.num_inliers);
  EXPECT_EQ(0, std::memcmp(a.world_from_cam.world_from_cam.data(), b.world_from_cam.world_from_cam.data(), 9 * sizeof(double)));
  EXPECT_EQ(0, std::memcmp(a.world_from_cam.position.data(), b.world_from_cam.position.data(), 3 * sizeof(double)));
  EXPECT_EQ(0, std::memcmp(a.enu_yaw_covariance.data(), b.enu_yaw_covariance.data(), 16 * sizeof(double)));
  EXPECT_EQ(mask_a, mask_b);
  ASSERT_TRUE(ca.valid);
  EXPECT_EQ(0, std::memcmp(ca.covariance.data(), cb.covariance.data(), 16 * sizeof(double)));
}

TEST(AbsolutePose, NoHeapAllocationPerCall) {
  AbsolutePoseEstimator est(500);
  std::vector<uint8_t> mask(500);
  uint64_t seed = BaseSeed() + 19, rng = seed;
  SCOPED_TRACE(SeedTrace(seed));
  const Scene s = MakeScene(rng, 500, 0.6, 1.0, false);
  const Scene p = MakeScene(rng, 200, 0.6, 1.0, true);
  AbsolutePoseOptions o = DefaultOptions();
  o.ransac.progressive_sampling = true;
  const MonteCarloCovarianceOptions mo;
  const SteadyTime far = FarDeadline();
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  alloc_counter::Start();
  const AbsolutePoseResult a = est.Estimate(s.x.data(), s.X.data(), 500, s.score.data(), o, far, rng, mask.data());
  const EnuYawCovariance ca = est.MonteCarloCovariance(mo, far, rng);
  o.minimal_solver = MinimalSolver::kEPnP4;
  const AbsolutePoseResult b = est.Estimate(p.x.data(), p.X.data(), 200, nullptr, o, far, rng, mask.data());
  const long long allocations = alloc_counter::Stop();
  // The counter itself works (so the zero below is not vacuous).
  alloc_counter::Start();
  {
    std::vector<int>* probe = new std::vector<int>(1000);
    g_sink = probe->data();
    delete probe;
  }
  EXPECT_GT(alloc_counter::Stop(), 0);
  EXPECT_TRUE(a.success);
  EXPECT_TRUE(ca.valid);
  EXPECT_TRUE(b.success);
  EXPECT_EQ(allocations, 0) << "heap allocations during Estimate/MonteCarloCovariance";
}

// The whole robust pipeline under 50% outliers and 1 px noise: coverage of
// the reported 95% position ellipsoid (analytic covariance of the final LM).
TEST(AbsolutePose, CovarianceOfTheRobustFixIsConsistent) {
  AbsolutePoseEstimator est(200);
  std::vector<uint8_t> mask(200);
  const int trials = 150;
  int inside = 0, inside_mc = 0, valid = 0, valid_mc = 0;
  double sum_ms = 0, sum_mc_ms = 0;
  for (int t = 0; t < trials; ++t) {
    uint64_t seed = BaseSeed() * 37 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const int n = 40 + static_cast<int>(RandomIndex(rng, 160));
    const Scene s = MakeScene(rng, n, 0.5, 1.0, t % 3 == 0);
    AbsolutePoseOptions o = DefaultOptions();
    o.max_reprojection_error_px = 3.0;  // about 2.5 sigma of a 2D residual
    const auto t0 = std::chrono::steady_clock::now();
    const AbsolutePoseResult r = est.Estimate(s.x.data(), s.X.data(), n, nullptr, o, FarDeadline(), rng, mask.data());
    sum_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(r.success);
    const Vec3 err = r.world_from_cam.position - s.truth.position;
    if (r.covariance_valid) {
      ++valid;
      inside += InsidePositionEllipsoid95(err, r.enu_yaw_covariance);
    }
    MonteCarloCovarianceOptions mo;
    mo.num_subsets = 200;
    mo.focal_px = kFocalPx;
    const auto t1 = std::chrono::steady_clock::now();
    const EnuYawCovariance mc = est.MonteCarloCovariance(mo, FarDeadline(), rng);
    sum_mc_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    if (mc.valid) {
      ++valid_mc;
      inside_mc += InsidePositionEllipsoid95(err, mc.covariance);
    }
  }
  const double share = double(inside) / valid;
  std::printf("robust fix, 50%% outliers, 1 px noise, 3 px threshold: analytic 95%% coverage %.3f (%d fixes), "
              "Monte Carlo %.3f (%d); informal means: Estimate() %.2f ms, 200-subset Monte Carlo %.2f ms\n",
              share, valid, double(inside_mc) / valid_mc, valid_mc, sum_ms / trials, sum_mc_ms / trials);
  EXPECT_EQ(valid, trials);
  EXPECT_GE(share, 0.85);
  EXPECT_LE(share, 0.99);
}

}  // namespace
}  // namespace mavloc
