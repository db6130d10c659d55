// Tests of the visual odometry (runtime/relative_pose.h, runtime/odometry.h)
// and the 4-DoF tracker (runtime/tracker.h): random scenes for the
// five-point solver (the truth among its solutions), accuracy under noise
// and outliers, degenerate inputs, analytic against numeric Jacobians,
// covariance consistency, zero allocation; synthetic trajectories with
// noisy VO, sparse noisy fixes and a biased magnetometer for the filter
// (RMSE, consistency, gate, loss and recovery). Every randomized test
// prints the seed that replays it (MAVLOC_TEST_SEED).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <vector>

#include <Eigen/Eigenvalues>

#include "common/random.h"
#include "common/rotation.h"
#include "common/geo_transform_fit.h"
#include "common/geodesy.h"
#include "common/features/features.h"
#include "runtime/localizer.h"
#include "runtime/odometry.h"
#include "runtime/relative_pose.h"
#include "runtime/tracker.h"
#include "tests/support/alloc_counter.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

using testing::TestSeed;

Mat3 RandomRotation(uint64_t& rng, double max_angle_rad) {
  Vec3 axis(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
  axis.normalize();
  return Eigen::AngleAxisd(RandomUniform(rng, -max_angle_rad, max_angle_rad), axis).toRotationMatrix();
}

Mat3 Skew(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// A two-view scene: camera 2 = (R, t) from camera 1, |t| = 1, points in
// front of both. x1, x2 normalised image points; noise in pixels of focal f.
struct Scene {
  Mat3 R;
  Vec3 t;
  std::vector<Vec2> x1, x2;
  std::vector<bool> outlier;
};

Scene MakeScene(uint64_t& rng, int n, double noise_px, double outlier_share, double focal = 500,
                bool planar = false, bool pure_rotation = false) {
  Scene s;
  s.R = RandomRotation(rng, DegToRad(20));
  Vec3 c2(RandomUniform(rng, -1, 1), RandomUniform(rng, -0.5, 0.5), RandomUniform(rng, -1, 1));
  c2.normalize();  // camera 2 centre in camera 1
  s.t = pure_rotation ? Vec3::Zero() : Vec3(-(s.R * c2));
  const Vec3 plane_n = Vec3(RandomUniform(rng, -0.3, 0.3), RandomUniform(rng, -0.3, 0.3), 1).normalized();
  while (static_cast<int>(s.x1.size()) < n) {
    const Vec2 u(RandomUniform(rng, -0.6, 0.6), RandomUniform(rng, -0.45, 0.45));
    Vec3 ray(u.x(), u.y(), 1);
    double depth = RandomUniform(rng, 4, 12);
    if (planar) depth = 8.0 / plane_n.dot(ray);  // plane n.X = 8
    const Vec3 X1 = depth * ray;
    const Vec3 X2 = s.R * X1 + s.t;
    if (!(X1.z() > 0.5 && X2.z() > 0.5)) continue;
    Vec2 a = u, b(X2.x() / X2.z(), X2.y() / X2.z());
    if (std::abs(b.x()) > 0.8 || std::abs(b.y()) > 0.6) continue;
    const bool out = RandomUniform01(rng) < outlier_share;
    if (out) b = Vec2(RandomUniform(rng, -0.6, 0.6), RandomUniform(rng, -0.45, 0.45));
    a += (noise_px / focal) * Vec2(RandomGaussian(rng), RandomGaussian(rng));
    b += (noise_px / focal) * Vec2(RandomGaussian(rng), RandomGaussian(rng));
    s.x1.push_back(a);
    s.x2.push_back(b);
    s.outlier.push_back(out);
  }
  return s;
}

Vec3 H(const Vec2& x) { return Vec3(x.x(), x.y(), 1); }

bool PositiveDefinite(const Eigen::Matrix4d& c) {
  return c.allFinite() && Eigen::LLT<Eigen::Matrix4d>(c).info() == Eigen::Success;
}

double AngleBetweenDeg(const Vec3& a, const Vec3& b) {
  return RadToDeg(std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)));
}

// ---- five-point solver ---------------------------------------------------------------

TEST(FivePoint, TrueEssentialAmongTheSolutions) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  int found = 0, found_motion = 0;
  const int trials = 200;
  for (int trial = 0; trial < trials; ++trial) {
    const Scene s = MakeScene(rng, 5, 0, 0);
    Vec3 a[5], b[5];
    for (int i = 0; i < 5; ++i) {
      a[i] = H(s.x1[i]);
      b[i] = H(s.x2[i]);
    }
    const Mat3 E_true = (Skew(s.t) * s.R).normalized();
    std::array<Mat3, kFivePointMaxSolutions> sols;
    const int count = SolveFivePointEssential(a, b, &sols);
    ASSERT_LE(count, kFivePointMaxSolutions);
    double best = 1e9;
    int best_k = -1;
    for (int k = 0; k < count; ++k) {
      // Every solution satisfies the five constraints and det E = 0.
      for (int i = 0; i < 5; ++i) EXPECT_NEAR(b[i].dot(sols[k] * a[i]), 0, 1e-6) << trial;
      EXPECT_NEAR(sols[k].determinant(), 0, 1e-6);
      const double d = std::min((sols[k] - E_true).norm(), (sols[k] + E_true).norm());
      if (d < best) {
        best = d;
        best_k = k;
      }
    }
    if (best < 1e-6) {
      ++found;
      RelativeMotion m;
      EXPECT_EQ(DecomposeEssential(sols[best_k], a, b, 5, &m), 5);
      if (RotationAngleDeg(m.rotation, s.R) < 1e-5 && (m.translation - s.t.normalized()).norm() < 1e-6)
        ++found_motion;
    }
  }
  // Numerically hard configurations are rare; the truth is found otherwise.
  EXPECT_GE(found, trials * 98 / 100);
  EXPECT_GE(found_motion, found * 99 / 100);
}

TEST(FivePoint, DegenerateSamplesGiveNoSolutions) {
  Vec3 a[5], b[5];
  for (int i = 0; i < 5; ++i) {
    a[i] = Vec3(0.1, 0.2, 1);  // all the same point
    b[i] = Vec3(0.15, 0.2, 1);
  }
  std::array<Mat3, kFivePointMaxSolutions> sols;
  EXPECT_EQ(SolveFivePointEssential(a, b, &sols), 0);
}

// ---- Jacobians --------------------------------------------------------------------------

TEST(RelativePose, SampsonJacobianMatchesNumeric) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  for (int trial = 0; trial < 50; ++trial) {
    const Scene s = MakeScene(rng, 3, 2.0, 0);
    RelativeMotion m;
    m.rotation = s.R;
    m.translation = s.t.normalized();
    m.essential = Skew(m.translation) * m.rotation;
    for (int i = 0; i < 3; ++i) {
      RowVec5 J;
      const double r = SampsonResidualWithJacobian(m, H(s.x1[i]), H(s.x2[i]), &J);
      EXPECT_NEAR(r, SampsonResidual(m.essential, H(s.x1[i]), H(s.x2[i])), 1e-15);
      for (int k = 0; k < 5; ++k) {
        const double h = 1e-6;
        Vec5 p = Vec5::Zero();
        p(k) = h;
        const double rp = SampsonResidual(ApplyRelativeIncrement(m, p).essential, H(s.x1[i]), H(s.x2[i]));
        p(k) = -h;
        const double rm = SampsonResidual(ApplyRelativeIncrement(m, p).essential, H(s.x1[i]), H(s.x2[i]));
        const double numeric = (rp - rm) / (2 * h);
        EXPECT_NEAR(J(k), numeric, 1e-6 * std::max(1.0, std::abs(numeric))) << "trial " << trial << " param " << k;
      }
    }
  }
}

// ---- robust estimation ---------------------------------------------------------------

TEST(RelativePose, AccurateUnderNoiseAndOutliers) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(400);
  RelativePoseOptions o;
  o.focal_px = 500;
  o.sigma_px = 0.5;
  std::vector<uint8_t> mask(400);
  double worst_rot = 0, worst_dir = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Scene s = MakeScene(rng, 300, 0.5, 0.3, 500);
    const RelativePoseResult r =
        est.Estimate(s.x1.data(), s.x2.data(), 300, o, SteadyTime::max(), rng, mask.data());
    ASSERT_EQ(r.status, RelativePoseStatus::kOk) << trial;
    worst_rot = std::max(worst_rot, RotationAngleDeg(r.motion.rotation, s.R));
    worst_dir = std::max(worst_dir, AngleBetweenDeg(r.motion.translation, s.t));
    int true_in = 0, false_in = 0, inliers = 0;
    for (int i = 0; i < 300; ++i) {
      inliers += mask[i];
      if (mask[i]) (s.outlier[i] ? false_in : true_in)++;
    }
    EXPECT_EQ(inliers, r.num_inliers);
    EXPECT_LT(false_in, 12) << trial;  // random outliers near an epipolar line pass
    EXPECT_GT(true_in, 150) << trial;
    EXPECT_TRUE(r.covariance_valid);
    EXPECT_LT(r.rms_px, 1.0);
  }
  EXPECT_LT(worst_rot, 1.0);
  EXPECT_LT(worst_dir, 10.0);
}

// The Jacobian covariance of (omega, d1, d2) against the true error over
// repeated noisy trials: the share inside its 95% region (chi-square 5 dof).
TEST(RelativePose, JacobianCovarianceIsConsistent) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(200);
  RelativePoseOptions o;
  o.focal_px = 500;
  o.sigma_px = 1.0;
  o.max_error_px = 3.0;  // 3 sigma: a tighter threshold truncates true inliers and biases the test
  std::vector<uint8_t> mask(200);
  int inside = 0, total = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const Scene s = MakeScene(rng, 100, 1.0, 0.0, 500);
    const RelativePoseResult r = est.Estimate(s.x1.data(), s.x2.data(), 100, o, SteadyTime::max(), rng, mask.data());
    if (r.status != RelativePoseStatus::kOk || !r.covariance_valid) continue;
    // Error in the estimate's parametrisation: R_true = R exp(omega), t_true ~ t + B d.
    const Eigen::AngleAxisd aa(r.motion.rotation.transpose() * s.R);
    Vec5 e;
    e.head<3>() = aa.angle() * aa.axis();
    Vec3 b1, b2;
    TangentBasis(r.motion.translation, &b1, &b2);
    const Vec3 tt = s.t.normalized();
    const double along = tt.dot(r.motion.translation);
    e(3) = b1.dot(tt) / along;
    e(4) = b2.dot(tt) / along;
    const double d2 = e.dot(r.covariance.ldlt().solve(e));
    inside += d2 < 11.07 ? 1 : 0;
    ++total;
  }
  ASSERT_GT(total, 280);
  const double share = static_cast<double>(inside) / total;
  RecordProperty("covariance_share_in_95", std::to_string(share));
  EXPECT_GT(share, 0.88);
  EXPECT_LT(share, 0.99);
}

