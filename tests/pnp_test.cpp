// Property tests of the absolute pose solvers (P3P, EPnP), the refinement and
// its Jacobians, and the (E, N, U, yaw) covariances: random scenes, project,
// solve, the truth must be found. Every randomized check prints its seed;
// MAVLOC_TEST_SEED=<n> replays a run from another base seed.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "common/epnp.h"
#include "common/p3p.h"
#include "common/pose_covariance.h"
#include "common/pose_refine.h"
#include "common/random.h"
#include "common/rotation.h"

namespace mavloc {
namespace {

uint64_t BaseSeed() {
  const char* s = std::getenv("MAVLOC_TEST_SEED");
  return s ? std::strtoull(s, nullptr, 10) : 20261213ull;
}

std::string SeedTrace(uint64_t seed) { return "seed=" + std::to_string(seed) + " (MAVLOC_TEST_SEED base " + std::to_string(BaseSeed()) + ")"; }

// The undistorted runtime camera: 640 x 360, f = 558 px.
constexpr double kFocalPx = 558.0;
constexpr double kCx = 319.5, kCy = 179.5;
constexpr int kWidth = 640, kHeight = 360;

struct Scene {
  Pose truth;
  std::vector<Vec3> X;  // world points
  std::vector<Vec2> x;  // normalised image points (noise-free unless noised)
};

Pose RandomPose(uint64_t& rng) {
  YawPitchRoll ypr{RandomUniform(rng, -180, 180), RandomUniform(rng, -25, 25), RandomUniform(rng, -10, 10)};
  Pose p;
  p.world_from_cam = WorldFromCamFromBody(WorldFromBody(ypr));
  p.position = Vec3(RandomUniform(rng, -200, 200), RandomUniform(rng, -200, 200), RandomUniform(rng, 3, 20));
  return p;
}

Vec2 RandomImagePointNormalized(uint64_t& rng) {
  const double u = RandomUniform(rng, 0, kWidth - 1), v = RandomUniform(rng, 0, kHeight - 1);
  return Vec2((u - kCx) / kFocalPx, (v - kCy) / kFocalPx);
}

// Points anywhere in the view at depths [min_depth, max_depth].
Scene RandomScene(uint64_t& rng, int n, double min_depth, double max_depth) {
  Scene s;
  s.truth = RandomPose(rng);
  for (int i = 0; i < n; ++i) {
    const Vec2 xn = RandomImagePointNormalized(rng);
    const double depth = RandomUniform(rng, min_depth, max_depth);
    s.X.push_back(s.truth.WorldFromCam(depth * Vec3(xn.x(), xn.y(), 1)));
    s.x.push_back(xn);
  }
  return s;
}

// A facade: all points on one plane at 5-40 m, tilted up to 60 degrees
// away from fronto-parallel, seen inside the image.
Scene PlanarScene(uint64_t& rng, int n) {
  Scene s;
  s.truth = RandomPose(rng);
  const double dist = RandomUniform(rng, 5, 40);
  const Vec3 tilt_axis = Vec3(RandomUniform(rng, -1, 1), RandomUniform(rng, -1, 1), 0).normalized();
  const double tilt = DegToRad(RandomUniform(rng, -60, 60));
  const Vec3 normal_cam = Eigen::AngleAxisd(tilt, tilt_axis) * Vec3(0, 0, -1);  // faces the camera
  const Vec3 on_plane_cam(0, 0, dist);
  while (static_cast<int>(s.X.size()) < n) {
    const Vec2 xn = RandomImagePointNormalized(rng);
    const Vec3 ray(xn.x(), xn.y(), 1);
    const double t = normal_cam.dot(on_plane_cam) / normal_cam.dot(ray);
    // Grazing rays meet the plane behind the camera or very far: resample.
    if (!(t > 0.5 && t < 5 * dist)) continue;
    s.X.push_back(s.truth.WorldFromCam(t * ray));
    s.x.push_back(xn);
  }
  return s;
}

void AddPixelNoise(uint64_t& rng, double sigma_px, Scene* s) {
  for (auto& p : s->x) p += Vec2(RandomGaussian(rng), RandomGaussian(rng)) * (sigma_px / kFocalPx);
}

double PositionError(const Pose& a, const Pose& b) { return (a.position - b.position).norm(); }

// ---------------------------------------------------------------- random.h
TEST(Random, DeterministicAndInRange) {
  uint64_t a = 42, b = 42;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < 20000; ++i) {
    const double u = RandomUniform01(a);
    ASSERT_EQ(u, RandomUniform01(b));
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    const uint32_t k = RandomIndex(a, 7);
    ASSERT_EQ(k, RandomIndex(b, 7));
    ASSERT_LT(k, 7u);
    const double g = RandomGaussian(a);
    ASSERT_EQ(g, RandomGaussian(b));
    sum += g;
    sum2 += g * g;
  }
  EXPECT_NEAR(sum / 20000, 0.0, 0.03);
  EXPECT_NEAR(sum2 / 20000, 1.0, 0.05);
}

// ---------------------------------------------------------------- P3P
TEST(P3P, TruePoseIsAmongTheSolutions) {
  int misses = 0, trials = 0;
  for (int t = 0; t < 2000; ++t) {
    uint64_t seed = BaseSeed() * 1000 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const Scene s = RandomScene(rng, 3, 1, 60);
    // Skip near-degenerate triangles (area ratio), which no P3P solves to 1e-6.
    const Vec3 a = s.X[1] - s.X[0], b = s.X[2] - s.X[0];
    if (a.cross(b).norm() < 1e-3 * a.norm() * b.norm()) continue;
    std::array<Vec3, 3> y, X;
    for (int i = 0; i < 3; ++i) {
      y[i] = Vec3(s.x[i].x(), s.x[i].y(), 1).normalized();
      X[i] = s.X[i];
    }
    P3PSolutions sols;
    const int count = SolveP3P(y, X, &sols);
    ASSERT_LE(count, 4);
    const CamFromWorld truth = CamFromWorld::FromPose(s.truth);
    bool found = false;
    for (int k = 0; k < count; ++k) {
      const double rot_err = (sols[k].rotation - truth.rotation).norm();
      const double t_err = (sols[k].translation - truth.translation).norm() / std::max(1.0, truth.translation.norm());
      if (rot_err < 1e-6 && t_err < 1e-6) found = true;
      // Every solution is a rotation and reprojects the three points.
      EXPECT_NEAR((sols[k].rotation.transpose() * sols[k].rotation - Mat3::Identity()).norm(), 0.0, 1e-6);
      for (int i = 0; i < 3; ++i) EXPECT_GT(sols[k].Apply(X[i]).dot(y[i]), 0.0);
    }
    ++trials;
    if (!found) {
      ++misses;
      ADD_FAILURE() << "true pose not among " << count << " P3P solutions";
    }
  }
  EXPECT_GT(trials, 1900);
  EXPECT_EQ(misses, 0);
}

TEST(P3P, RefusesDegenerateTriangles) {
  std::array<Vec3, 3> y{Vec3(0, 0, 1), Vec3(0.1, 0, 1).normalized(), Vec3(0, 0.1, 1).normalized()};
  P3PSolutions sols;
  // Collinear world points.
  EXPECT_EQ(SolveP3P(y, {Vec3(0, 0, 10), Vec3(1, 0, 10), Vec3(2, 0, 10)}, &sols), 0);
  // Duplicate world points.
  EXPECT_EQ(SolveP3P(y, {Vec3(0, 0, 10), Vec3(0, 0, 10), Vec3(0, 1, 10)}, &sols), 0);
  // NaN.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(SolveP3P(y, {Vec3(0, 0, 10), Vec3(nan, 0, 10), Vec3(0, 1, 10)}, &sols), 0);
}

// ---------------------------------------------------------------- EPnP
void ExpectEPnPExact(const Scene& s, double tol) {
  CamFromWorld est;
  ASSERT_TRUE(SolveEPnP(s.x.data(), s.X.data(), nullptr, static_cast<int>(s.x.size()), &est));
  const CamFromWorld truth = CamFromWorld::FromPose(s.truth);
  EXPECT_LT((est.rotation - truth.rotation).norm(), tol);
  EXPECT_LT((est.translation - truth.translation).norm() / truth.translation.norm(), tol);
}

TEST(EPnP, ExactOnNoiseFreeData) {
  for (int n : {4, 5, 6, 10, 50, 300}) {
    for (int t = 0; t < 100; ++t) {
      uint64_t seed = BaseSeed() * 7 + 1000 * n + t, rng = seed;
      SCOPED_TRACE(SeedTrace(seed) + " n=" + std::to_string(n));
      ExpectEPnPExact(RandomScene(rng, n, 2, 50), 1e-6);
    }
  }
}

TEST(EPnP, ExactOnNoiseFreePlanarData) {
  for (int n : {4, 5, 6, 10, 50, 300}) {
    for (int t = 0; t < 100; ++t) {
      uint64_t seed = BaseSeed() * 11 + 1000 * n + t, rng = seed;
      SCOPED_TRACE(SeedTrace(seed) + " n=" + std::to_string(n));
      ExpectEPnPExact(PlanarScene(rng, n), 1e-6);
    }
  }
}

TEST(EPnP, SubsetByIndices) {
  uint64_t seed = BaseSeed() + 5, rng = seed;
  SCOPED_TRACE(SeedTrace(seed));
  Scene s = RandomScene(rng, 40, 2, 50);
  // Corrupt the points not in the subset: the subset alone must decide.
  std::vector<int> subset;
  for (int i = 0; i < 40; ++i) {
    if (i % 3 == 0) subset.push_back(i);
    else s.x[i] += Vec2(0.3, -0.2);
  }
  CamFromWorld est;
  ASSERT_TRUE(SolveEPnP(s.x.data(), s.X.data(), subset.data(), static_cast<int>(subset.size()), &est));
  EXPECT_LT(PositionError(est.ToPose(), s.truth), 1e-6);
}

TEST(EPnP, AccuracyUnderOnePixelNoise) {
  std::vector<double> pos_err, rot_err, pos_err_planar;
  for (int t = 0; t < 200; ++t) {
    uint64_t seed = BaseSeed() * 13 + t, rng = seed;
    Scene s = RandomScene(rng, 100, 5, 30);
    AddPixelNoise(rng, 1.0, &s);
    CamFromWorld est;
    ASSERT_TRUE(SolveEPnP(s.x.data(), s.X.data(), nullptr, 100, &est)) << SeedTrace(seed);
    pos_err.push_back(PositionError(est.ToPose(), s.truth));
    rot_err.push_back(RotationAngleDeg(est.ToPose().world_from_cam, s.truth.world_from_cam));
    Scene p = PlanarScene(rng, 100);
    AddPixelNoise(rng, 1.0, &p);
    ASSERT_TRUE(SolveEPnP(p.x.data(), p.X.data(), nullptr, 100, &est)) << SeedTrace(seed);
    pos_err_planar.push_back(PositionError(est.ToPose(), p.truth) / p.truth.CamFromWorld(p.X[0]).z());
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  std::printf("EPnP n=100, 1 px noise, depth 5-30 m: median position error %.3f m, rotation %.3f deg; "
              "planar: median position error %.4f x depth\n",
              median(pos_err), median(rot_err), median(pos_err_planar));
  EXPECT_LT(median(pos_err), 0.15);
  EXPECT_LT(median(rot_err), 0.3);
  EXPECT_LT(median(pos_err_planar), 0.02);
}

TEST(EPnP, RefusesDegenerateInput) {
  uint64_t rng = BaseSeed();
  Scene s = RandomScene(rng, 10, 2, 50);
  CamFromWorld est;
  EXPECT_FALSE(SolveEPnP(s.x.data(), s.X.data(), nullptr, 3, &est));  // fewer than 4
  std::vector<Vec3> line;
  for (int i = 0; i < 10; ++i) line.push_back(Vec3(i, 2.0 * i, 5 + i));
  EXPECT_FALSE(SolveEPnP(s.x.data(), line.data(), nullptr, 10, &est));  // collinear
  std::vector<Vec3> same(10, Vec3(1, 2, 3));
  EXPECT_FALSE(SolveEPnP(s.x.data(), same.data(), nullptr, 10, &est));  // all duplicates
  s.X[4].y() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(SolveEPnP(s.x.data(), s.X.data(), nullptr, 10, &est));  // NaN
}

// ---------------------------------------------------------------- refinement
TEST(PoseRefine, AnalyticJacobianMatchesNumeric) {
  for (int t = 0; t < 50; ++t) {
    uint64_t seed = BaseSeed() * 17 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const Scene s = RandomScene(rng, 5, 2, 40);
    for (int i = 0; i < 5; ++i) {
      Vec2 r0;
      Eigen::Matrix<double, 2, 6> j;
      ASSERT_TRUE(ReprojectionResidual(s.truth, s.x[i] + Vec2(0.01, -0.02), s.X[i], kFocalPx, &r0, &j));
      const double h = 1e-6;
      for (int d = 0; d < 6; ++d) {
        Vec6 delta = Vec6::Zero();
        delta[d] = h;
        Vec2 rp, rm;
        ASSERT_TRUE(ReprojectionResidual(RetractPose(s.truth, delta), s.x[i] + Vec2(0.01, -0.02), s.X[i],
                                         kFocalPx, &rp, nullptr));
        delta[d] = -h;
        ASSERT_TRUE(ReprojectionResidual(RetractPose(s.truth, delta), s.x[i] + Vec2(0.01, -0.02), s.X[i],
                                         kFocalPx, &rm, nullptr));
        const Vec2 numeric = (rp - rm) / (2 * h);
        EXPECT_LT((numeric - j.col(d)).norm(), 1e-5 * std::max(1.0, j.col(d).norm())) << "column " << d;
      }
    }
  }
}

TEST(PoseRefine, So3ExpIsARotation) {
  uint64_t rng = BaseSeed();
  for (int t = 0; t < 100; ++t) {
    const Vec3 w(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
    const Vec3 ws = w * std::pow(10.0, RandomUniform(rng, -9, 0.5));
    const Mat3 r = So3Exp(ws);
    EXPECT_LT((r.transpose() * r - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
    const Mat3 ref = Eigen::AngleAxisd(ws.norm(), ws.normalized()).toRotationMatrix();
    EXPECT_LT((r - ref).norm(), 1e-12);
  }
}

TEST(PoseRefine, ConvergesToTruthFromPerturbedStart) {
  for (int t = 0; t < 50; ++t) {
    uint64_t seed = BaseSeed() * 19 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const Scene s = (t % 2) ? RandomScene(rng, 30, 3, 40) : PlanarScene(rng, 30);
    Vec6 perturb;
    for (int d = 0; d < 3; ++d) perturb[d] = RandomUniform(rng, -0.5, 0.5);
    for (int d = 3; d < 6; ++d) perturb[d] = DegToRad(RandomUniform(rng, -2, 2));
    Pose pose = RetractPose(s.truth, perturb);
    PoseRefineOptions o;
    o.focal_px = kFocalPx;
    o.max_iterations = 20;
    const PoseRefineResult r = RefinePose(s.x.data(), s.X.data(), nullptr, 30, o, &pose);
    ASSERT_TRUE(r.success);
    EXPECT_LT(PositionError(pose, s.truth), 1e-7);
    EXPECT_LT(RotationAngleDeg(pose.world_from_cam, s.truth.world_from_cam), 1e-7);
    EXPECT_LT(r.final_cost, 1e-12);
  }
}

TEST(PoseRefine, RobustLossResistsOutliers) {
  for (RobustLoss loss : {RobustLoss::kHuber, RobustLoss::kCauchy}) {
    for (int t = 0; t < 20; ++t) {
      uint64_t seed = BaseSeed() * 23 + t, rng = seed;
      SCOPED_TRACE(SeedTrace(seed));
      Scene s = RandomScene(rng, 60, 5, 30);
      AddPixelNoise(rng, 0.5, &s);
      for (int i = 0; i < 6; ++i) s.x[i] += Vec2(RandomUniform(rng, -40, 40), RandomUniform(rng, -40, 40)) / kFocalPx;
      PoseRefineOptions o;
      o.focal_px = kFocalPx;
      o.max_iterations = 30;
      Pose trivial = s.truth, robust = s.truth;
      RefinePose(s.x.data(), s.X.data(), nullptr, 60, o, &trivial);
      o.loss = loss;
      o.loss_scale_px = 1.0;
      ASSERT_TRUE(RefinePose(s.x.data(), s.X.data(), nullptr, 60, o, &robust).success);
      EXPECT_LT(PositionError(robust, s.truth), PositionError(trivial, s.truth));
    }
  }
}

TEST(PoseRefine, RefusesTooFewPoints) {
  uint64_t rng = BaseSeed();
  const Scene s = RandomScene(rng, 4, 2, 40);
  Pose pose = s.truth;
  PoseRefineOptions o;
  EXPECT_FALSE(RefinePose(s.x.data(), s.X.data(), nullptr, 2, o, &pose).success);
  std::string why;
  o.focal_px = -1;
  EXPECT_FALSE(o.Check(&why));
  EXPECT_FALSE(why.empty());
}

// ---------------------------------------------------------------- covariance
TEST(PoseCovariance, BodyYawFollowsTheConvention) {
  uint64_t rng = BaseSeed();
  for (int t = 0; t < 100; ++t) {
    const YawPitchRoll ypr{RandomUniform(rng, -179, 179), RandomUniform(rng, -60, 60), RandomUniform(rng, -30, 30)};
    EXPECT_NEAR(BodyYawDeg(WorldFromCamFromBody(WorldFromBody(ypr))), ypr.yaw_deg, 1e-9);
  }
}

TEST(PoseCovariance, YawJacobianMatchesNumeric) {
  // Propagating a covariance with a single omega direction must equal the
  // squared numeric derivative of the yaw along it.
  uint64_t rng = BaseSeed() + 3;
  for (int t = 0; t < 30; ++t) {
    const Pose p = RandomPose(rng);
    for (int d = 3; d < 6; ++d) {
      Mat6 cov = Mat6::Zero();
      cov(d, d) = 1.0;
      const Eigen::Matrix4d c4 = EnuYawCovarianceFromPoseCovariance(p, cov);
      Vec6 delta = Vec6::Zero();
      delta[d] = 1e-6;
      const double dyaw = WrapDeg180(BodyYawDeg(RetractPose(p, delta).world_from_cam) -
                                     BodyYawDeg(RetractPose(p, -delta).world_from_cam)) / 2e-6;
      EXPECT_NEAR(std::sqrt(c4(3, 3)), std::abs(dyaw), 1e-4 * std::max(1.0, std::abs(dyaw)));
    }
  }
}

// Consistency: the share of noisy scenes (1 px) whose true position lies in
// the reported 95% ellipsoid. Measured numbers are printed for the docs.
TEST(PoseCovariance, AnalyticAndMonteCarloAreConsistent) {
  const int trials = 300;
  int analytic_in = 0, mc_in = 0, mc_valid = 0, analytic_valid = 0, yaw_in = 0, mc_yaw_in = 0;
  int mc_seed_in = 0, mc_seed_valid = 0;
  for (int t = 0; t < trials; ++t) {
    uint64_t seed = BaseSeed() * 29 + t, rng = seed;
    SCOPED_TRACE(SeedTrace(seed));
    const int n = 20 + static_cast<int>(RandomIndex(rng, 80));
    Scene s = (t % 3 == 0) ? PlanarScene(rng, n) : RandomScene(rng, n, 5, 40);
    AddPixelNoise(rng, 1.0, &s);
    CamFromWorld init;
    ASSERT_TRUE(SolveEPnP(s.x.data(), s.X.data(), nullptr, n, &init));
    Pose pose = init.ToPose();
    PoseRefineOptions o;
    o.focal_px = kFocalPx;
    o.sigma_px = 1.0;
    o.max_iterations = 20;
    const PoseRefineResult r = RefinePose(s.x.data(), s.X.data(), nullptr, n, o, &pose);
    ASSERT_TRUE(r.success);
    const Vec3 err = pose.position - s.truth.position;
    if (r.covariance_valid) {
      ++analytic_valid;
      const Eigen::Matrix4d c = EnuYawCovarianceFromPoseCovariance(pose, r.covariance);
      analytic_in += InsidePositionEllipsoid95(err, c);
      const double yaw_err = WrapDeg180(BodyYawDeg(pose.world_from_cam) - BodyYawDeg(s.truth.world_from_cam));
      yaw_in += yaw_err * yaw_err <= 3.841 * c(3, 3);  // chi2 1 dof 95%
    }
    std::vector<int> all(n);
    for (int i = 0; i < n; ++i) all[i] = i;
    MonteCarloCovarianceOptions mo;
    mo.num_subsets = 200;
    mo.focal_px = kFocalPx;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    const EnuYawCovariance mc = MonteCarloEnuYawCovariance(s.x.data(), s.X.data(), all.data(), n, pose, mo,
                                                           deadline, rng);
    if (mc.valid) {
      ++mc_valid;
      mc_in += InsidePositionEllipsoid95(err, mc.covariance);
      const double yaw_err = WrapDeg180(BodyYawDeg(pose.world_from_cam) - BodyYawDeg(s.truth.world_from_cam));
      mc_yaw_in += yaw_err * yaw_err <= 3.841 * mc.covariance(3, 3);
    }
    // The seed's variant: EPnP on 8-point subsets, unscaled.
    mo.subset_solver = SubsetSolver::kEPnP;
    mo.scale_to_full_set = false;
    const EnuYawCovariance seed_mc = MonteCarloEnuYawCovariance(s.x.data(), s.X.data(), all.data(), n, pose, mo,
                                                                deadline, rng);
    if (seed_mc.valid) {
      ++mc_seed_valid;
      mc_seed_in += InsidePositionEllipsoid95(err, seed_mc.covariance);
    }
  }
  const double a = double(analytic_in) / analytic_valid, m = double(mc_in) / mc_valid,
               seed_style = double(mc_seed_in) / mc_seed_valid, y = double(yaw_in) / analytic_valid,
               my = double(mc_yaw_in) / mc_valid;
  std::printf("95%% ellipsoid coverage over %d scenes (1 px noise): analytic %.3f (yaw %.3f), "
              "Monte Carlo LM 8-subsets scaled %.3f (yaw %.3f), seed style EPnP 8-subsets unscaled %.3f\n",
              trials, a, y, m, my, seed_style);
  EXPECT_EQ(analytic_valid, trials);
  EXPECT_EQ(mc_valid, trials);
  EXPECT_GT(mc_seed_valid, trials * 9 / 10);
  EXPECT_GE(a, 0.85);
  EXPECT_LE(a, 0.99);
  EXPECT_GE(y, 0.85);
  EXPECT_LE(y, 0.99);
  EXPECT_GE(m, 0.85);
  EXPECT_LE(m, 0.995);
  EXPECT_GE(seed_style, m);  // unscaled: conservative by construction
}

TEST(PoseCovariance, MonteCarloNeedsEnoughSubsetsAndHonoursDeadline) {
  uint64_t seed = BaseSeed() + 31, rng = seed;
  Scene s = RandomScene(rng, 40, 5, 30);
  AddPixelNoise(rng, 1.0, &s);
  std::vector<int> all(40);
  for (int i = 0; i < 40; ++i) all[i] = i;
  MonteCarloCovarianceOptions mo;
  // Too few inliers for the subset size.
  EXPECT_FALSE(MonteCarloEnuYawCovariance(s.x.data(), s.X.data(), all.data(), 8, s.truth, mo,
                                          std::chrono::steady_clock::now() + std::chrono::seconds(5), rng)
                   .valid);
  // A deadline in the past: stops after the first block, too few subsets.
  const EnuYawCovariance late = MonteCarloEnuYawCovariance(
      s.x.data(), s.X.data(), all.data(), 40, s.truth, mo, std::chrono::steady_clock::now(), rng);
  EXPECT_TRUE(late.deadline_hit);
  EXPECT_EQ(late.num_subsets_tried, mo.deadline_check_every);
  EXPECT_FALSE(late.valid);
  // Deterministic for the same RNG state.
  uint64_t r1 = 99, r2 = 99;
  const auto far = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  const EnuYawCovariance a = MonteCarloEnuYawCovariance(s.x.data(), s.X.data(), all.data(), 40, s.truth, mo, far, r1);
  const EnuYawCovariance b = MonteCarloEnuYawCovariance(s.x.data(), s.X.data(), all.data(), 40, s.truth, mo, far, r2);
  ASSERT_TRUE(a.valid);
  EXPECT_EQ(a.num_valid_subsets, b.num_valid_subsets);
  EXPECT_EQ(0, std::memcmp(a.covariance.data(), b.covariance.data(), sizeof(double) * 16));
}

}  // namespace
}  // namespace mavloc
