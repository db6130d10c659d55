// Round trips of every convention of docs/dataset.md#frames-and-conventions:
// rotations, quaternions, pinhole (plain and distorted), equirectangular,
// cutouts.
#include <gtest/gtest.h>

#include <random>

#include <opencv2/calib3d.hpp>

#include "common/camera.h"
#include "common/rotation.h"
#include "tests/test_util.h"
#include "tools/synth/generator.h"

namespace mavloc {
namespace {

// The strong AR.Drone 2.0 lens of docs/design.md#numbers-from-the-seed, as the
// synthetic world uses it.
PinholeCamera ArDroneFront() { return synth::ArDroneCamera(); }

TEST(Rotation, NorthTurnsIntoHeading) {
  // docs/dataset.md: Rz(-yaw) turns North (0,1,0) into (sin yaw, cos yaw, 0).
  for (double yaw : {0.0, 30.0, 90.0, -45.0, 179.0}) {
    const Vec3 f = WorldFromBody({yaw, 0, 0}) * Vec3(0, 1, 0);
    EXPECT_NEAR(f.x(), std::sin(DegToRad(yaw)), 1e-12);
    EXPECT_NEAR(f.y(), std::cos(DegToRad(yaw)), 1e-12);
    EXPECT_NEAR(f.z(), 0, 1e-12);
  }
}

TEST(Rotation, PitchUpAndRollRightDown) {
  const Vec3 forward = WorldFromBody({0, 10, 0}) * Vec3(0, 1, 0);
  EXPECT_GT(forward.z(), 0.17);  // nose up
  const Vec3 right = WorldFromBody({0, 0, 10}) * Vec3(1, 0, 0);
  EXPECT_LT(right.z(), -0.17);  // right side down
  // Yaw 90: facing East, the body's right points South.
  const Vec3 r90 = WorldFromBody({90, 0, 0}) * Vec3(1, 0, 0);
  EXPECT_NEAR(r90.y(), -1, 1e-12);
}

TEST(Rotation, CameraLooksAlongBodyForward) {
  const Mat3 world_from_cam = WorldFromCamFromBody(WorldFromBody({90, 0, 0}));
  // Optical axis (0,0,1) looks East; image down (0,1,0) is world down.
  EXPECT_NEAR((world_from_cam * Vec3(0, 0, 1) - Vec3(1, 0, 0)).norm(), 0, 1e-12);
  EXPECT_NEAR((world_from_cam * Vec3(0, 1, 0) - Vec3(0, 0, -1)).norm(), 0, 1e-12);
}

TEST(Rotation, YawPitchRollQuaternionRoundTrip) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> yaw(-180, 180), pitch(-89, 89), roll(-179.9, 179.9);
  for (int i = 0; i < 2000; ++i) {
    const YawPitchRoll in{yaw(rng), pitch(rng), roll(rng)};
    const Mat3 r = WorldFromBody(in);
    ASSERT_NEAR((r.transpose() * r - Mat3::Identity()).norm(), 0, 1e-12);
    // Through a quaternion (w, x, y, z) and back.
    const Quat q(r);
    const Mat3 r2 = RotationFromQuaternion(q.w(), q.x(), q.y(), q.z());
    const YawPitchRoll out = YawPitchRollFromWorldFromBody(r2);
    EXPECT_NEAR(WrapDeg180(out.yaw_deg - in.yaw_deg), 0, 1e-8) << i;
    EXPECT_NEAR(out.pitch_deg, in.pitch_deg, 1e-8) << i;
    EXPECT_NEAR(WrapDeg180(out.roll_deg - in.roll_deg), 0, 1e-8) << i;
    EXPECT_LT(RotationAngleDeg(r, r2), 1e-8);
  }
}

TEST(Rotation, GimbalLockKeepsTheRotation) {
  const Mat3 r = WorldFromBody({37, 90, 0});
  EXPECT_LT(RotationAngleDeg(r, WorldFromBody(YawPitchRollFromWorldFromBody(r))), 1e-6);
}

TEST(Rotation, RotationAngleIsAccurateForSmallAngles) {
  EXPECT_NEAR(RotationAngleDeg(Mat3::Identity(), RotZ(DegToRad(1e-5))), 1e-5, 1e-12);
  EXPECT_NEAR(RotationAngleDeg(RotX(0.3), RotX(0.3) * RotY(DegToRad(2.0))), 2.0, 1e-10);
}

void ExpectPinholeRoundTrip(const PinholeCamera& cam) {
  double worst = 0;
  for (double v = 0; v <= cam.height - 1; v += 0.5)
    for (double u = 0; u <= cam.width - 1; u += 0.5) {
      const Vec3 ray = cam.Unproject(Vec2(u, v));
      ASSERT_NEAR(ray.norm(), 1.0, 1e-12);
      Vec2 back;
      ASSERT_TRUE(cam.Project(ray * 7.0, &back));
      worst = std::max(worst, (back - Vec2(u, v)).norm());
    }
  EXPECT_LT(worst, 1e-6) << "worst pixel -> ray -> pixel error";
}

TEST(Pinhole, RoundTripWholeImage) {
  ExpectPinholeRoundTrip(PinholeCamera::Centred(640, 360, 120));
  ExpectPinholeRoundTrip(ArDroneFront().Undistorted());
}

TEST(Pinhole, DistortedRoundTripWholeImage) { ExpectPinholeRoundTrip(ArDroneFront()); }

TEST(Pinhole, CentredConvention) {
  const PinholeCamera c = PinholeCamera::Centred(640, 360, 90);
  EXPECT_DOUBLE_EQ(c.cx, 319.5);
  EXPECT_DOUBLE_EQ(c.cy, 179.5);
  EXPECT_DOUBLE_EQ(c.fx, 320.0);  // W / (2 tan 45 deg)
  Vec2 p;
  ASSERT_TRUE(c.Project(Vec3(0, 0, 1), &p));
  EXPECT_NEAR((p - Vec2(319.5, 179.5)).norm(), 0, 1e-12);
  EXPECT_FALSE(c.Project(Vec3(0, 0, -1), &p));  // behind the camera
}

TEST(Pinhole, DistortionMatchesOpenCv) {
  // Our radtan model must be OpenCV's: compare with cv::projectPoints.
  const PinholeCamera cam = ArDroneFront();
  std::vector<cv::Point3d> pts;
  for (double x = -0.6; x <= 0.6; x += 0.1)
    for (double y = -0.35; y <= 0.35; y += 0.07) pts.emplace_back(x, y, 1.0);
  cv::Mat k = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  cv::Mat d = (cv::Mat_<double>(1, 5) << cam.dist[0], cam.dist[1], cam.dist[2], cam.dist[3], cam.dist[4]);
  std::vector<cv::Point2d> cv_px;
  cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k, d, cv_px);
  for (size_t i = 0; i < pts.size(); ++i) {
    Vec2 ours;
    cam.Project(Vec3(pts[i].x, pts[i].y, pts[i].z), &ours);
    EXPECT_NEAR(ours.x(), cv_px[i].x, 1e-9);
    EXPECT_NEAR(ours.y(), cv_px[i].y, 1e-9);
  }
}