TEST(RelativePose, PureRotationIsRefusedAsNoParallax) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(300);
  RelativePoseOptions o;
  o.focal_px = 500;
  std::vector<uint8_t> mask(300);
  for (int planar = 0; planar < 2; ++planar) {
    for (int trial = 0; trial < 5; ++trial) {
      const Scene s = MakeScene(rng, 200, 0.5, 0.2, 500, planar == 1, true);
      const RelativePoseResult r =
          est.Estimate(s.x1.data(), s.x2.data(), 200, o, SteadyTime::max(), rng, mask.data());
      ASSERT_EQ(r.status, RelativePoseStatus::kNoParallax) << "planar " << planar << " trial " << trial;
      EXPECT_LT(RotationAngleDeg(r.motion.rotation, s.R), 0.2);
      EXPECT_TRUE(r.motion.translation.isZero());
      EXPECT_TRUE(r.covariance_valid);
    }
  }
}

TEST(RelativePose, CoplanarPointsWithTranslationWork) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(300);
  RelativePoseOptions o;
  o.focal_px = 500;
  std::vector<uint8_t> mask(300);
  int ambiguous = 0;
  for (int trial = 0; trial < 10; ++trial) {
    const Scene s = MakeScene(rng, 200, 0.3, 0.1, 500, true, false);
    // Without a prior: right, or flagged ambiguous (the planar twin).
    const RelativePoseResult r = est.Estimate(s.x1.data(), s.x2.data(), 200, o, SteadyTime::max(), rng, mask.data());
    ASSERT_EQ(r.status, RelativePoseStatus::kOk) << trial;
    const bool right = RotationAngleDeg(r.motion.rotation, s.R) < 2.0 && AngleBetweenDeg(r.motion.translation, s.t) < 12.0;
    EXPECT_TRUE(right || r.ambiguous) << trial;
    ambiguous += r.ambiguous ? 1 : 0;
    // With a prior near the truth (the previous frame's motion): right.
    RelativeMotion prior;
    prior.rotation = s.R * RandomRotation(rng, DegToRad(1));
    prior.translation = (s.t.normalized() + Vec3(RandomUniform(rng, -0.1, 0.1), RandomUniform(rng, -0.1, 0.1), 0)).normalized();
    const RelativePoseResult p =
        est.Estimate(s.x1.data(), s.x2.data(), 200, o, SteadyTime::max(), rng, mask.data(), &prior);
    ASSERT_EQ(p.status, RelativePoseStatus::kOk) << trial;
    EXPECT_LT(RotationAngleDeg(p.motion.rotation, s.R), 2.0) << trial;
    EXPECT_LT(AngleBetweenDeg(p.motion.translation, s.t), 12.0) << trial;
    EXPECT_EQ(p.resolved_by_prior, p.ambiguous);
  }
  RecordProperty("planar_ambiguous", std::to_string(ambiguous));
  // A general scene is not ambiguous.
  const Scene g = MakeScene(rng, 200, 0.3, 0.1, 500);
  EXPECT_FALSE(est.Estimate(g.x1.data(), g.x2.data(), 200, o, SteadyTime::max(), rng, mask.data()).ambiguous);
}

// A facade filling the view, a small baseline: the rotation about the
// camera's x axis trades against the vertical translation (small's
// flight_00 frames 40-57 took a climb for a pitch). Both frames' up
// (vanishing points, 0.3 deg noise) pins the tilt part of the rotation.
TEST(RelativePose, BothFramesUpConstrainTheRotationOfAPlanarScene) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(300);
  RelativePoseOptions o;
  o.focal_px = 500;
  std::vector<uint8_t> mask(300);
  double sum_free = 0, sum_vertical = 0;
  int used = 0;
  const int trials = 20;
  for (int trial = 0; trial < trials; ++trial) {
    const Scene s = MakeScene(rng, 200, 0.7, 0.1, 500, true, false);
    RelativeMotion prior;
    prior.rotation = s.R;
    prior.translation = s.t.normalized();
    const RelativePoseResult free_fit =
        est.Estimate(s.x1.data(), s.x2.data(), 200, o, SteadyTime::max(), rng, mask.data(), &prior);
    ASSERT_EQ(free_fit.status, RelativePoseStatus::kOk) << trial;
    VerticalPair v;
    v.up1 = RandomRotation(rng, DegToRad(180)) * Vec3::UnitZ();
    v.up2 = s.R * v.up1;
    const double sigma = DegToRad(0.3);
    auto noisy = [&](const Vec3& u, Mat3* cov) {
      Vec3 a, b;
      TangentBasis(u, &a, &b);
      *cov = sigma * sigma * (a * a.transpose() + b * b.transpose());
      return Vec3((u + sigma * (RandomGaussian(rng) * a + RandomGaussian(rng) * b)).normalized());
    };
    v.up1 = noisy(v.up1, &v.cov1);
    v.up2 = noisy(v.up2, &v.cov2);
    const RelativePoseResult fit =
        est.Estimate(s.x1.data(), s.x2.data(), 200, o, SteadyTime::max(), rng, mask.data(), &prior, &v);
    ASSERT_EQ(fit.status, RelativePoseStatus::kOk) << trial;
    used += fit.vertical_used ? 1 : 0;
    sum_free += RotationAngleDeg(free_fit.motion.rotation, s.R);
    sum_vertical += RotationAngleDeg(fit.motion.rotation, s.R);
  }
  std::printf("mean rotation error %.3f deg free, %.3f deg with both frames' up (%d of %d used)\n",
              sum_free / trials, sum_vertical / trials, used, trials);
  // Measured at the default seed: 0.25 deg free, 0.22 deg with the up; the planar
  // scene does not show the 0.5-0.8 deg per step of small's real frames.
  EXPECT_GE(used, trials - 2);
  EXPECT_LT(sum_vertical, sum_free);
}

// A narrow view of a facade (fronto-parallel, 6 m away, 0.2 m relief, the
// 640 x 360 camera's field of view) while the camera moves sideways and
// climbs a little: a pitch and a climb move the image almost alike, and the
// five-point's errors of the camera-centre motion and of the rotation go
// together. CentreMotionPerRotation must predict that trade: the centre's
// error minus the part it predicts from the rotation's error is much
// smaller than the centre's error (randomised noise and motions).
TEST(RelativePose, CentreMotionPerRotationPredictsThePitchClimbTradeOfAFacade) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const double focal = 558, noise_px = 0.7;
  RelativePoseEstimator est(300);
  RelativePoseOptions o;
  o.focal_px = focal;
  o.sigma_px = noise_px;
  std::vector<uint8_t> mask(300);
  double sum_c = 0, sum_residual = 0, sum_rot_deg = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const Mat3 R = RandomRotation(rng, DegToRad(2.0));                     // cam2_from_cam1
    const Vec3 c = Vec3(1.0, RandomUniform(rng, -0.15, 0.15), RandomUniform(rng, -0.1, 0.1)).normalized();
    const Vec3 t = -(R * c);
    std::vector<Vec2> x1, x2;
    while (x1.size() < 250) {
      const Vec2 u(RandomUniform(rng, -0.55, 0.55), RandomUniform(rng, -0.3, 0.3));
      const double depth = 6.0 + RandomUniform(rng, -0.2, 0.2);
      const Vec3 X1 = depth * Vec3(u.x(), u.y(), 1);
      const Vec3 X2 = R * X1 + t;
      const Vec2 v(X2.x() / X2.z(), X2.y() / X2.z());
      if (std::abs(v.x()) > 0.57 || std::abs(v.y()) > 0.32) continue;
      x1.push_back(u + (noise_px / focal) * Vec2(RandomGaussian(rng), RandomGaussian(rng)));
      x2.push_back(v + (noise_px / focal) * Vec2(RandomGaussian(rng), RandomGaussian(rng)));
    }
    RelativeMotion prior;
    prior.rotation = R;
    prior.translation = t;
    const RelativePoseResult r = est.Estimate(x1.data(), x2.data(), static_cast<int>(x1.size()), o,
                                              SteadyTime::max(), rng, mask.data(), &prior);
    ASSERT_EQ(r.status, RelativePoseStatus::kOk) << trial;
    Mat3 K;
    ASSERT_TRUE(CentreMotionPerRotation(r, &K)) << trial;
    // R_est = R exp(omega): the estimate's rotation error in camera-1 axes.
    const Eigen::AngleAxisd e(R.transpose() * r.motion.rotation);
    const Vec3 omega = e.angle() * e.axis();
    const Vec3 c_est = -(r.motion.rotation.transpose() * r.motion.translation);
    const Vec3 dc = c_est - c;
    sum_c += dc.squaredNorm();
    sum_residual += (dc - K * omega).squaredNorm();
    sum_rot_deg += RadToDeg(e.angle());
    ++n;
  }
  const double rms_c = std::sqrt(sum_c / n), rms_residual = std::sqrt(sum_residual / n);
  std::printf("facade view: rotation error %.3f deg mean; centre error RMS %.4f, after the predicted trade %.4f\n",
              sum_rot_deg / n, rms_c, rms_residual);
  EXPECT_LT(rms_residual, 0.35 * rms_c);  // measured 0.14-0.22 at seeds 1-5
  // Not the identity of a failed estimate: the unit centre is found to a few degrees.
  EXPECT_LT(rms_c, 0.1);
}

TEST(RelativePose, BadInputIsRefused) {
  RelativePoseEstimator est(10);
  RelativePoseOptions o;
  uint64_t rng = 1;
  std::vector<Vec2> a(12, Vec2(0.1, 0.1)), b(12, Vec2(0.1, 0.1));
  uint8_t mask[12];
  EXPECT_EQ(est.Estimate(a.data(), b.data(), 4, o, SteadyTime::max(), rng, mask).status,
            RelativePoseStatus::kTooFewPoints);
  EXPECT_EQ(est.Estimate(a.data(), b.data(), 12, o, SteadyTime::max(), rng, mask).status,
            RelativePoseStatus::kCapacity);
  a[3].x() = std::nan("");
  EXPECT_EQ(est.Estimate(a.data(), b.data(), 10, o, SteadyTime::max(), rng, mask).status,
            RelativePoseStatus::kInvalidInput);
  RelativePoseOptions bad;
  bad.max_error_px = 0;
  EXPECT_FALSE(bad.Check().empty());
  EXPECT_EQ(est.Estimate(b.data(), b.data(), 10, bad, SteadyTime::max(), rng, mask).status,
            RelativePoseStatus::kInvalidInput);
  // Identical points: no parallax and no spread, never a valid motion.
  const RelativePoseResult r = est.Estimate(b.data(), b.data(), 10, o, SteadyTime::max(), rng, mask);
  EXPECT_NE(r.status, RelativePoseStatus::kOk);
}

