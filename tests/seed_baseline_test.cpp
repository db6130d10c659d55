// Tests of the peers' own code (tools/peers/seed_peers.h): the COLMAP pose and
// pixel conventions, the text model written and read back, the baseline's
// 2D-3D lookup in a coordinate map, and which cutouts are regular. No COLMAP
// needed; a few milliseconds.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "builder/coordinate_map.h"
#include "common/camera.h"
#include "common/error.h"
#include "common/random.h"
#include "common/rotation.h"
#include "tests/test_util.h"
#include "tools/peers/seed_peers.h"

namespace mavloc {
namespace {

using seed::ColmapCamera;
using seed::ColmapImage;

// A random camera pose near an LV03 position, looking roughly level.
Pose RandomPose(uint64_t& rng) {
  YawPitchRoll ypr;
  ypr.yaw_deg = RandomUniform(rng, -180, 180);
  ypr.pitch_deg = RandomUniform(rng, -30, 30);
  ypr.roll_deg = RandomUniform(rng, -10, 10);
  Pose p;
  p.world_from_cam = WorldFromCamFromBody(WorldFromBody(ypr));
  p.position = Vec3(683000 + RandomUniform(rng, -500, 500), 247000 + RandomUniform(rng, -500, 500),
                    400 + RandomUniform(rng, 0, 30));
  return p;
}

// COLMAP's projection: X_cam = R X + t, pixel = (fx x/z + cx, fy y/z + cy)
// with COLMAP's principal point (top-left pixel centre at 0.5, 0.5).
Vec2 ColmapProject(const ColmapImage& im, const ColmapCamera& cam, const Vec3& X_colmap_world) {
  const Vec3 Xc = im.cam_from_world.toRotationMatrix() * X_colmap_world + im.t_cam_from_world;
  return Vec2(cam.fx * Xc.x() / Xc.z() + cam.cx, cam.fy * Xc.y() / Xc.z() + cam.cy);
}

TEST(ColmapExport, PoseConventionAndPixelsAgreeBothWays) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const Vec3 origin(683200, 247100, 410);
  const PinholeCamera pin = PinholeCamera::Centred(640, 360, 90);
  const ColmapCamera cam = seed::ColmapCameraFromPinhole(3, pin);
  EXPECT_DOUBLE_EQ(cam.cx, 320.0);  // OpenCV 319.5 + 0.5
  EXPECT_DOUBLE_EQ(cam.cy, 180.0);
  double fx = 0, fy = 0, cx = 0, cy = 0;
  ASSERT_EQ(std::sscanf(seed::ColmapCameraParams(cam).c_str(), "%lf,%lf,%lf,%lf", &fx, &fy, &cx, &cy), 4);
  EXPECT_EQ(fx, pin.fx);  // 17 digits: exact
  EXPECT_EQ(fy, pin.fy);
  EXPECT_EQ(cx, 320.0);
  EXPECT_EQ(cy, 180.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Pose pose = RandomPose(rng);
    const ColmapImage im = seed::ColmapImageFromPose(7, 3, "db/x.png", pose, origin);
    // The camera centre in COLMAP's frame is -R^T t = position - origin.
    const Vec3 centre = -(im.cam_from_world.toRotationMatrix().transpose() * im.t_cam_from_world);
    EXPECT_LT((centre - (pose.position - origin)).norm(), 1e-9);
    EXPECT_GE(im.cam_from_world.w(), 0.0);
    // A point in front of the camera lands on the same pixel (+0.5) both ways.
    const Vec3 cam_point(RandomUniform(rng, -5, 5), RandomUniform(rng, -3, 3), RandomUniform(rng, 4, 40));
    const Vec3 X = pose.WorldFromCam(cam_point);
    Vec2 px_opencv;
    ASSERT_TRUE(pin.Project(pose.CamFromWorld(X), &px_opencv));
    const Vec2 px_colmap = ColmapProject(im, cam, X - origin);
    EXPECT_LT((px_colmap - (px_opencv + Vec2(0.5, 0.5))).norm(), 1e-6) << "trial " << trial;
    // And back.
    const Pose back = seed::PoseFromColmapImage(im, origin);
    EXPECT_LT((back.position - pose.position).norm(), 1e-8);
    EXPECT_LT(RotationAngleDeg(back.world_from_cam, pose.world_from_cam), 1e-7);
  }
}

TEST(ColmapExport, ImagesTextRoundTripAndPointCount) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const Vec3 origin(600000, 200000, 500);
  testing::ScratchDir dir("seed_colmap");
  std::vector<ColmapImage> written;
  std::vector<Pose> poses;
  for (int i = 0; i < 5; ++i) {
    poses.push_back(RandomPose(rng));
    written.push_back(seed::ColmapImageFromPose(i + 1, 1, "db/p" + std::to_string(i) + "_y045_p20.png", poses.back(), origin));
  }
  seed::WriteColmapImages(dir.File("images.txt"), written);
  const std::vector<ColmapImage> read = seed::ReadColmapImages(dir.File("images.txt"));
  ASSERT_EQ(read.size(), written.size());
  for (size_t i = 0; i < read.size(); ++i) {
    EXPECT_EQ(read[i].image_id, written[i].image_id);
    EXPECT_EQ(read[i].name, written[i].name);
    EXPECT_EQ(read[i].num_points3d, 0);
    const Pose back = seed::PoseFromColmapImage(read[i], origin);
    EXPECT_LT((back.position - poses[i].position).norm(), 1e-7);  // 17 digits in the text
    EXPECT_LT(RotationAngleDeg(back.world_from_cam, poses[i].world_from_cam), 1e-6);
  }
  // As COLMAP's model_converter writes it: the points line holds X Y POINT3D_ID triples.
  testing::WriteText(dir.File("reg.txt"),
                     "# Image list with two lines of data per image:\n"
                     "# Number of images: 2, mean observations per image: 1.5\n"
                     "4 1 0 0 0 1 2 3 2 query/17.png\n"
                     "10.5 20.5 -1 30 40 12 50 60 13 70 80 -1\n"
                     "5 1 0 0 0 0 0 0 2 query/18.png\n"
                     "\n");
  const std::vector<ColmapImage> reg = seed::ReadColmapImages(dir.File("reg.txt"));
  ASSERT_EQ(reg.size(), 2u);
  EXPECT_EQ(reg[0].num_points3d, 2);
  EXPECT_EQ(reg[1].num_points3d, 0);
  EXPECT_EQ(reg[1].name, "query/18.png");
  const Pose p = seed::PoseFromColmapImage(reg[0], origin);
  EXPECT_LT((p.position - (origin - Vec3(1, 2, 3))).norm(), 1e-12);  // identity rotation: C = -t
  testing::WriteText(dir.File("bad.txt"), "4 1 0 0 x 1 2 3 2 query/17.png\n\n");
  EXPECT_THROW(seed::ReadColmapImages(dir.File("bad.txt")), InputError);
  EXPECT_THROW(seed::ReadColmapImages(dir.File("missing.txt")), InputError);
}