TEST(Pinhole, UndistortionMapsInvertTheLens) {
  const PinholeCamera raw = ArDroneFront();
  const PinholeCamera target = raw.Undistorted();
  cv::Mat mx, my;
  raw.UndistortionMaps(target, &mx, &my);
  ASSERT_EQ(mx.rows, 360);
  ASSERT_EQ(mx.cols, 640);
  for (int v = 0; v < 360; v += 37)
    for (int u = 0; u < 640; u += 41) {
      // The raw pixel the map points at must unproject to the target pixel's ray.
      const Vec3 ray_raw = raw.Unproject(Vec2(mx.at<float>(v, u), my.at<float>(v, u)));
      const Vec3 ray_target = target.Unproject(Vec2(u, v));
      EXPECT_LT((ray_raw - ray_target).norm(), 1e-5);  // float32 map precision
    }
}

TEST(Equirectangular, RoundTripWholeImage) {
  for (int h : {64, 1664}) {
    const Equirectangular eq{2 * h, h};
    double worst = 0;
    const double step = h > 100 ? 3.7 : 0.5;
    for (double v = 0; v <= h - 1; v += step)
      for (double u = 0; u <= 2 * h - 1; u += step) {
        const Vec2 back = eq.Pixel(eq.BodyRay(Vec2(u, v)));
        worst = std::max(worst, (back - Vec2(u, v)).norm());
      }
    EXPECT_LT(worst, 1e-6) << "H=" << h;
  }
}