TEST(RelativePose, NoHeapAllocationAfterConstruction) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  RelativePoseEstimator est(300);
  RelativePoseOptions o;
  o.focal_px = 500;
  std::vector<uint8_t> mask(300);
  std::vector<Scene> scenes;
  for (int k = 0; k < 3; ++k) scenes.push_back(MakeScene(rng, 250, 0.5, 0.3, 500));
  scenes.push_back(MakeScene(rng, 250, 0.5, 0.2, 500, false, true));
  est.Estimate(scenes[0].x1.data(), scenes[0].x2.data(), 250, o, SteadyTime::max(), rng, mask.data());
  alloc_counter::Start();
  int ok = 0;
  for (const Scene& s : scenes) {
    const RelativePoseResult r = est.Estimate(s.x1.data(), s.x2.data(), 250, o, SteadyTime::max(), rng, mask.data());
    ok += r.status == RelativePoseStatus::kOk || r.status == RelativePoseStatus::kNoParallax;
  }
  EXPECT_EQ(alloc_counter::Stop(), 0);
  EXPECT_EQ(ok, 4);
}

// ---- the filter -------------------------------------------------------------------------

// A synthetic flight at 2 Hz along a smooth curve, camera looking forward
// and slightly down; the truth, VO increments with the noise they declare
// plus the per-step extras the filter assumes, fixes and magnetometer.
struct Flight {
  std::vector<double> t;
  std::vector<Pose> truth;  // world_from_cam
  std::vector<double> yaw_deg;
};

constexpr double kFixSigmaH = 0.6, kFixSigmaU = 0.8, kFixSigmaYawDeg = 2.0;

Flight MakeFlight(uint64_t& rng, int frames) {
  Flight f;
  Vec3 p(683000, 247000, 420);
  double yaw = RandomUniform(rng, -180, 180);
  const double speed = 1.2;  // m/s
  const double turn = RandomUniform(rng, -6, 6);  // deg/s
  for (int k = 0; k < frames; ++k) {
    const double t = 0.5 * k;
    const double yr = turn * std::sin(0.05 * t);
    if (k > 0) {
      yaw = WrapDeg180(yaw + yr * 0.5);
      p += 0.5 * speed * Vec3(std::sin(DegToRad(yaw)), std::cos(DegToRad(yaw)), 0.1 * std::sin(0.1 * t));
    }
    YawPitchRoll ypr;
    ypr.yaw_deg = yaw;
    ypr.pitch_deg = -5 + 2 * std::sin(0.2 * t);
    ypr.roll_deg = 1.5 * std::cos(0.13 * t);
    Pose pose;
    pose.world_from_cam = WorldFromBody(ypr) * BodyFromCamDefault();
    pose.position = p;
    f.t.push_back(t);
    f.truth.push_back(pose);
    f.yaw_deg.push_back(yaw);
  }
  return f;
}

constexpr double kTrueScale = 2.7;  // metres per VO unit

// The VO of the step a -> b with the noise the filter's model declares: the
// increment's own covariance, the per-step extras, the position walk and a
// slow scale walk (about kTrueScale: the VO unit drifts as the options say).
VoIncrement NoisyVo(uint64_t& rng, const Pose& a, const Pose& b, const TrackerOptions& o, double* true_scale = nullptr) {
  double scale = kTrueScale;
  if (true_scale) {
    *true_scale *= 1 + o.scale_walk_per_sqrt_s * std::sqrt(0.5) * RandomGaussian(rng);
    scale = *true_scale;
  }
  VoIncrement vo;
  const Mat3 R = b.world_from_cam.transpose() * a.world_from_cam;  // cam2_from_cam1
  const double rot_sigma = DegToRad(0.2);
  const Vec3 omega = rot_sigma * Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
  vo.rotation_valid = true;
  vo.translation_valid = true;
  // The filter's own per-step yaw extra, as a rotation about camera 1's up axis.
  const Vec3 up_cam1 = a.world_from_cam.transpose() * Vec3::UnitZ();
  const double extra_yaw = DegToRad(o.vo_yaw_sigma_deg) * RandomGaussian(rng);
  vo.cam2_from_cam1 = R * Eigen::AngleAxisd(omega.norm(), omega.norm() > 0 ? Vec3(omega.normalized()) : Vec3::UnitX())
                              .toRotationMatrix() *
                      Eigen::AngleAxisd(extra_yaw, up_cam1).toRotationMatrix();
  vo.rotation_covariance = rot_sigma * rot_sigma * Mat3::Identity();
  const Vec3 walk = o.position_walk_m_per_sqrt_s * std::sqrt(0.5) *
                    Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
  const Vec3 c = a.world_from_cam.transpose() * (b.position - a.position - walk) / scale;
  const double dir_sigma = 0.03 * c.norm();
  vo.cam2_in_cam1 = c * (1 + o.vo_step_sigma * RandomGaussian(rng)) +
                    dir_sigma * Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
  vo.cam2_in_cam1_covariance = dir_sigma * dir_sigma * Mat3::Identity();
  vo.scale_relative_variance = 0;
  return vo;
}

Pose NoisyFix(uint64_t& rng, const Pose& truth, Mat4* cov) {
  Pose p = truth;
  p.position += Vec3(kFixSigmaH * RandomGaussian(rng), kFixSigmaH * RandomGaussian(rng), kFixSigmaU * RandomGaussian(rng));
  const Vec3 up_cam = truth.world_from_cam.transpose() * Vec3::UnitZ();
  // Yaw clockwise: a positive yaw error is a rotation about -Up.
  p.world_from_cam = Eigen::AngleAxisd(-DegToRad(kFixSigmaYawDeg * RandomGaussian(rng)), Vec3::UnitZ()) *
                     truth.world_from_cam;
  (void)up_cam;
  cov->setZero();
  (*cov)(0, 0) = (*cov)(1, 1) = kFixSigmaH * kFixSigmaH;
  (*cov)(2, 2) = kFixSigmaU * kFixSigmaU;
  (*cov)(3, 3) = kFixSigmaYawDeg * kFixSigmaYawDeg;
  return p;
}

struct RunStats {
  int tracked = 0, inside95 = 0;
  double sum_sq_pos = 0, sum_sq_yaw = 0;
  double rmse() const { return std::sqrt(sum_sq_pos / std::max(1, tracked)); }
  double yaw_rmse() const { return std::sqrt(sum_sq_yaw / std::max(1, tracked)); }
  double consistency() const { return static_cast<double>(inside95) / std::max(1, tracked); }
};

void Score(const Tracker& tr, const Pose& truth, double true_yaw_deg, RunStats* st) {
  const Vec3 e = tr.position() - truth.position;
  const Mat3 C = tr.EnuYawCovariance().topLeftCorner<3, 3>();
  st->sum_sq_pos += e.squaredNorm();
  const double ey = WrapDeg180(tr.yaw_deg() - true_yaw_deg);
  st->sum_sq_yaw += ey * ey;
  st->inside95 += e.dot(C.ldlt().solve(e)) < 7.815 ? 1 : 0;
  ++st->tracked;
}

TEST(Tracker, FusesNoisyVoWithSparseFixesConsistently) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  TrackerOptions o;
  RunStats all;
  double worst_scale_err = 0, worst_bias_err = 0;
  for (int run = 0; run < 16; ++run) {
    const Flight f = MakeFlight(rng, 400);
    Tracker tr(o, BodyFromCamDefault());
    const double bias = (RandomUniform01(rng) < 0.5 ? -1 : 1) * RandomUniform(rng, 3, 5);
    RunStats st;
    double true_scale = kTrueScale;
    for (size_t k = 0; k < f.t.size(); ++k) {
      const VoIncrement vo = k == 0 ? VoIncrement{} : NoisyVo(rng, f.truth[k - 1], f.truth[k], o, &true_scale);
      tr.Predict(f.t[k], vo);
      if (k % 12 == 0 || (k < 30 && k % 4 == 0)) {
        Mat4 cov;
        const Pose fix = NoisyFix(rng, f.truth[k], &cov);
        tr.UpdateFix(fix, cov);
      }
      tr.UpdateMagnetometer(f.yaw_deg[k] + bias + 2.5 * RandomGaussian(rng));
      if (tr.tracking() && k >= 40) {  // after the scale has settled
        Score(tr, f.truth[k], f.yaw_deg[k], &st);
        Score(tr, f.truth[k], f.yaw_deg[k], &all);
      }
    }
    EXPECT_GT(st.tracked, 355) << "run " << run;
    // The scale walks; the filter follows it within its own uncertainty.
    worst_scale_err = std::max(worst_scale_err, std::abs(tr.scale() / true_scale - 1));
    EXPECT_LT(std::abs(tr.scale() - true_scale), 4 * std::sqrt(tr.covariance()(4, 4))) << "run " << run;
    worst_bias_err = std::max(worst_bias_err, std::abs(tr.mag_bias_deg() - bias));
  }
  const double fix_rms = std::sqrt(2 * kFixSigmaH * kFixSigmaH + kFixSigmaU * kFixSigmaU);
  RecordProperty("rmse_m", std::to_string(all.rmse()));
  RecordProperty("consistency", std::to_string(all.consistency()));
  std::printf("tracker: RMSE %.3f m (fixes %.3f m), yaw RMSE %.2f deg, consistency %.3f, scale err %.3f, bias err %.2f deg\n",
              all.rmse(), fix_rms, all.yaw_rmse(), all.consistency(), worst_scale_err, worst_bias_err);
  EXPECT_LT(all.rmse(), fix_rms);
  EXPECT_LT(all.yaw_rmse(), kFixSigmaYawDeg);
  EXPECT_GE(all.consistency(), 0.90);
  EXPECT_LE(all.consistency(), 0.99);
  EXPECT_LT(worst_scale_err, 0.15);
  EXPECT_LT(worst_bias_err, 2.0);
}

// The set-up of the filter tests on one random flight: the replayable seed
// and the random state drawn from it, the default options and a tracker in
// the default mount. A test draws its flight first (Fly), then its noise.
class TrackerOnAFlight : public ::testing::Test {
 protected:
  void Fly(int frames) { f = MakeFlight(rng, frames); }

  const uint64_t seed = TestSeed();
  uint64_t rng = seed;
  ::testing::ScopedTrace seed_trace{__FILE__, __LINE__, "replay with MAVLOC_TEST_SEED=" + std::to_string(seed)};
  TrackerOptions o;
  Flight f;
  Tracker tr{o, BodyFromCamDefault()};
};

// Runs a flight with fixes every 8 frames up to frame `until`; returns the tracker.
void RunUntil(uint64_t& rng, const Flight& f, size_t until, const TrackerOptions& o, Tracker* tr) {
  for (size_t k = 0; k < until; ++k) {
    tr->Predict(f.t[k], k == 0 ? VoIncrement{} : NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
    if (k % 8 == 0) {
      Mat4 cov;
      tr->UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov);
    }
  }
}

TEST_F(TrackerOnAFlight, GateRejectsAWrongFix) {
  Fly(200);
  RunUntil(rng, f, 101, o, &tr);
  ASSERT_TRUE(tr.tracking());
  const Vec3 before = tr.position();
  // A confident fix 12 m off (a repetitive facade matched one window bay over).
  Mat4 cov;
  Pose wrong = NoisyFix(rng, f.truth[100], &cov);
  wrong.position += Vec3(12, 0, 0);
  EXPECT_EQ(tr.UpdateFix(wrong, cov), FixDecision::kRejected);
  EXPECT_GT(tr.last_fix_chi2(), o.gate_chi2);
  EXPECT_EQ(tr.position(), before);
  // A wrong yaw alone (20 deg) is rejected too.
  Pose turned = f.truth[100];
  turned.world_from_cam = Eigen::AngleAxisd(DegToRad(20), Vec3::UnitZ()) * turned.world_from_cam;
  EXPECT_EQ(tr.UpdateFix(turned, cov), FixDecision::kRejected);
  // A right one is accepted and resets the streak.
  EXPECT_EQ(tr.rejected_streak(), 2);
  EXPECT_EQ(tr.UpdateFix(NoisyFix(rng, f.truth[100], &cov), cov), FixDecision::kAccepted);
  EXPECT_EQ(tr.rejected_streak(), 0);
}

