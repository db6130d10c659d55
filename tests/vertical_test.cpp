// The vanishing-point tilt (runtime/vertical.h) on rendered scenes with a
// known camera: vertical and horizontal 3D edges drawn anti-aliased on a
// noisy, textured background, the camera pitched and rolled at random.
#include <cmath>
#include <cstdio>
#include <random>

#include <opencv2/imgproc.hpp>

#include "runtime/odometry.h"
#include "runtime/relative_pose.h"
#include "runtime/vertical.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

using testing::TestSeed;

PinholeCamera TestCamera() {
  PinholeCamera c;
  c.width = 640;
  c.height = 360;
  c.fx = c.fy = 558;
  c.cx = 329;
  c.cy = 179;
  return c;
}

// world_from_cam of a camera looking north (x east, y down, z north),
// pitched and rolled by up to max_tilt_deg about world axes, any yaw.
Mat3 RandomTiltedCamera(std::mt19937_64& rng, double max_tilt_deg) {
  std::uniform_real_distribution<double> tilt(-max_tilt_deg, max_tilt_deg), yaw(-180, 180);
  Mat3 level;
  level.col(0) = Vec3(1, 0, 0);
  level.col(1) = Vec3(0, 0, -1);
  level.col(2) = Vec3(0, 1, 0);
  const Mat3 R = Eigen::AngleAxisd(DegToRad(yaw(rng)), Vec3::UnitZ()).toRotationMatrix() *
                 Eigen::AngleAxisd(DegToRad(tilt(rng)), Vec3::UnitX()).toRotationMatrix() *
                 Eigen::AngleAxisd(DegToRad(tilt(rng)), Vec3::UnitY()).toRotationMatrix();
  return R * level;
}

// Draws the 3D segment a-b (camera at the origin) if both ends are in front.
void DrawSegment(cv::Mat* img, const PinholeCamera& c, const Mat3& world_from_cam, const Vec3& a, const Vec3& b,
                 int intensity, int thickness) {
  const Vec3 pa = world_from_cam.transpose() * a, pb = world_from_cam.transpose() * b;
  if (pa.z() < 0.5 || pb.z() < 0.5) return;
  const cv::Point2d ia(c.fx * pa.x() / pa.z() + c.cx, c.fy * pa.y() / pa.z() + c.cy);
  const cv::Point2d ib(c.fx * pb.x() / pb.z() + c.cx, c.fy * pb.y() / pb.z() + c.cy);
  // Fixed-point (4 fractional bits) for sub-pixel anti-aliased ends.
  cv::line(*img, cv::Point(cvRound(ia.x * 16), cvRound(ia.y * 16)), cv::Point(cvRound(ib.x * 16), cvRound(ib.y * 16)),
           cv::Scalar(intensity), thickness, cv::LINE_AA, 4);
}

// A street scene around the camera: `verticals` vertical edges (building
// corners, window jambs), as many horizontal ones (sills, cornices) and
// blobs (texture, trees), on noise.
cv::Mat RenderScene(std::mt19937_64& rng, const PinholeCamera& c, const Mat3& world_from_cam, int verticals) {
  cv::Mat img(c.height, c.width, CV_8UC1, cv::Scalar(110));
  std::uniform_real_distribution<double> u01(0, 1);
  const Vec3 forward = world_from_cam.col(2);
  const Vec3 right = world_from_cam.col(0);
  auto point_ahead = [&](double depth_min, double depth_max) {
    const double d = depth_min + (depth_max - depth_min) * u01(rng);
    Vec3 p = d * Vec3(forward.x(), forward.y(), 0).normalized() + (u01(rng) - 0.5) * 1.2 * d * right;
    p.z() = 0;
    return p;
  };
  for (int i = 0; i < 30; ++i) {  // blobs first: edges are drawn over them
    const cv::Point centre(static_cast<int>(u01(rng) * c.width), static_cast<int>(u01(rng) * c.height));
    cv::circle(img, centre, 3 + static_cast<int>(u01(rng) * 25), cv::Scalar(60 + 120 * u01(rng)), -1, cv::LINE_AA);
  }
  for (int i = 0; i < verticals; ++i) {
    const Vec3 base = point_ahead(6, 40);
    const double bottom = -8 + 6 * u01(rng), top = 3 + 15 * u01(rng);
    DrawSegment(&img, c, world_from_cam, base + Vec3(0, 0, bottom), base + Vec3(0, 0, top),
                u01(rng) < 0.5 ? 20 : 220, 2 + static_cast<int>(u01(rng) * 3));
  }
  for (int i = 0; i < verticals; ++i) {
    const Vec3 a = point_ahead(6, 40) + Vec3(0, 0, -6 + 18 * u01(rng));
    const double heading = 2 * M_PI * u01(rng);
    const Vec3 b = a + (2 + 8 * u01(rng)) * Vec3(std::cos(heading), std::sin(heading), 0);
    DrawSegment(&img, c, world_from_cam, a, b, u01(rng) < 0.5 ? 30 : 210, 2);
  }
  cv::Mat noise(img.size(), CV_16SC1);
  cv::randn(noise, 0, 4);
  cv::Mat sum;
  img.convertTo(sum, CV_16SC1);
  sum += noise;
  sum.convertTo(img, CV_8UC1);
  return img;
}