TEST(ColmapExport, KeypointBlobFromHex) {
  // 1.0f = 0x3F800000, -2.5f = 0xC0200000, 320.5f = 0x43A04000, little-endian bytes.
  const std::vector<float> v = seed::FloatsFromHexBlob("0000803F000020C00040A043", "k.txt", 3);
  ASSERT_EQ(v.size(), 3u);
  EXPECT_EQ(v[0], 1.0f);
  EXPECT_EQ(v[1], -2.5f);
  EXPECT_EQ(v[2], 320.5f);
  EXPECT_TRUE(seed::FloatsFromHexBlob("", "k.txt", 1).empty());
  EXPECT_EQ(seed::FloatsFromHexBlob("0000803f", "k.txt", 1).at(0), 1.0f);  // lower case
  EXPECT_THROW(seed::FloatsFromHexBlob("0000803", "k.txt", 1), InputError);
  EXPECT_THROW(seed::FloatsFromHexBlob("0000803G", "k.txt", 1), InputError);
}

// A coordinate map cast analytically: a camera in front of a vertical wall
// (plane N = n0) with a sky band (no hit) at the top.
CoordinateMap WallMap(const Pose& world_from_cam, const PinholeCamera& cam, const Vec3& origin, double wall_n,
                      int sky_rows) {
  CoordinateMap m;
  m.cutout_id = "p0_y000_p20";
  m.origin = origin;
  m.world_from_cam = world_from_cam;
  m.camera = cam;
  m.enu = cv::Mat(cam.height, cam.width, CV_32FC3);
  m.depth = cv::Mat(cam.height, cam.width, CV_32F);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const Vec3 ray = world_from_cam.world_from_cam * cam.Unproject(Vec2(x, y));
      const double s = (wall_n - world_from_cam.position.y()) / ray.y();
      if (y < sky_rows || !(s > 0)) {
        m.enu.at<cv::Vec3f>(y, x) = cv::Vec3f(nan, nan, nan);
        m.depth.at<float>(y, x) = nan;
        continue;
      }
      const Vec3 rel = world_from_cam.position + s * ray - origin;
      m.enu.at<cv::Vec3f>(y, x) = cv::Vec3f(static_cast<float>(rel.x()), static_cast<float>(rel.y()), static_cast<float>(rel.z()));
      m.depth.at<float>(y, x) = static_cast<float>(world_from_cam.CamFromWorld(origin + rel).z());
    }
  return m;
}