TEST_F(TrackerOnAFlight, LongGapLosesTheTrackAndTheNextFixRecovers) {
  Fly(300);
  RunUntil(rng, f, 60, o, &tr);
  ASSERT_TRUE(tr.tracking());
  const double scale = tr.scale();
  // No fixes and no VO for 35 s (camera blind): lost once the gap passes max_gap_s
  // or the position sigma grows too large.
  size_t k = 60;
  for (; k < 130; ++k) tr.Predict(f.t[k], VoIncrement{});
  EXPECT_EQ(tr.state(), TrackState::kWaiting);
  // One fix re-initialises with the remembered scale; then tracking resumes.
  Mat4 cov;
  tr.Predict(f.t[k], VoIncrement{});
  EXPECT_EQ(tr.UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov), FixDecision::kInitialised);
  EXPECT_TRUE(tr.tracking());
  EXPECT_NEAR(tr.scale(), scale, 1e-9);
  for (++k; k < 200; ++k) {
    tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
    if (k % 8 == 0) tr.UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov);
  }
  EXPECT_TRUE(tr.tracking());
  EXPECT_LT((tr.position() - f.truth[k - 1].position).norm(), 2.0);
}

TEST_F(TrackerOnAFlight, RejectedStreakLosesTheTrackAndReinitialises) {
  Fly(200);
  RunUntil(rng, f, 80, o, &tr);
  ASSERT_TRUE(tr.tracking());
  // The track has drifted 15 m (say, VO on a moving bus): every fix is
  // rejected until the streak ends the track; the next fix restarts it.
  Mat4 cov;
  size_t k = 80;
  for (int i = 0; i < o.max_rejected_streak; ++i, ++k) {
    tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
    Pose fix = NoisyFix(rng, f.truth[k], &cov);
    fix.position += Vec3(0, 15, 0);
    EXPECT_EQ(tr.UpdateFix(fix, cov), FixDecision::kRejected) << i;
  }
  EXPECT_EQ(tr.state(), TrackState::kWaiting);
  tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
  Pose fix = NoisyFix(rng, f.truth[k], &cov);
  fix.position += Vec3(0, 15, 0);
  EXPECT_EQ(tr.UpdateFix(fix, cov), FixDecision::kInitialised);
  EXPECT_LT((tr.position() - fix.position).norm(), 1e-9);
}

// ---- the GPS height check ------------------------------------------------------

// A canyon GPS height: a bias of 10-18 m, a slow wander (2 m, 60 s) and
// 1.5 m of noise, as the synthetic sensor (tools/synth/sensors.h) and the
// seed's flights. A run of fixes three storeys (10 m) low fails the check
// every time; good fixes almost never; after the GPS bias jumps by 12 m
// the check re-anchors within GpsHeightCheck::kResetStreak fixes.
TEST(GpsHeightCheck, FailsStoreyShiftsAndReanchorsAfterABiasJump) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  GpsHeightCheck check(1.6);
  const double bias = RandomUniform(rng, 10, 18);
  const double a = std::exp(-0.5 / 60.0);  // AR(1) wander per 0.5 s
  double wander = 0;
  int good = 0, good_failed = 0, shifted_failed = 0, failed_after_jump = 0;
  for (int k = 0; k < 400; ++k) {
    wander = a * wander + 2.0 * std::sqrt(1 - a * a) * RandomGaussian(rng);
    const double true_u = 420 + 5 * std::sin(0.01 * k);
    const double gps_u = true_u + bias + (k >= 300 ? 12.0 : 0.0) + wander + 1.5 * RandomGaussian(rng);
    const bool shifted = k >= 150 && k < 156;
    const double fix_u = true_u + 0.3 * RandomGaussian(rng) - (shifted ? 10.0 : 0.0);
    const bool pass = check.Check(gps_u - fix_u, 0.3 * 0.3);
    if (shifted) shifted_failed += pass ? 0 : 1;
    else if (k >= 300) failed_after_jump += pass ? 0 : 1;
    else if (k >= GpsHeightCheck::kMinSamples) {
      ++good;
      good_failed += pass ? 0 : 1;
    }
  }
  EXPECT_EQ(shifted_failed, 6);
  EXPECT_LE(good_failed, good / 50) << "of " << good;
  EXPECT_GE(failed_after_jump, GpsHeightCheck::kResetStreak - 1);
  EXPECT_LE(failed_after_jump, GpsHeightCheck::kResetStreak + 2);
  // Off: everything passes.
  GpsHeightCheck off(0.0);
  EXPECT_TRUE(off.Check(0, 0));
  for (int k = 0; k < 10; ++k) EXPECT_TRUE(off.Check(k % 2 ? 0.0 : 30.0, 0));
}

// The failure it was made for (zurich flight_05): a good track,
// then fixes of a facade matched three storeys off, which agree with each
// other; without the height check four of them end the track and the next
// restarts it 10 m low; with it they are rejected without ending it.
TEST(Tracker, StoreyShiftedFixesDoNotEndATrackWhenGpsHeightsAreGiven) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  for (const bool height_check : {true, false}) {
    uint64_t rng = seed;
    TrackerOptions o;
    if (!height_check) o.gps_height_sigma_m = 0;
    const Flight f = MakeFlight(rng, 200);
    Tracker tr(o, BodyFromCamDefault());
    const double bias = 14.0;
    auto gps_of = [&](size_t k) {
      return Vec3(f.truth[k].position + Vec3(1.0 * RandomGaussian(rng), 1.0 * RandomGaussian(rng),
                                             bias + 1.5 * RandomGaussian(rng)));
    };
    Mat4 cov;
    size_t k = 0;
    for (; k < 80; ++k) {
      tr.Predict(f.t[k], k == 0 ? VoIncrement{} : NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
      const Vec3 gps = gps_of(k);
      if (k % 4 == 0) tr.UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov, &gps);
    }
    ASSERT_TRUE(tr.tracking());
    // Fewer than kResetStreak in a row (that many would re-anchor the check:
    // a GPS bias jump and a long run of look-alikes are not told apart).
    const int shifted = GpsHeightCheck::kResetStreak - 1;
    ASSERT_GT(shifted, o.max_rejected_streak);
    int lost_after = 0;  // shifted fixes until the track was lost (0: never)
    const int rejections_before = tr.height_rejections();  // a good fix may fail (3 sigma)
    for (int i = 0; i < shifted; ++i, ++k) {
      tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
      Pose fix = NoisyFix(rng, f.truth[k], &cov);
      fix.position.z() -= 10.0;
      const Vec3 gps = gps_of(k);
      const FixDecision d = tr.UpdateFix(fix, cov, &gps);
      if (height_check) {
        EXPECT_EQ(d, FixDecision::kRejected) << i;
      }
      if (!tr.tracking() && lost_after == 0) lost_after = i + 1;
    }
    if (height_check) {
      EXPECT_EQ(lost_after, 0);
      // One may pass on a 3-sigma gate (GPS noise 1.5 m, fix 0.8 m): the
      // tracker's gate then rejects it, and one rejection ends nothing.
      EXPECT_GE(tr.height_rejections() - rejections_before, shifted - 1);
      EXPECT_LT(std::abs(tr.position().z() - f.truth[k - 1].position.z()), 2.0);
    } else {
      EXPECT_EQ(lost_after, o.max_rejected_streak) << "the streak rule should have ended the track";
      EXPECT_EQ(tr.height_rejections(), 0);
      EXPECT_GT(std::abs(tr.position().z() - f.truth[k - 1].position.z()), 7.0) << "restarted from a shifted fix";
    }
  }
}

// Elevation of the optical axis (deg): the camera's pitch.
double AxisElevationDeg(const Pose& p) { return RadToDeg(std::asin(p.world_from_cam.col(2).z())); }

// A weak fix (4 deg yaw sigma) whose pitch is 12 deg wrong but whose position
// and yaw pass the gate (zurich flight_00: a far plane of points)
// moves the track's pitch by its weight only, not to its own; VO carried the
// pitch well since the last fix.
TEST_F(TrackerOnAFlight, AWeakFixDoesNotImposeItsTilt) {
  Fly(200);
  RunUntil(rng, f, 101, o, &tr);
  ASSERT_TRUE(tr.tracking());
  const size_t k = 101;
  tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
  Mat4 cov;
  Pose fix = NoisyFix(rng, f.truth[k], &cov);
  cov(3, 3) = 4.0 * 4.0;
  // 12 deg about the camera's x axis (right): the optical axis tilts up.
  fix.world_from_cam = fix.world_from_cam * Eigen::AngleAxisd(DegToRad(12.0), Vec3::UnitX()).toRotationMatrix();
  ASSERT_NEAR(AxisElevationDeg(fix) - AxisElevationDeg(f.truth[k]), 12.0, 0.5);
  EXPECT_EQ(tr.UpdateFix(fix, cov), FixDecision::kAccepted);
  // Replacing the tilt would leave 12 deg; the weight here is at most ~1/3
  // (the VO's tilt variance after a few steps of turning against 16 deg^2).
  EXPECT_LT(std::abs(AxisElevationDeg(tr.world_from_cam()) - AxisElevationDeg(f.truth[k])), 6.0);
}