double AngleDeg(const Vec3& a, const Vec3& b) {
  return RadToDeg(std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)));
}

// From a prediction 6 deg off (a drifted VO tilt), the estimate lands
// within a fraction of a degree of the true up, and its sigma covers the
// error.
TEST(Vertical, RecoversTheTrueUpFromADriftedPrediction) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const PinholeCamera cam = TestCamera();
  VerticalEdgeSampler sampler(cam.width, cam.height);
  VerticalEstimator estimator;
  EdgeSamples samples;
  samples.Reserve(cam.width, cam.height, sampler.options().cell_px);
  double worst = 0, worst_normalised = 0;
  const int trials = 12;
  for (int t = 0; t < trials; ++t) {
    const Mat3 W = RandomTiltedCamera(rng, 15.0);
    const cv::Mat img = RenderScene(rng, cam, W, 25);
    sampler.Sample(img, cv::Mat(), &samples);
    const Vec3 true_up = W.transpose() * Vec3::UnitZ();
    const Vec3 axis = true_up.cross(Vec3(0.3, 1, 0.2)).normalized();
    const Vec3 predicted = Eigen::AngleAxisd(DegToRad(6.0), axis) * true_up;
    const VerticalEstimate e = estimator.Estimate(samples, cam, predicted, DegToRad(10.0));
    ASSERT_TRUE(e.valid) << "trial " << t << ": " << samples.count << " samples";
    const double err = AngleDeg(e.up_in_cam, true_up);
    worst = std::max(worst, err);
    worst_normalised = std::max(worst_normalised, err / RadToDeg(e.sigma_rad));
    EXPECT_GE(e.support, 40);
    EXPECT_NEAR(e.up_in_cam.norm(), 1.0, 1e-9);
    EXPECT_TRUE(e.covariance.allFinite());
    EXPECT_NEAR((e.covariance * e.up_in_cam).norm(), 0.0, 1e-12);  // on the tangent plane
  }
  std::printf("worst error %.3f deg, worst error / sigma %.2f over %d scenes\n", worst, worst_normalised, trials);
  EXPECT_LT(worst, 0.5);
  EXPECT_LT(worst_normalised, 4.0);
}

// No vertical structure (blobs, horizontal edges, noise): no measurement,
// rather than one fitted to texture.
TEST(Vertical, NoVerticalEdgesGiveNoMeasurement) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed + 1);
  const PinholeCamera cam = TestCamera();
  VerticalEdgeSampler sampler(cam.width, cam.height);
  VerticalEstimator estimator;
  EdgeSamples samples;
  samples.Reserve(cam.width, cam.height, sampler.options().cell_px);
  int valid = 0;
  for (int t = 0; t < 8; ++t) {
    const Mat3 W = RandomTiltedCamera(rng, 10.0);
    const cv::Mat img = RenderScene(rng, cam, W, 0);
    sampler.Sample(img, cv::Mat(), &samples);
    const VerticalEstimate e = estimator.Estimate(samples, cam, W.transpose() * Vec3::UnitZ(), DegToRad(10.0));
    if (e.valid) ++valid;
  }
  EXPECT_EQ(valid, 0);
  // A blank frame and a frame of the wrong size give no samples.
  sampler.Sample(cv::Mat(cam.height, cam.width, CV_8UC1, cv::Scalar(90)), cv::Mat(), &samples);
  EXPECT_EQ(samples.count, 0);
  sampler.Sample(cv::Mat(100, 100, CV_8UC1, cv::Scalar(90)), cv::Mat(), &samples);
  EXPECT_EQ(samples.count, 0);
}