TEST(Equirectangular, CentreColumnLooksForward) {
  const Equirectangular eq{3328, 1664};
  // Between the two centre columns: straight ahead on the horizon.
  const Vec3 r = eq.BodyRay(Vec2(3328 / 2.0 - 0.5, 1664 / 2.0 - 0.5));
  EXPECT_NEAR((r - Vec3(0, 1, 0)).norm(), 0, 1e-12);
  // A quarter turn to the right is +90 deg longitude: body x (right).
  const Vec3 right = eq.BodyRay(Vec2(3328 * 0.75 - 0.5, 1664 / 2.0 - 0.5));
  EXPECT_NEAR((right - Vec3(1, 0, 0)).norm(), 0, 1e-12);
  // The top row looks up.
  EXPECT_GT(eq.BodyRay(Vec2(100, 0)).z(), 0.999);
}

TEST(Cutout, RaysEqualPanoramaRays) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ang(-180, 180), small(-5, 5), uni(0, 1);
  const Equirectangular eq{3328, 1664};
  for (int trial = 0; trial < 50; ++trial) {
    const Mat3 world_from_pano = WorldFromBody({ang(rng), small(rng), small(rng)});
    CutoutSpec spec;
    spec.yaw_deg = ang(rng);
    spec.pitch_deg = 40 * uni(rng) - 10;
    spec.hfov_deg = 60 + 60 * uni(rng);
    const PinholeCamera cam = spec.Camera();
    const Mat3 world_from_cam = spec.WorldFromCam(world_from_pano);
    for (int k = 0; k < 20; ++k) {
      const Vec2 px(uni(rng) * (cam.width - 1), uni(rng) * (cam.height - 1));
      const Vec3 world_ray = world_from_cam * cam.Unproject(px);
      // The same world direction seen by the panorama...
      const Vec2 pano_px = eq.Pixel(world_from_pano.transpose() * world_ray);
      const Vec3 pano_world_ray = world_from_pano * eq.BodyRay(pano_px);
      EXPECT_LT((pano_world_ray - world_ray).norm(), 1e-9);
      // ...and back into the cutout to the same pixel.
      Vec2 back;
      ASSERT_TRUE(cam.Project(world_from_cam.transpose() * pano_world_ray, &back));
      EXPECT_LT((back - px).norm(), 1e-6);
    }
  }
}

TEST(Cutout, CentreLooksAtRelativeYawAndPitch) {
  CutoutSpec spec;
  spec.yaw_deg = 90;
  spec.pitch_deg = 20;
  spec.hfov_deg = 120;
  const Mat3 world_from_pano = WorldFromBody({30, 0, 0});
  const Vec3 axis = spec.WorldFromCam(world_from_pano) * Vec3(0, 0, 1);
  // Heading 30 + 90 = 120 deg, 20 deg up.
  EXPECT_NEAR(axis.x(), std::sin(DegToRad(120)) * std::cos(DegToRad(20)), 1e-12);
  EXPECT_NEAR(axis.y(), std::cos(DegToRad(120)) * std::cos(DegToRad(20)), 1e-12);
  EXPECT_NEAR(axis.z(), std::sin(DegToRad(20)), 1e-12);
  EXPECT_NEAR(spec.Camera().fx, 640 / (2 * std::tan(DegToRad(60))), 1e-12);
}

TEST(Pose, CamFromWorldInvertsWorldFromCam) {
  Pose p;
  p.world_from_cam = WorldFromCamFromBody(WorldFromBody({12, -3, 4}));
  p.position = Vec3(683800.25, 247900.5, 460.0);
  const Vec3 x(683810.0, 247905.0, 470.0);
  EXPECT_LT((p.WorldFromCam(p.CamFromWorld(x)) - x).norm(), 1e-9);
}

}  // namespace
}  // namespace mavloc