// The vanishing-point tilt (runtime/vertical.h) is a measurement of pitch
// and roll: a tilt the VO chain got wrong by 8 deg (inside the tilt
// variance's 3 sigma) moves to the measured one; a measurement 6 sigma
// off the track is gated out and changes nothing.
TEST_F(TrackerOnAFlight, VerticalMeasurementCorrectsADriftedTiltAndGrossOnesAreGated) {
  Fly(200);
  RunUntil(rng, f, 101, o, &tr);
  ASSERT_TRUE(tr.tracking());
  const size_t k = 101;
  // This step's VO noise is large (a turn's, 4 deg), so the tilt variance
  // covers the drift below.
  o.vo_yaw_sigma_deg = 4.0;
  tr = Tracker(o, BodyFromCamDefault());
  RunUntil(rng, f, 101, o, &tr);
  ASSERT_TRUE(tr.tracking());
  VoIncrement vo = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
  // The step's rotation tips the camera 8 deg about its x axis.
  vo.cam2_from_cam1 = Eigen::AngleAxisd(DegToRad(8.0), Vec3::UnitX()).toRotationMatrix() * vo.cam2_from_cam1;
  tr.Predict(f.t[k], vo);
  const double drift = std::abs(AxisElevationDeg(tr.world_from_cam()) - AxisElevationDeg(f.truth[k]));
  ASSERT_GT(drift, 6.0);
  const Vec3 true_up = f.truth[k].world_from_cam.transpose() * Vec3::UnitZ();
  Mat3 cov = Mat3::Identity() - true_up * true_up.transpose();
  cov *= DegToRad(0.5) * DegToRad(0.5);
  // Gross: 15 deg about an axis normal to the track's up.
  const Vec3 track_up = tr.predicted_up_in_cam();
  const Vec3 axis = track_up.cross(Vec3::UnitX()).normalized();
  const double tilt_sigma_deg = RadToDeg(std::sqrt(tr.tilt_variance()));
  ASSERT_GT(3.0 * tilt_sigma_deg, drift);  // the measurement of the truth is inside the gate
  const Vec3 gross_up = Eigen::AngleAxisd(DegToRad(std::max(25.0, 6.0 * tilt_sigma_deg)), axis) * track_up;
  const double before_var = tr.tilt_variance();
  EXPECT_FALSE(tr.UpdateVertical(gross_up, cov));
  EXPECT_EQ(tr.tilt_variance(), before_var);
  EXPECT_EQ(tr.vertical_rejections(), 1);
  ASSERT_TRUE(tr.UpdateVertical(true_up, cov));
  const double after = std::abs(AxisElevationDeg(tr.world_from_cam()) - AxisElevationDeg(f.truth[k]));
  std::printf("tilt error %.2f deg -> %.2f deg; tilt sigma %.2f -> %.2f deg\n", drift, after,
              RadToDeg(std::sqrt(before_var)), RadToDeg(std::sqrt(tr.tilt_variance())));
  EXPECT_LT(after, 1.5);
  // Never more confident than one measurement (consecutive frames share their edges).
  EXPECT_GE(tr.tilt_variance(), 0.99 * DegToRad(0.5) * DegToRad(0.5));
  EXPECT_LT(tr.tilt_variance(), before_var);
}

// Look-alike facades: confident wrong fixes, each somewhere else (another
// building's copy of the facade). They disagree with each other, so they do
// not end a track that VO carries, however many in a row; a right fix is
// accepted afterwards.
TEST_F(TrackerOnAFlight, ScatteredWrongFixesDoNotEndTheTrack) {
  Fly(200);
  RunUntil(rng, f, 80, o, &tr);
  ASSERT_TRUE(tr.tracking());
  Mat4 cov;
  size_t k = 80;
  for (int i = 0; i < 3 * o.max_rejected_streak; ++i, ++k) {
    tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
    Pose fix = NoisyFix(rng, f.truth[k], &cov);
    const double angle = RandomUniform(rng, 0, 2 * kPi);
    const double distance = RandomUniform(rng, 8, 20);
    fix.position += Vec3(distance * std::cos(angle), distance * std::sin(angle), 0);
    EXPECT_EQ(tr.UpdateFix(fix, cov), FixDecision::kRejected) << i;
    ASSERT_TRUE(tr.tracking()) << "lost after " << i + 1 << " scattered wrong fixes";
  }
  tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
  EXPECT_EQ(tr.UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov), FixDecision::kAccepted);
  // Not dragged by the wrong fixes (8-20 m away): within the right fix's
  // noise (0.6 / 0.8 m sigma, 1.17 m 3D RMS) and 12 frames of VO drift.
  EXPECT_LT((tr.position() - f.truth[k].position).norm(), 2.0);
}

// A fix that would start a track must agree with the frame's GPS fix: 20 m
// from it (4 m sigma) it is refused, 3 m from it accepted; without GPS, or
// with gps_sigma_m = 0, it starts the track.
TEST(Tracker, StartingFixesMustAgreeWithGps) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  TrackerOptions o;
  const Flight f = MakeFlight(rng, 60);
  Mat4 cov;
  for (const bool gps_used : {true, false}) {
    TrackerOptions oo = o;
    if (!gps_used) oo.gps_sigma_m = 0;
    Tracker tr(oo, BodyFromCamDefault());
    tr.Predict(f.t[0], VoIncrement{});
    const Pose fix = NoisyFix(rng, f.truth[0], &cov);
    const Vec3 far_gps = fix.position + Vec3(12, -16, 15);
    const Vec3 near_gps = fix.position + Vec3(3, 0, 15);
    EXPECT_EQ(tr.UpdateFix(fix, cov, &far_gps), gps_used ? FixDecision::kRejected : FixDecision::kPending);
    EXPECT_EQ(tr.state(), gps_used ? TrackState::kWaiting : TrackState::kInitialising);
    Tracker fresh(oo, BodyFromCamDefault());
    fresh.Predict(f.t[0], VoIncrement{});
    EXPECT_EQ(fresh.UpdateFix(fix, cov, &near_gps), FixDecision::kPending);
    Tracker no_gps(oo, BodyFromCamDefault());
    no_gps.Predict(f.t[0], VoIncrement{});
    EXPECT_EQ(no_gps.UpdateFix(fix, cov, nullptr), FixDecision::kPending);
  }
}

// A track started level, looking north from (100, 200, 10): a fix there at
// t = 0 and a second one 2 m ahead at t = 1.5 s, the VO having measured that
// step (one VO unit per metre). Returns the starting pose.
Pose StartLevelTrack(Tracker* tr, const Mat4& cov) {
  Pose start;
  start.world_from_cam = Eigen::AngleAxisd(-kPi / 2, Vec3::UnitX()).toRotationMatrix();  // looking north, level
  start.position = Vec3(100, 200, 10);
  tr->Predict(0, VoIncrement{});
  tr->UpdateFix(start, cov);
  Pose second = start;
  second.position += start.world_from_cam * Vec3(0, 0, 2.0);
  VoIncrement ahead;
  ahead.rotation_valid = ahead.translation_valid = true;
  ahead.cam2_in_cam1 = Vec3(0, 0, 2.0);
  tr->Predict(1.5, ahead);
  EXPECT_EQ(tr->UpdateFix(second, cov), FixDecision::kInitialised);
  return start;
}

// A VO step in front of a facade that took a climb for a pitch: its rotation
// is off by eps about the camera's x axis and its centre motion by K eps,
// K its own correlation (VoIncrement::cam2_in_cam1_per_rotation). The
// vanishing point corrects the tilt; with the coupling the step's climb comes
// back (the position lands on the truth), without it the height stays off by
// the step's error. A correction too large for the step is clamped to 10 deg
// of its direction.
TEST(Tracker, VerticalCorrectionMovesTheVoStepAlongItsCorrelation) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  Mat4 cov = Mat4::Zero();
  cov.diagonal() << 0.04, 0.04, 0.04, 0.25;
  for (int trial = 0; trial < 20; ++trial) {
    double errors[2] = {0, 0};
    Vec3 moved[2];
    for (int coupled = 0; coupled < 2; ++coupled) {
      TrackerOptions o;
      o.vo_yaw_sigma_deg = 2.0;  // a step's tilt noise that covers the error below
      o.vertical_couples_translation = coupled == 1;
      Tracker tr(o, BodyFromCamDefault());
      uint64_t trial_rng = rng;
      StartLevelTrack(&tr, cov);
      ASSERT_TRUE(tr.tracking());
      const Pose before = tr.world_from_cam();
      // True step: 1 m sideways (camera x) and a climb (camera -y), no turn.
      const double climb = RandomUniform(trial_rng, 0.05, 0.15);
      const Vec3 c_true = Vec3(1.0, -climb, 0.0) / tr.scale();
      const double eps = DegToRad(RandomUniform(trial_rng, 0.5, 1.0));
      Mat3 K = Mat3::Zero();
      K(1, 0) = -6.0 * RandomUniform(trial_rng, 0.7, 1.3) / tr.scale();  // the facade's depth in VO units
      VoIncrement vo;
      vo.rotation_valid = vo.translation_valid = true;
      vo.cam2_from_cam1 = Eigen::AngleAxisd(eps, Vec3::UnitX()).toRotationMatrix();
      vo.cam2_in_cam1 = c_true + K * Vec3(eps, 0, 0);
      vo.rotation_covariance = DegToRad(0.1) * DegToRad(0.1) * Mat3::Identity();
      vo.cam2_in_cam1_covariance = 1e-4 * Mat3::Identity();
      vo.cam2_in_cam1_per_rotation = K;
      tr.Predict(2.0, vo);
      const Vec3 truth = before.position + before.world_from_cam * (tr.scale() * c_true);
      const Mat3 true_world_from_cam = before.world_from_cam;  // no turn
      const Vec3 true_up = true_world_from_cam.transpose() * Vec3::UnitZ();
      Mat3 up_cov = Mat3::Identity() - true_up * true_up.transpose();
      up_cov *= DegToRad(0.2) * DegToRad(0.2);
      ASSERT_TRUE(tr.UpdateVertical(true_up, up_cov)) << trial;
      moved[coupled] = tr.world_from_cam().position;
      errors[coupled] = (tr.world_from_cam().position - truth).norm();
      EXPECT_LT(RotationAngleDeg(tr.world_from_cam().world_from_cam, true_world_from_cam), 0.3) << trial;
    }
    RandomU64(rng);  // the next trial's draws (both runs of this one saw the same)
    EXPECT_LT(errors[1], 0.25 * errors[0]) << trial << ": " << errors[1] << " vs " << errors[0] << " m";
    // Only the height moved (the error was a climb).
    const Vec3 d = moved[1] - moved[0];
    EXPECT_LT(d.head<2>().norm(), 0.1 * std::abs(d.z())) << trial;
  }
  // The clamp: a correlation that would turn the step by 45 deg moves it by 10.
  TrackerOptions o;
  o.vo_yaw_sigma_deg = 2.0;
  Tracker tr(o, BodyFromCamDefault());
  StartLevelTrack(&tr, cov);
  const Pose before = tr.world_from_cam();
  const double eps = DegToRad(1.0);
  VoIncrement vo;
  vo.rotation_valid = vo.translation_valid = true;
  vo.cam2_from_cam1 = Eigen::AngleAxisd(eps, Vec3::UnitX()).toRotationMatrix();
  vo.cam2_in_cam1 = Vec3(1.0, 0, 0) / tr.scale();
  vo.rotation_covariance = DegToRad(0.1) * DegToRad(0.1) * Mat3::Identity();
  vo.cam2_in_cam1_covariance = 1e-4 * Mat3::Identity();
  vo.cam2_in_cam1_per_rotation = Mat3::Zero();
  vo.cam2_in_cam1_per_rotation(1, 0) = -1.0 / eps / tr.scale();  // would move the centre by a whole step
  tr.Predict(2.0, vo);
  const Vec3 predicted = tr.world_from_cam().position;
  const Vec3 up = before.world_from_cam.transpose() * Vec3::UnitZ();
  Mat3 up_cov = (Mat3::Identity() - up * up.transpose()) * DegToRad(0.2) * DegToRad(0.2);
  ASSERT_TRUE(tr.UpdateVertical(up, up_cov));
  const double step = (predicted - before.position).norm();
  EXPECT_NEAR((tr.world_from_cam().position - predicted).norm(), std::tan(DegToRad(10.0)) * step, 0.02 * step);
}