// Masked pixels (the black border of an undistorted frame) give no samples.
TEST(Vertical, MaskedPixelsAreNotSampled) {
  std::mt19937_64 rng(7);
  const PinholeCamera cam = TestCamera();
  VerticalEdgeSampler sampler(cam.width, cam.height);
  EdgeSamples samples;
  samples.Reserve(cam.width, cam.height, sampler.options().cell_px);
  const cv::Mat img = RenderScene(rng, cam, RandomTiltedCamera(rng, 5.0), 25);
  cv::Mat mask(cam.height, cam.width, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(0, 0, cam.width / 2, cam.height)).setTo(255);
  sampler.Sample(img, mask, &samples);
  ASSERT_GT(samples.count, 0);
  for (int i = 0; i < samples.count; ++i) EXPECT_LT(samples.samples[static_cast<size_t>(i)].x, cam.width / 2 + 1.0f);
}

}  // namespace
}  // namespace mavloc

namespace mavloc {
namespace {

// The fix-versus-vanishing-point tilt check (runtime/odometry.h): a fix at
// the true attitude agrees with a noisy measurement of the truth's up; a fix
// tilted 8 deg never does and one tilted 5 deg rarely (the gate is 4 deg at
// these sigmas); a fix wrong only in yaw has the right tilt and is not this
// check's business (the tracker's gate judges yaw).
TEST(FixTilt, RefusesTiltedFixesAndKeepsRightOnes) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss;
  const double vp_sigma = DegToRad(0.5), fix_tilt_sigma = DegToRad(1.0);
  const double fix_yaw_var_deg2 = 0.3 * 0.3;
  const int trials = 400;
  int right_agree = 0, yawed_agree = 0, tilted_agree = 0, far_agree = 0;
  for (int i = 0; i < trials; ++i) {
    Pose truth;
    truth.world_from_cam = RandomTiltedCamera(rng, 20.0);
    const Vec3 up = truth.world_from_cam.transpose() * Vec3::UnitZ();
    Vec3 a, b;
    TangentBasis(up, &a, &b);
    VerticalEstimate v;
    v.valid = true;
    v.up_in_cam = (up + vp_sigma * (gauss(rng) * a + gauss(rng) * b)).normalized();
    v.covariance = vp_sigma * vp_sigma * (a * a.transpose() + b * b.transpose());
    v.sigma_rad = vp_sigma;
    // A good fix: its own tilt error (fix_tilt_sigma) about a random horizontal axis.
    Pose fix = truth;
    const double phi = std::uniform_real_distribution<double>(0, 2 * kPi)(rng);
    const Vec3 horizontal(std::cos(phi), std::sin(phi), 0);
    fix.world_from_cam = Eigen::AngleAxisd(0.5 * fix_tilt_sigma * gauss(rng), horizontal) * truth.world_from_cam;
    right_agree += FixTiltAgreesWithVertical(fix, fix_yaw_var_deg2, v, fix_tilt_sigma) ? 1 : 0;
    Pose yawed = fix;
    yawed.world_from_cam = Eigen::AngleAxisd(DegToRad(30.0), Vec3::UnitZ()) * fix.world_from_cam;
    yawed_agree += FixTiltAgreesWithVertical(yawed, fix_yaw_var_deg2, v, fix_tilt_sigma) ? 1 : 0;
    Pose tilted = truth;
    tilted.world_from_cam = Eigen::AngleAxisd(DegToRad(5.0), horizontal) * truth.world_from_cam;
    tilted_agree += FixTiltAgreesWithVertical(tilted, fix_yaw_var_deg2, v, fix_tilt_sigma) ? 1 : 0;
    tilted.world_from_cam = Eigen::AngleAxisd(DegToRad(8.0), horizontal) * truth.world_from_cam;
    far_agree += FixTiltAgreesWithVertical(tilted, fix_yaw_var_deg2, v, fix_tilt_sigma) ? 1 : 0;
  }
  std::printf("agree: right %d, yawed 30 deg %d, tilted 5 deg %d, 8 deg %d of %d\n", right_agree, yawed_agree,
              tilted_agree, far_agree, trials);
  EXPECT_GE(right_agree, trials * 99 / 100);
  EXPECT_GE(yawed_agree, trials * 99 / 100);
  EXPECT_LE(tilted_agree, trials * 5 / 100);
  EXPECT_EQ(far_agree, 0);
  // No measurement: nothing to check against.
  VerticalEstimate none;
  Pose any;
  any.world_from_cam = RandomTiltedCamera(rng, 60.0);
  EXPECT_TRUE(FixTiltAgreesWithVertical(any, fix_yaw_var_deg2, none, fix_tilt_sigma));
}

}  // namespace
}  // namespace mavloc