TEST(SeedBaseline, WorldPointLookupReprojectsToTheKeypoint) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const PinholeCamera cam = PinholeCamera::Centred(160, 90, 90);
  const Vec3 origin(683000, 247000, 400);
  Pose pose;
  pose.world_from_cam = WorldFromCamFromBody(WorldFromBody({RandomUniform(rng, -20, 20), RandomUniform(rng, 0, 20), 0}));
  pose.position = origin + Vec3(RandomUniform(rng, -50, 50), RandomUniform(rng, -50, 50), RandomUniform(rng, 1, 3));
  const CoordinateMap map = WallMap(pose, cam, origin, pose.position.y() + 12, 10);

  // Through the EXR file as the baseline reads it.
  testing::ScratchDir dir("seed_map");
  WriteCoordinateMapExr(dir.File("m.exr"), map);
  const CoordinateMap read = ReadCoordinateMapExr(dir.File("m.exr"));

  int looked_up = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const cv::Point2f kp(static_cast<float>(RandomUniform(rng, -0.49, cam.width - 0.51)),
                         static_cast<float>(RandomUniform(rng, 10.5, cam.height - 0.51)));
    Vec3 X;
    ASSERT_TRUE(seed::WorldPointAtPixel(read, kp, &X)) << kp;
    ++looked_up;
    // The point lies on the wall, and reprojects within half a pixel per axis
    // (nearest pixel, no interpolation).
    EXPECT_NEAR(X.y(), pose.position.y() + 12, 1e-3);
    Vec2 px;
    ASSERT_TRUE(cam.Project(pose.CamFromWorld(X), &px));
    EXPECT_LE(std::abs(px.x() - kp.x), 0.5 + 1e-3) << kp;
    EXPECT_LE(std::abs(px.y() - kp.y), 0.5 + 1e-3) << kp;
    EXPECT_EQ(std::lround(px.x()), std::lround(kp.x));
  }
  EXPECT_EQ(looked_up, 200);
  Vec3 X;
  EXPECT_FALSE(seed::WorldPointAtPixel(read, cv::Point2f(20, 3), &X));       // sky
  EXPECT_FALSE(seed::WorldPointAtPixel(read, cv::Point2f(20, 9.4f), &X));    // rounds into the sky
  EXPECT_TRUE(seed::WorldPointAtPixel(read, cv::Point2f(20, 9.6f), &X));     // rounds onto the wall
  EXPECT_FALSE(seed::WorldPointAtPixel(read, cv::Point2f(-0.6f, 40), &X));   // outside
  EXPECT_FALSE(seed::WorldPointAtPixel(read, cv::Point2f(159.6f, 40), &X));  // outside
  EXPECT_FALSE(seed::WorldPointAtPixel(read, cv::Point2f(std::numeric_limits<float>::quiet_NaN(), 40), &X));
}

TEST(SeedBaseline, RegularCutoutsAreThePanoramaViewsOnly) {
  EXPECT_TRUE(seed::IsRegularCutoutId("p1_y045_p20", "p1"));
  EXPECT_TRUE(seed::IsRegularCutoutId("p1_y022.5_p20", "p1"));
  EXPECT_TRUE(seed::IsRegularCutoutId("p1_y000_p-10", "p1"));
  EXPECT_FALSE(seed::IsRegularCutoutId("p1_a090_h08.5", "p1"));  // air view
  EXPECT_FALSE(seed::IsRegularCutoutId("p10_y045_p20", "p1"));   // another panorama
  EXPECT_FALSE(seed::IsRegularCutoutId("p1_y045", "p1"));
  EXPECT_FALSE(seed::IsRegularCutoutId("p1", "p1"));
}

}  // namespace
}  // namespace mavloc