// Pitch and roll come from the last fix: their error tilts every VO step the
// same way, so the height variance grows with the square of the distance
// flown since the fix. Two tracks that differ only in the fix's rotation
// sigma (0.1 vs 2 deg) differ in height variance by (2^2 - 0.1^2) deg^2 x D^2
// after D metres of level flight.
TEST(Tracker, HeightVarianceGrowsWithTheDistanceFlownOnAPropagatedTilt) {
  TrackerOptions o;
  const double sigmas_deg[2] = {0.1, 2.0};
  double height_var[2] = {0, 0};
  const int steps = 20;
  const double step_m = 1.0;
  for (int t = 0; t < 2; ++t) {
    Tracker tr(o, BodyFromCamDefault());
    Mat4 cov = Mat4::Zero();
    cov(0, 0) = cov(1, 1) = cov(2, 2) = 0.01;
    cov(3, 3) = sigmas_deg[t] * sigmas_deg[t];
    StartLevelTrack(&tr, cov);
    ASSERT_TRUE(tr.tracking());
    const double before = tr.covariance()(2, 2);
    VoIncrement step;
    step.rotation_valid = step.translation_valid = true;
    step.cam2_in_cam1 = Vec3(0, 0, step_m / tr.scale());
    for (int k = 0; k < steps; ++k) tr.Predict(2.0 + 0.5 * k, step);
    height_var[t] = tr.covariance()(2, 2) - before;
  }
  const double distance = steps * step_m;
  const double expected = (DegToRad(2.0) * DegToRad(2.0) - DegToRad(0.1) * DegToRad(0.1)) * distance * distance;
  std::printf("height variance after %.0f m: %.4f vs %.4f m^2 (difference %.4f, expected %.4f)\n", distance,
              height_var[0], height_var[1], height_var[1] - height_var[0], expected);
  EXPECT_NEAR(height_var[1] - height_var[0], expected, 0.2 * expected);
}

// Consecutive fixes share the tile's error (the panorama's pose, the facade
// relief the model lacks): a hovering drone fixed 40 times from the same
// map has errors b + w_k, b common (model_sigma) and w_k white. Averaging
// the fixes takes the posterior sigma towards 0 but never its error below
// |b|: without the floor the track is overconfident (about half the runs
// inside the 95% region); with it (the profile's model_position_sigma_m,
// which the localizer also adds to every fix) about 88%: the floor covers b
// but not the few percent the white errors' average adds on top.
TEST(Tracker, CorrelatedMapErrorFloorsThePosterior) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const double model_sigma = 0.15, white_sigma = 0.2, model_yaw_deg = 0.5;
  int inside[2] = {0, 0};
  const int runs = 1000;
  for (int floored = 0; floored < 2; ++floored) {
    uint64_t rng = seed;  // the same draws for both
    TrackerOptions o;
    o.model_position_sigma_m = floored ? model_sigma : 0.0;
    o.model_yaw_sigma_deg = floored ? model_yaw_deg : 0.0;
    for (int run = 0; run < runs; ++run) {
      Tracker tr(o, BodyFromCamDefault());
      Pose start;
      start.world_from_cam = Eigen::AngleAxisd(-kPi / 2, Vec3::UnitX()).toRotationMatrix();  // looking north
      start.position = Vec3(100, 200, 10);
      Pose truth = start;  // where it hovers: 4 m north of the start (well above init_min_baseline_m with the noise)
      truth.position += Vec3(0, 4, 0);
      const Vec3 b = model_sigma * Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
      Mat4 cov = Mat4::Zero();
      cov.topLeftCorner<3, 3>().diagonal().setConstant(white_sigma * white_sigma + model_sigma * model_sigma);
      cov(3, 3) = 0.3 * 0.3 + model_yaw_deg * model_yaw_deg;
      auto noisy = [&](const Pose& p) {
        Pose fix = p;
        fix.position += b + white_sigma * Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
        return fix;
      };
      // Start and a 4 m step forward (initialises the scale), then hover.
      tr.Predict(0, VoIncrement{});
      tr.UpdateFix(noisy(start), cov);
      VoIncrement ahead;
      ahead.rotation_valid = ahead.translation_valid = true;
      ahead.cam2_in_cam1 = Vec3(0, 0, 4.0);
      tr.Predict(0.5, ahead);
      tr.UpdateFix(noisy(truth), cov);
      VoIncrement still;  // hovering: VO measures no motion
      still.rotation_valid = still.translation_valid = true;
      for (int k = 2; k < 40; ++k) {
        tr.Predict(0.5 * k, still);
        tr.UpdateFix(noisy(truth), cov);
      }
      ASSERT_TRUE(tr.tracking());
      const Vec3 e = tr.position() - truth.position;
      const Mat3 C = tr.EnuYawCovariance().topLeftCorner<3, 3>();
      inside[floored] += e.dot(C.ldlt().solve(e)) < 7.815 ? 1 : 0;
      if (floored) {
        const Eigen::SelfAdjointEigenSolver<Mat3> eig(C);
        EXPECT_GE(eig.eigenvalues().minCoeff(), model_sigma * model_sigma * (1 - 1e-9));
        EXPECT_GE(tr.EnuYawCovariance()(3, 3), model_yaw_deg * model_yaw_deg * (1 - 1e-9));
      }
    }
  }
  const double share_raw = static_cast<double>(inside[0]) / runs, share_floored = static_cast<double>(inside[1]) / runs;
  std::printf("inside the 95%% region: %.3f without the floor, %.3f with it\n", share_raw, share_floored);
  EXPECT_LT(share_raw, 0.6);
  EXPECT_GE(share_floored, 0.84);
  EXPECT_LE(share_floored, 0.99);
}

// A turn the VO got wrong: one step claims a rotation 25 deg off the truth
// with a tenth of a degree of uncertainty. The magnetometer readings that
// follow all disagree with the track the same way; the first ones fall
// outside the gate, the third one in a row resets the yaw, which then
// follows the magnetometer. Without the streak rule the yaw stays wrong;
// readings that disagree with each other (a disturbed magnetometer near
// steel) do not trigger it.
TEST(Tracker, AgreeingMagnetometerReadingsCorrectAYawTheVoGotWrong) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const double bias = 4.0;
  double final_error[3] = {0, 0, 0};
  for (int variant = 0; variant < 3; ++variant) {  // 0: rule on, 1: rule off, 2: scattered readings
    uint64_t rng = seed;
    TrackerOptions o;
    // The bad step claims a turn the drone did not make; the turn term would
    // widen the gate by itself (YawVarianceGrowsWithTheTurn): off here, to
    // see the streak rule alone (the VO can also miss a turn it claims not to make).
    o.vo_turn_sigma = 0;
    if (variant == 1) o.mag_streak_reset = 0;
    const Flight f = MakeFlight(rng, 120);
    Tracker tr(o, BodyFromCamDefault());
    size_t k = 0;
    for (; k < 80; ++k) {
      tr.Predict(f.t[k], k == 0 ? VoIncrement{} : NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
      if (k % 8 == 0) {
        Mat4 cov;
        tr.UpdateFix(NoisyFix(rng, f.truth[k], &cov), cov);
      }
      tr.UpdateMagnetometer(f.yaw_deg[k] + bias + 2.5 * RandomGaussian(rng));
    }
    ASSERT_TRUE(tr.tracking());
    VoIncrement bad = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
    const Vec3 up_cam1 = f.truth[k - 1].world_from_cam.transpose() * Vec3::UnitZ();
    bad.cam2_from_cam1 = bad.cam2_from_cam1 * Eigen::AngleAxisd(DegToRad(25), up_cam1).toRotationMatrix();
    tr.Predict(f.t[k], bad);
    ++k;
    EXPECT_GT(std::abs(WrapDeg180(tr.yaw_deg() - f.yaw_deg[k - 1])), 20.0);
    int accepted_at = -1;
    for (int i = 0; i < 8; ++i, ++k) {
      tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
      double reading = f.yaw_deg[k] + bias + 2.5 * RandomGaussian(rng);
      if (variant == 2) reading += (i % 2 == 0 ? 60.0 : -60.0);
      const bool accepted = tr.UpdateMagnetometer(reading);
      if (accepted && accepted_at < 0) accepted_at = i;
    }
    final_error[variant] = std::abs(WrapDeg180(tr.yaw_deg() - f.yaw_deg[k - 1]));
    if (variant == 0) {
      EXPECT_EQ(accepted_at, o.mag_streak_reset - 1);
      // Pulled back to within the magnetometer's noise (and the bias estimate's error).
      EXPECT_LT(final_error[variant], 6.0);
    } else {
      EXPECT_EQ(accepted_at, -1) << "variant " << variant;
      EXPECT_GT(final_error[variant], 20.0) << "variant " << variant;
    }
  }
  std::printf("yaw error after the wrong turn and 8 magnetometer readings: %.1f deg (rule), %.1f (no rule), %.1f (scattered)\n",
              final_error[0], final_error[1], final_error[2]);
}

// The yaw variance a VO step adds grows with the step's turn (vo_turn_sigma
// of the yaw change): two tracks that differ only in one step's rotation
// (0 vs 15 deg about the vertical) differ by (vo_turn_sigma * 15 deg)^2.
TEST(Tracker, YawVarianceGrowsWithTheTurn) {
  TrackerOptions o;
  double yaw_var[2] = {0, 0};
  const double turn_deg[2] = {0.0, 15.0};
  for (int t = 0; t < 2; ++t) {
    Tracker tr(o, BodyFromCamDefault());
    Mat4 cov = Mat4::Zero();
    cov(0, 0) = cov(1, 1) = cov(2, 2) = 0.01;
    cov(3, 3) = 0.25;
    const Pose start = StartLevelTrack(&tr, cov);
    ASSERT_TRUE(tr.tracking());
    const double before = tr.covariance()(3, 3);
    VoIncrement turn;
    turn.rotation_valid = true;
    const Vec3 up_cam = start.world_from_cam.transpose() * Vec3::UnitZ();
    turn.cam2_from_cam1 = Eigen::AngleAxisd(DegToRad(turn_deg[t]), up_cam).toRotationMatrix();
    tr.Predict(2.0, turn);
    EXPECT_NEAR(std::abs(WrapDeg180(tr.yaw_deg() - 0.0)), turn_deg[t], 1e-6);
    yaw_var[t] = tr.covariance()(3, 3) - before;
  }
  const double expected = std::pow(o.vo_turn_sigma * DegToRad(turn_deg[1]), 2);
  EXPECT_NEAR(yaw_var[1] - yaw_var[0], expected, 1e-3 * expected);
}

// One VO step goes wrong (a planar twin's translation: 3 m sideways, with
// the confidence of a good step). The right fix of that frame is outside the
// gate of the prediction with that step but inside the one without it: the
// step is dropped and the fix applied. With the rule off the fix is
// rejected and the track keeps the error. A look-alike 12 m off is still
// rejected with the rule on.
TEST(Tracker, AFixThatContradictsOneVoStepUndoesTheStep) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  for (const bool undo : {true, false}) {
    uint64_t rng = seed;
    TrackerOptions o;
    o.undo_vo_on_rejected_fix = undo;
    const Flight f = MakeFlight(rng, 200);
    Tracker tr(o, BodyFromCamDefault());
    RunUntil(rng, f, 81, o, &tr);
    ASSERT_TRUE(tr.tracking());
    const size_t k = 81;
    VoIncrement bad = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
    bad.cam2_in_cam1 += Vec3(3.0 / kTrueScale, 0, 0);  // camera x: sideways
    tr.Predict(f.t[k], bad);
    // A confident fix (0.15 m, 0.5 deg), as the localizer's are.
    Mat4 tight = Mat4::Zero();
    tight.topLeftCorner<3, 3>() = 0.15 * 0.15 * Mat3::Identity();
    tight(3, 3) = 0.25;
    Pose fix = f.truth[k];
    fix.position += 0.15 * Vec3(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng));
    const FixDecision d = tr.UpdateFix(fix, tight);
    if (undo) {
      EXPECT_EQ(d, FixDecision::kAccepted);
      EXPECT_EQ(tr.vo_steps_undone(), 1);
      EXPECT_LT((tr.position() - f.truth[k].position).norm(), 1.0);  // the 3 m step is gone
      // A look-alike in the next frame: still rejected.
      tr.Predict(f.t[k + 1], NoisyVo(rng, f.truth[k], f.truth[k + 1], o));
      Pose wrong = f.truth[k + 1];
      wrong.position += Vec3(12, 0, 0);
      EXPECT_EQ(tr.UpdateFix(wrong, tight), FixDecision::kRejected);
      EXPECT_EQ(tr.vo_steps_undone(), 1);
    } else {
      EXPECT_EQ(d, FixDecision::kRejected);
      EXPECT_EQ(tr.vo_steps_undone(), 0);
      EXPECT_GT((tr.position() - f.truth[k].position).norm(), 2.0);
    }
  }
}

// A fix one storey off in height and right otherwise: 3.4 sigma of height
// passes the 4-dof gate (16.25) but not the height's own (1 dof, 9.0); 2.5
// sigma passes both. The same through the undo path: after a bad VO step,
// the storey-off fix must not undo it (height_gate_chi2 = 0: it does).
TEST(Tracker, AStoreyOffFixIsGatedOnItsHeightAlone) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  Mat4 tight = Mat4::Zero();  // a confident fix (0.15 m, 0.5 deg), as the localizer's are
  tight.topLeftCorner<3, 3>() = 0.15 * 0.15 * Mat3::Identity();
  tight(3, 3) = 0.25;
  const size_t k = 81;
  for (const double gate : {9.0, 0.0}) {
    uint64_t rng = seed;
    TrackerOptions o;
    o.height_gate_chi2 = gate;
    const Flight f = MakeFlight(rng, 200);
    Tracker tr(o, BodyFromCamDefault());
    RunUntil(rng, f, k, o, &tr);
    ASSERT_TRUE(tr.tracking());
    Tracker without_vo = tr;
    Tracker with_bad_vo = tr;
    tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
    // The prediction without the VO step (the undo path's, wider).
    without_vo.Predict(f.t[k], VoIncrement{});
    const Mat4 S = tr.EnuYawCovariance() + tight;
    const Mat4 S0 = without_vo.EnuYawCovariance() + tight;
    {
      // 3.4 sigma of the wider prediction: outside the height gate on both paths.
      Tracker t = tr;
      const Eigen::Vector4d nu(0, 0, -3.4 * std::sqrt(S0(2, 2)), 0);
      ASSERT_LT(nu.dot(S0.ldlt().solve(nu)), o.gate_chi2);  // inside the 4-dof gate
      Pose fix = t.world_from_cam();
      fix.position.z() += nu(2);
      EXPECT_EQ(t.UpdateFix(fix, tight), gate > 0 ? FixDecision::kRejected : FixDecision::kAccepted) << gate;
    }
    {
      Tracker t = tr;
      const Eigen::Vector4d nu(0, 0, -2.5 * std::sqrt(S(2, 2)), 0);
      Pose fix = t.world_from_cam();
      fix.position.z() += nu(2);
      EXPECT_EQ(t.UpdateFix(fix, tight), FixDecision::kAccepted) << gate;
      EXPECT_EQ(t.vo_steps_undone(), 0);
    }
    // The undo path: a VO step 3 m sideways, then a fix 3.4 sigma (of the
    // prediction without VO) under that prediction.
    const Eigen::Vector4d nu0(0, 0, -3.4 * std::sqrt(S0(2, 2)), 0);
    VoIncrement bad = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
    bad.cam2_in_cam1 += Vec3(3.0 / kTrueScale, 0, 0);
    with_bad_vo.Predict(f.t[k], bad);
    Pose fix = without_vo.world_from_cam();
    fix.position.z() += nu0(2);
    const FixDecision d = with_bad_vo.UpdateFix(fix, tight);
    EXPECT_EQ(d, gate > 0 ? FixDecision::kRejected : FixDecision::kAccepted) << "undo path, gate " << gate;
    EXPECT_EQ(with_bad_vo.vo_steps_undone(), gate > 0 ? 0 : 1);
  }
}

// A VO step that flies backwards (a planar twin of the five-point) is not
// used: the frame is predicted at constant velocity; the next step that
// turns back is used (the drone did turn). Normal flight refuses none.
TEST(Tracker, AVoStepThatTurnsBackIsNotUsedOnce) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const size_t k = 81;
  for (const double max_turn : {120.0, 180.0}) {
    uint64_t rng = seed;
    TrackerOptions o;
    o.max_step_turn_deg = max_turn;
    const Flight f = MakeFlight(rng, 200);  // 1.2 m/s, turning at most 6 deg/s
    Tracker tr(o, BodyFromCamDefault());
    RunUntil(rng, f, k, o, &tr);
    ASSERT_TRUE(tr.tracking());
    EXPECT_EQ(tr.vo_steps_refused(), 0);
    VoIncrement back = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
    back.cam2_in_cam1 = -back.cam2_in_cam1;
    const Vec3 before = tr.position();
    tr.Predict(f.t[k], back);
    // The predicted step against the true one (0.6 m forward).
    const double error = (tr.position() - before - (f.truth[k].position - f.truth[k - 1].position)).norm();
    if (max_turn < 180) {
      EXPECT_EQ(tr.vo_steps_refused(), 1);
      EXPECT_LT(error, 0.3);  // constant velocity
      // Turning back again in the next frame: taken.
      VoIncrement again = NoisyVo(rng, f.truth[k], f.truth[k + 1], o);
      again.cam2_in_cam1 = -again.cam2_in_cam1;
      const Vec3 p = tr.position();
      tr.Predict(f.t[k + 1], again);
      EXPECT_EQ(tr.vo_steps_refused(), 1);
      EXPECT_LT((tr.position() - p).dot(f.truth[k + 1].position - f.truth[k].position), 0);  // it went back
    } else {
      EXPECT_EQ(tr.vo_steps_refused(), 0);
      EXPECT_GT(error, 0.9);  // 0.6 m back instead of forward: 1.2 m off
    }
  }
  TrackerOptions bad;
  bad.max_step_turn_deg = 0;
  EXPECT_FALSE(bad.Check().empty());
  bad = TrackerOptions{};
  bad.height_gate_chi2 = -1;
  EXPECT_FALSE(bad.Check().empty());
}

TEST_F(TrackerOnAFlight, InitialisesTheScaleFromTwoFixes) {
  Fly(60);
  Mat4 cov;
  tr.Predict(f.t[0], VoIncrement{});
  EXPECT_EQ(tr.UpdateFix(NoisyFix(rng, f.truth[0], &cov), cov), FixDecision::kPending);
  EXPECT_EQ(tr.state(), TrackState::kInitialising);
  size_t k = 1;
  for (; k < 20; ++k) tr.Predict(f.t[k], NoisyVo(rng, f.truth[k - 1], f.truth[k], o));
  // 19 frames * 0.6 m = 11 m apart: scale within the fixes' noise over the baseline.
  EXPECT_EQ(tr.UpdateFix(NoisyFix(rng, f.truth[k - 1], &cov), cov), FixDecision::kInitialised);
  EXPECT_TRUE(tr.tracking());
  const double sigma = std::sqrt(tr.covariance()(4, 4));
  EXPECT_LT(std::abs(tr.scale() - kTrueScale), 4 * sigma + 0.05);
  EXPECT_LT(sigma / kTrueScale, 0.15);
}

TEST(Tracker, NoHeapAllocation) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  TrackerOptions o;
  const Flight f = MakeFlight(rng, 100);
  std::vector<VoIncrement> vos(f.t.size());
  std::vector<Pose> fixes(f.t.size());
  std::vector<Mat4> covs(f.t.size());
  for (size_t k = 1; k < f.t.size(); ++k) vos[k] = NoisyVo(rng, f.truth[k - 1], f.truth[k], o);
  for (size_t k = 0; k < f.t.size(); ++k) fixes[k] = NoisyFix(rng, f.truth[k], &covs[k]);
  Tracker tr(o, BodyFromCamDefault());
  alloc_counter::Start();
  for (size_t k = 0; k < f.t.size(); ++k) {
    tr.Predict(f.t[k], vos[k]);
    if (k % 5 == 0) tr.UpdateFix(fixes[k], covs[k]);
    tr.UpdateMagnetometer(f.yaw_deg[k]);
    (void)tr.world_from_cam();
    (void)tr.EnuYawCovariance();
  }
  EXPECT_EQ(alloc_counter::Stop(), 0);
  EXPECT_TRUE(tr.tracking());
}

// ---- frame-to-frame odometry on synthetic features -------------------------------------

// Points on two facades with fixed random descriptors, seen by a camera
// flying past at constant speed and turning slowly; each frame's FeatureSet
// holds the visible points (0.3 px noise, a few flipped descriptor bits).
struct FeatureWorld {
  std::vector<Vec3> points;
  std::vector<std::array<uint8_t, 32>> descriptors;
};

FeatureWorld MakeFeatureWorld(uint64_t& rng) {
  FeatureWorld w;
  for (int i = 0; i < 1500; ++i) {
    const bool left = i % 2 == 0;
    // Facade planes x = -8 and y = 12 (world, metres), texture everywhere on them.
    const Vec3 X = left ? Vec3(-8, RandomUniform(rng, -5, 60), RandomUniform(rng, 0, 12))
                        : Vec3(RandomUniform(rng, -20, 20), 30, RandomUniform(rng, 0, 12));
    w.points.push_back(X);
    std::array<uint8_t, 32> d;
    for (auto& b : d) b = static_cast<uint8_t>(RandomU64(rng));
    w.descriptors.push_back(d);
  }
  return w;
}

Pose CameraAt(int k, double accel = 0.04) {
  YawPitchRoll ypr;
  ypr.yaw_deg = -20 + 1.5 * k;  // turning right slowly while flying north
  ypr.pitch_deg = 2;
  Pose p;
  p.world_from_cam = WorldFromBody(ypr) * BodyFromCamDefault();
  p.position = Vec3(0, 1.0 * k + accel * k * k, 6);  // accelerating: steps 1.04 .. 1.88 m by default
  return p;
}

// The undistorted 640 x 360 camera the feature-world tests look through.
PinholeCamera FeatureWorldCamera() {
  PinholeCamera K;
  K.width = 640;
  K.height = 360;
  K.fx = K.fy = 558;
  K.cx = 319.5;
  K.cy = 179.5;
  return K;
}

void FillFeatures(uint64_t& rng, const FeatureWorld& w, const Pose& cam, const PinholeCamera& K, FeatureSet* fs) {
  fs->Clear(FeatureType::kOrb);
  for (size_t i = 0; i < w.points.size(); ++i) {
    const Vec3 c = cam.CamFromWorld(w.points[i]);
    if (c.z() < 1) continue;
    const double u = K.fx * c.x() / c.z() + K.cx + 0.3 * RandomGaussian(rng);
    const double v = K.fy * c.y() / c.z() + K.cy + 0.3 * RandomGaussian(rng);
    if (u < 0 || v < 0 || u > K.width - 1 || v > K.height - 1) continue;
    std::array<uint8_t, 32> d = w.descriptors[i];
    for (int f = 0; f < 3; ++f) d[RandomIndex(rng, 32)] ^= static_cast<uint8_t>(1u << RandomIndex(rng, 8));
    Keypoint kp;
    kp.x = static_cast<float>(u);
    kp.y = static_cast<float>(v);
    if (!fs->Push(kp, d.data(), 32)) break;
  }
}

TEST(FrameOdometry, MotionAndConsistentStepLengthsWithoutAllocation) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const FeatureWorld world = MakeFeatureWorld(rng);
  const PinholeCamera K = FeatureWorldCamera();
  OdometryOptions o;
  FrameOdometry vo(1500, K, o);
  FeatureSet fs(1500);
  std::vector<double> step_lengths;
  long long allocations = 0;
  for (int k = 0; k < 12; ++k) {
    FillFeatures(rng, world, CameraAt(k), K, &fs);
    ASSERT_GT(fs.size(), 100) << k;
    alloc_counter::Start();
    const VoIncrement inc = vo.Process(fs, 0.5 * k, SteadyTime::max(), rng);
    const long long step_allocations = alloc_counter::Stop();
    if (k >= 2) allocations += step_allocations;
    if (k == 0) {
      EXPECT_FALSE(inc.rotation_valid);
      continue;
    }
    ASSERT_TRUE(inc.translation_valid) << k << " " << ToString(vo.last_info().status);
    const Pose a = CameraAt(k - 1), b = CameraAt(k);
    const Mat3 R_true = b.world_from_cam.transpose() * a.world_from_cam;
    EXPECT_LT(RotationAngleDeg(inc.cam2_from_cam1, R_true), 0.3) << k;
    const Vec3 c_true = a.world_from_cam.transpose() * (b.position - a.position);
    EXPECT_LT(AngleBetweenDeg(inc.cam2_in_cam1, c_true), 5.0) << k;
    step_lengths.push_back(inc.cam2_in_cam1.norm() / c_true.norm());  // VO units per metre
    if (k >= 2) {
      EXPECT_TRUE(vo.last_info().chain_kept) << k;
    }
  }
  // One VO unit along the whole chain although the speed changes (three-view ratios).
  for (double l : step_lengths) EXPECT_NEAR(l / step_lengths.front(), 1.0, 0.10);
  if (alloc_counter::Available()) {
    EXPECT_EQ(allocations, 0);
  }
}

// A step without a three-view scale (here the first, which has none) whose
// five-point RANSAC keeps under min_unchained_inlier_ratio of the matches is
// not passed on: 40% of the second frame's keypoints moved at random (their
// descriptors kept, so they still match) make it distrusted; the clean frame,
// or the rule off, give a valid step.
TEST(FrameOdometry, AnUnchainedStepWithFewInliersIsNotTrusted) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const PinholeCamera K = FeatureWorldCamera();
  for (const bool scrambled : {false, true})
    for (const double min_ratio : {0.8, 0.0}) {
      uint64_t rng = seed;
      const FeatureWorld world = MakeFeatureWorld(rng);
      OdometryOptions o;
      o.min_unchained_inlier_ratio = min_ratio;
      FrameOdometry vo(1500, K, o);
      FeatureSet first(1500), second(1500), moved(1500);
      FillFeatures(rng, world, CameraAt(0), K, &first);
      FillFeatures(rng, world, CameraAt(1), K, &second);
      vo.Process(first, 0.0, SteadyTime::max(), rng);
      moved.Clear(second.type());
      for (int i = 0; i < second.size(); ++i) {
        Keypoint kp = second.keypoints()[i];
        if (scrambled && RandomUniform(rng, 0, 1) < 0.4) {
          kp.x = static_cast<float>(RandomUniform(rng, 0, 639));
          kp.y = static_cast<float>(RandomUniform(rng, 0, 359));
        }
        moved.Push(kp, second.descriptor(i), 32);
      }
      const VoIncrement inc = vo.Process(moved, 0.5, SteadyTime::max(), rng);
      const OdometryInfo& info = vo.last_info();
      SCOPED_TRACE(std::string(scrambled ? "scrambled" : "clean") + " min ratio " + std::to_string(min_ratio));
      ASSERT_EQ(info.status, RelativePoseStatus::kOk);
      EXPECT_FALSE(info.chain_kept);
      const bool distrust = scrambled && min_ratio > 0;
      EXPECT_EQ(info.distrusted, distrust) << info.inliers << " of " << info.matches;
      EXPECT_EQ(inc.translation_valid, !distrust);
      EXPECT_EQ(inc.rotation_valid, !distrust);
    }
}

// ---- the pipeline stage: VO + filter rewriting the Localizer's records ------------------

// Frames of the FeatureWorld flight through TrackingStage, with a "fix" from
// the Localizer every 6th frame from frame 3 on (noisy truth), one wrong fix,
// and the other frames failed (no_match) or corrupt (bad_frame). Every
// readable frame after initialisation gets a pose; the corrupt one keeps its
// bad_frame row (never the predicted pose) and the track carries on past it.
TEST(TrackingStage, EveryReadableFrameAfterInitialisationGetsATrackedOrGlobalPose) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const FeatureWorld world = MakeFeatureWorld(rng);
  CameraInfo camera;
  camera.camera = FeatureWorldCamera();
  RuntimeProfile profile;
  const Geodesy geodesy("EPSG:21781");
  const Vec3 origin(683000, 247000, 400);
  // The tile's WGS84 transform around the flight (as the tile writer fits it).
  const TileGeoTransform geo = FitTileGeoTransform(
      geodesy, GeoBox{origin - Vec3(1000, 1000, 500), origin + Vec3(1000, 1000, 1500)}, origin.z());
  TrackingStage stage(profile, camera, camera.camera, geo);
  PreparedFrame frame(profile.max_keypoints);
  PoseRecord record;
  Localizer::PrepareRecord(&record);
  int first_tracked = -1, tracked = 0, global = 0, rejected = 0;
  double worst_m = 0;
  for (int k = 0; k < 24; ++k) {
    Pose truth = CameraAt(k, 0.0);
    truth.position += origin;
    frame.frame_id = k;
    frame.t_s = 0.5 * k;
    frame.bad = k == 16;
    frame.mag_yaw_deg = -20 + 1.5 * k + 4.0 + RandomGaussian(rng);
    FillFeatures(rng, world, CameraAt(k, 0.0), camera.camera, &frame.features);
    if (frame.bad) frame.features.Clear(FeatureType::kOrb);
    // What Solve() would have written.
    record = PoseRecord{};
    Localizer::PrepareRecord(&record);
    record.frame_id = k;
    record.t_s = frame.t_s;
    record.status = frame.bad ? PoseStatus::kBadFrame : PoseStatus::kNoMatch;
    const bool fix = k >= 3 && k % 6 == 3;
    if (fix) {
      Mat4 cov;
      record.world_from_cam = NoisyFix(rng, truth, &cov);
      if (k == 15) record.world_from_cam.position += Vec3(10, 0, 0);  // a wrong fix
      record.covariance = cov;
      record.status = PoseStatus::kOk;
      record.source = PoseSource::kGlobal;
      record.has_pose = true;
      record.inliers = 40;
      record.cutout = "p0_c1";
    }
    StageTimes times;
    stage.RunOdometry(frame, &times);
    stage.Fuse(frame, &record, &times);
    if (frame.bad) {
      EXPECT_EQ(record.status, PoseStatus::kBadFrame);
      EXPECT_FALSE(record.has_pose);
      EXPECT_TRUE(stage.tracker().tracking()) << "a corrupt frame must not end the track";
      continue;
    }
    if (!stage.tracker().tracking()) {
      EXPECT_EQ(first_tracked, -1) << "lost at frame " << k;
      continue;
    }
    if (first_tracked < 0) first_tracked = k;
    EXPECT_EQ(record.status, PoseStatus::kOk) << k;
    EXPECT_TRUE(record.has_pose);
    EXPECT_TRUE(PositiveDefinite(record.covariance)) << k;
    const double err = (record.world_from_cam.position - truth.position).norm();
    worst_m = std::max(worst_m, err);
    if (record.source == PoseSource::kGlobal) {
      ++global;
      EXPECT_TRUE(fix);
      EXPECT_EQ(record.cutout, "p0_c1");
    } else {
      ++tracked;
      EXPECT_EQ(record.source, PoseSource::kTracked);
      EXPECT_EQ(record.inliers, 0);
      EXPECT_TRUE(record.cutout.empty());
      if (fix) ++rejected;
    }
    EXPECT_NEAR(record.lat_deg, geodesy.Wgs84FromWorld(record.world_from_cam.position).x(), 1e-9);
    EXPECT_GT(times[Stage::kOdometry], 0);
  }
  EXPECT_EQ(first_tracked, 9);  // the second fix (frame 9) starts the track
  EXPECT_EQ(global, 2);         // frames 9 and 21; 15 was wrong
  EXPECT_EQ(rejected, 1);
  EXPECT_EQ(tracked, 24 - 9 - 2 - 1);  // less the two fixes and the corrupt frame 16
  // The run's summary counts the same decisions: frame 3 kept, 9 started
  // the track, 15 rejected, 21 accepted.
  EXPECT_EQ(stage.fix_decisions(FixDecision::kPending), 1);
  EXPECT_EQ(stage.fix_decisions(FixDecision::kInitialised), 1);
  EXPECT_EQ(stage.fix_decisions(FixDecision::kRejected), 1);
  EXPECT_EQ(stage.fix_decisions(FixDecision::kAccepted), 1);
  EXPECT_NE(stage.Summary().find("fixes 4: 1 accepted, 1 started a track, 1 kept to start one, 1 rejected"),
            std::string::npos)
      << stage.Summary();
  // Fixes of 0.6/0.8 m sigma (3D 1.17 m RMS) every 3 s, a corrupt frame
  // that breaks the VO chain (constant speed carries it over).
  EXPECT_LT(worst_m, 3.5);
}

}  // namespace
}  // namespace mavloc
