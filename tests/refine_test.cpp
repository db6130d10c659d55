// Geotag refinement (builder/refine.h, builder/sky_segmentation.h):
// - the exact skyline of SkylineModel against a hand computation for a box,
//   and against the Embree-rendered mask for random poses in a box street;
// - segmentation + refinement end to end on a panorama rendered here of a box
//   street, from random geotag errors of the seed's size;
// - the synthetic tiny world (mavloc-synth's generator): median error at
//   most 0.15 m and 0.3 deg, none worse than 0.5 m / 1 deg unless flagged.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "builder/refine.h"
#include "builder/sky_segmentation.h"
#include "common/camera.h"
#include "common/dataset_io.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "tests/test_util.h"
#include "tools/synth/generator.h"

namespace mavloc {
namespace {

// A large world origin, as in LV03, so the double re-centring is exercised.
const Vec3 kOrigin(683000.0, 247000.0, 400.0);

// Axis-aligned box [lo, hi] (relative to kOrigin) as 6 quads, outward normals.
void AddBox(Mesh* m, const Vec3& lo, const Vec3& hi, int id) {
  auto P = [&](int x, int y, int z) -> Vec3 {
    return kOrigin + Vec3(x ? hi.x() : lo.x(), y ? hi.y() : lo.y(), z ? hi.z() : lo.z());
  };
  const int faces[6][4][3] = {{{0, 0, 0}, {0, 1, 0}, {1, 1, 0}, {1, 0, 0}}, {{0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}},
                              {{0, 0, 0}, {1, 0, 0}, {1, 0, 1}, {0, 0, 1}}, {{0, 1, 0}, {0, 1, 1}, {1, 1, 1}, {1, 1, 0}},
                              {{0, 0, 0}, {0, 0, 1}, {0, 1, 1}, {0, 1, 0}}, {{1, 0, 0}, {1, 1, 0}, {1, 1, 1}, {1, 0, 1}}};
  for (const auto& f : faces) {
    int v[4];
    for (int k = 0; k < 4; ++k) v[k] = m->AddVertex(P(f[k][0], f[k][1], f[k][2]));
    m->AddTriangle(v[0], v[1], v[2], 0, id);
    m->AddTriangle(v[0], v[2], v[3], 0, id);
  }
}

// A street along North (E = 0), blocks of varying height and depth on both
// sides with gaps between them: skyline steps observe the along-street position.
Mesh BoxStreet() {
  Mesh m;
  const double heights[] = {12, 16, 10, 14, 18, 11, 15, 13};
  int id = 0;
  for (int side = -1; side <= 1; side += 2)
    for (int k = 0; k < 4; ++k) {
      const double n0 = -40 + k * 21 + (side > 0 ? 6 : 0), n1 = n0 + 17;
      const double e_near = side * (6.0 + 0.5 * k), e_far = side * 20.0;
      AddBox(&m, Vec3(std::min(e_near, e_far), n0, 0), Vec3(std::max(e_near, e_far), n1, heights[id]), id);
      ++id;
    }
  return m;
}

Pose PanoPose(const Vec3& rel_position, const YawPitchRoll& ypr) {
  Pose p;
  p.position = kOrigin + rel_position;
  p.world_from_cam = WorldFromBody(ypr);
  return p;
}

TEST(SkylineModel, BoxAgainstHandComputation) {
  Mesh m;
  AddBox(&m, Vec3(5, -10, 0), Vec3(15, 10, 12), 0);
  const RayCaster caster(m);
  const SkylineModel model(m, caster);
  // Camera 2 m up, looking North: body x = East. The near wall E = 5 is seen
  // for azimuths with tan(phi) >= 0.5; its top edge (10 m above the camera)
  // lies at elevation atan(10 / (5 / sin phi)) = atan(2 sin phi).
  const int n = 720;
  std::vector<double> el(n);
  model.Skyline(PanoPose(Vec3(0, 0, 2), {0, 0, 0}), n, 0.0, el.data());
  const double phi_min_deg = RadToDeg(std::atan(0.5));  // 26.57 deg: the wall's corner at N = 10
  for (int j = 0; j < n; ++j) {
    const double phi_deg = ((j + 0.5) / n - 0.5) * 360;
    if (phi_deg <= phi_min_deg || phi_deg >= 180 - phi_min_deg) {
      EXPECT_TRUE(std::isnan(el[j])) << "azimuth " << phi_deg << ": nothing of the box above the horizon";
      continue;
    }
    const double expect = RadToDeg(std::atan(2 * std::sin(DegToRad(phi_deg))));
    EXPECT_NEAR(el[j], expect, 1e-9) << "azimuth " << phi_deg;
  }
  // Yawed by 30 deg: the same skyline, shifted by 30 deg of azimuth.
  std::vector<double> yawed(n);
  model.Skyline(PanoPose(Vec3(0, 0, 2), {30, 0, 0}), n, 0.0, yawed.data());
  for (int j = 0; j < n; ++j) {
    const int k = (j + 60) % n;  // 30 deg = 60 columns of 0.5 deg
    if (std::isnan(el[k])) {
      EXPECT_TRUE(std::isnan(yawed[j]));
    } else {
      EXPECT_NEAR(yawed[j], el[k], 1e-9);
    }
  }
}

TEST(SkylineModel, AgreesWithEmbreeMaskForRandomPoses) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const Mesh m = BoxStreet();
  const RayCaster caster(m);
  const SkylineModel model(m, caster);
  const int W = 832, H = W / 2;
  for (int trial = 0; trial < 4; ++trial) {
    const Pose pose = PanoPose(Vec3(RandomUniform(rng, -3, 3), RandomUniform(rng, -20, 20), RandomUniform(rng, 1.5, 4)),
                               {RandomUniform(rng, -180, 180), RandomUniform(rng, -5, 5), RandomUniform(rng, -5, 5)});
    const cv::Mat mask = RenderModelMask(caster, pose, W, 0.0);
    std::vector<double> el(W);
    model.Skyline(pose, W, 0.0, el.data());
    int bad = 0, compared = 0;
    for (int u = 0; u < W; ++u) {
      int first = -1;  // first row from the top that sees the model
      for (int v = 0; v < H / 2 && first < 0; ++v)
        if (mask.at<uint8_t>(v, u) == 255) first = v;
      if (first < 0) {
        // No pixel centre above the horizon sees the model: the exact skyline
        // is absent or below the first row under the horizon.
        if (std::isfinite(el[u]) && el[u] > 180.0 / H) ++bad;
        continue;
      }
      ++compared;
      const double lat_first = (0.5 - (first + 0.5) / H) * 180, lat_above = lat_first + 180.0 / H;
      // The skyline lies between the centre of the first model row and the sky row above it.
      if (!(std::isfinite(el[u]) && el[u] >= lat_first - 1e-4 && (first == 0 || el[u] <= lat_above + 1e-4))) ++bad;
    }
    EXPECT_GT(compared, W / 3);
    EXPECT_LE(bad, W / 200) << "trial " << trial;
  }
}

// A panorama of the box street rendered here: sky gradient with soft
// "clouds", textured facades (a window grid), grey ground.
cv::Mat RenderBoxPanorama(const RayCaster& caster, const Pose& pose, int W) {
  const int H = W / 2;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(90, 90, 90));
  const Equirectangular eq{W, H};
  std::vector<Ray> rays(static_cast<size_t>(W));
  std::vector<RayHit> hits(static_cast<size_t>(W));
  for (int v = 0; v < H / 2; ++v) {
    for (int u = 0; u < W; ++u) {
      rays[u].origin = pose.position;
      rays[u].direction = pose.world_from_cam * eq.BodyRay(Vec2(u, v));
    }
    caster.CastMany(rays.data(), rays.size(), hits.data());
    for (int u = 0; u < W; ++u) {
      const Vec3 d = rays[u].direction.normalized();
      cv::Vec3b c;
      if (hits[u].hit) {
        const Vec3 p = hits[u].Point(rays[u].origin, d) - kOrigin;
        const bool window = std::fmod(std::abs(p.z()), 3.0) > 1.2 && std::fmod(std::abs(p.x() + p.y()), 4.0) > 2.5;
        const int shade = hits[u].normal.z() > 0.5 ? 60 : (std::abs(hits[u].normal.x()) > 0.5 ? 150 : 120);
        c = window ? cv::Vec3b(70, 60, 50) : cv::Vec3b(shade / 2, shade * 2 / 3, shade);
      } else {
        const double up = std::max(0.0, d.z());
        const double cloud = 0.5 + 0.5 * std::sin(d.x() * 7.0) * std::cos(d.y() * 5.0);
        const double b = 255 - 80 * up, g = 225 - 70 * up + 20 * cloud, r = 200 - 90 * up + 30 * cloud;
        c = cv::Vec3b(cv::saturate_cast<uint8_t>(b), cv::saturate_cast<uint8_t>(g), cv::saturate_cast<uint8_t>(r));
      }
      img.at<cv::Vec3b>(v, u) = c;
    }
  }
  return img;
}

TEST(Refine, RecoversBoxStreetPoseFromSeedSizedGeotagErrors) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed ^ 0x5eed;
  const Mesh m = BoxStreet();
  const RayCaster caster(m);
  const SkylineModel model(m, caster);
  const Pose truth = PanoPose(Vec3(0.7, 3, 2.5), {8, 0.6, -0.8});
  const cv::Mat pano = RenderBoxPanorama(caster, truth, 1664);

  // SegmentSky finds the rendered skyline to a fraction of a pixel.
  const SkyLine sky = SegmentSky(pano, 2.0);
  std::vector<double> el(1664);
  model.Skyline(truth, 1664, 2.0, el.data());
  std::vector<double> diff;
  for (int u = 0; u < 1664; ++u)
    if (std::isfinite(el[u]) && std::isfinite(sky.elevation_deg[u])) diff.push_back(std::abs(el[u] - sky.elevation_deg[u]));
  ASSERT_GT(diff.size(), 800u);
  std::nth_element(diff.begin(), diff.begin() + diff.size() / 2, diff.end());
  // Point-sampled pixels quantise the edge: median |error| of a quarter pixel expected.
  EXPECT_LT(diff[diff.size() / 2], 0.1) << "median skyline segmentation error, deg (pixel = 0.216 deg)";

  for (int trial = 0; trial < 2; ++trial) {
    // Geotag error of the seed's size: about 3.7 m horizontally, 1 m in
    // height, 1.9 deg in heading, a degree in pitch/roll.
    const double a = RandomUniform(rng, 0, 2 * kPi);
    const Vec3 dpos(3.5 * std::cos(a), 3.5 * std::sin(a), RandomUniform(rng, -1, 1));
    const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(truth.world_from_cam);
    Pose initial;
    initial.position = truth.position + dpos;
    initial.world_from_cam = WorldFromBody({ypr.yaw_deg + RandomUniform(rng, -2, 2),
                                            ypr.pitch_deg + RandomUniform(rng, -1, 1),
                                            ypr.roll_deg + RandomUniform(rng, -1, 1)});
    const RefineReport r = RefinePanoramaPose(pano, initial, model, RefineOptions{});
    const double e_pos = (r.optimised.position - truth.position).norm();
    const double e_rot = RotationAngleDeg(r.optimised.world_from_cam, truth.world_from_cam);
    EXPECT_TRUE(r.refined) << r.reason;
    EXPECT_LT(e_pos, 0.15) << "trial " << trial;
    EXPECT_LT(e_rot, 0.3) << "trial " << trial;
    EXPECT_GT(r.score_after, r.score_before);
    EXPECT_LT(r.median_residual_after_deg, 0.1);
  }
}

TEST(Refine, BadInputIsReportedNotThrown) {
  const Mesh m = BoxStreet();
  const RayCaster caster(m);
  const SkylineModel model(m, caster);
  const Pose p = PanoPose(Vec3(0, 0, 2.5), {0, 0, 0});
  RefineReport r = RefinePanoramaPose(cv::Mat(), p, model, RefineOptions{});
  EXPECT_FALSE(r.refined);
  EXPECT_EQ((r.final.position - p.position).norm(), 0.0);
  r = RefinePanoramaPose(cv::Mat(100, 100, CV_8UC3, cv::Scalar(0, 0, 0)), p, model, RefineOptions{});
  EXPECT_FALSE(r.refined);
  // A panorama with no sky at all (e.g. a black image): flagged, pose kept.
  r = RefinePanoramaPose(cv::Mat(832, 1664, CV_8UC3, cv::Scalar(0, 0, 0)), p, model, RefineOptions{});
  EXPECT_FALSE(r.refined);
  EXPECT_FALSE(r.reason.empty());
  RefineOptions bad;
  bad.coarse_columns = 4;
  EXPECT_FALSE(bad.Check().empty());
  EXPECT_TRUE(RefineOptions{}.Check().empty());
}

// The tiny synthetic world: geotags with the seed's error, the model lacking
// the balconies, awnings, signs, trees and cars of the rendered world.
TEST(Refine, TinySyntheticWorldMeetsTheIssueTargets) {
  testing::ScratchDir dir("refine_tiny");
  synth::Preset preset = synth::PresetByName("tiny");
  preset.flights = 0;       // panoramas only
  preset.stitched = true;   // <pano_id>.jpg, no tiles to stitch
  preset.zoom = 2;          // 1664 x 832: the refinement's analysis width
  preset.threads = 2;
  synth::GenerateDataset(preset, 1, dir.path().string(), false);

  const std::string ds = dir.path().string();
  const DatasetInfo info = ReadDatasetInfo(ds + "/dataset.json");
  const Geodesy geodesy(info.crs);
  const Mesh cadastral = ReadObj(ds + "/model/cadastral.obj");
  const RayCaster caster(cadastral);
  const SkylineModel model(cadastral, caster);
  std::vector<PanoramaTruth> truth = ReadPanoramaTruth(ds + "/groundtruth/panoramas.csv");
  const std::vector<PanoramaGeotag> tags = ReadPanoramaIndex(ds + "/panoramas/index.csv");
  ASSERT_EQ(truth.size(), tags.size());
  std::vector<double> before_m, pos_m, rot_deg;
  int flagged = 0;
  for (size_t i = 0; i < tags.size(); ++i) {
    ASSERT_EQ(tags[i].pano_id, truth[i].pano_id);
    ASSERT_TRUE(tags[i].height_m.has_value());
    Pose initial;
    initial.position = geodesy.WorldFromWgs84(tags[i].lat_deg, tags[i].lon_deg, *tags[i].height_m);
    initial.world_from_cam = WorldFromBody(tags[i].orientation);
    const cv::Mat pano = cv::imread(ds + "/panoramas/" + tags[i].pano_id + ".jpg", cv::IMREAD_COLOR);
    ASSERT_FALSE(pano.empty());
    const RefineReport r = RefinePanoramaPose(pano, initial, model, RefineOptions{});
    const Pose& t = truth[i].world_from_pano;
    before_m.push_back((initial.position - t.position).norm());
    const double e_pos = (r.optimised.position - t.position).norm();
    const double e_rot = RotationAngleDeg(r.optimised.world_from_cam, t.world_from_cam);
    std::printf("[refine tiny] %s: before %.2f m %.2f deg, after %.3f m %.3f deg, %s, %d evals, %.1f s\n",
                tags[i].pano_id.c_str(), before_m.back(), RotationAngleDeg(initial.world_from_cam, t.world_from_cam),
                e_pos, e_rot, r.reason.c_str(), r.iterations, r.seconds);
    if (!r.refined) {
      ++flagged;
      continue;
    }
    pos_m.push_back(e_pos);
    rot_deg.push_back(e_rot);
    EXPECT_LT(e_pos, 0.5) << tags[i].pano_id << " refined but worse than 0.5 m";
    EXPECT_LT(e_rot, 1.0) << tags[i].pano_id << " refined but worse than 1 deg";
  }
  EXPECT_LE(flagged, 1);
  ASSERT_FALSE(pos_m.empty());
  std::sort(pos_m.begin(), pos_m.end());
  std::sort(rot_deg.begin(), rot_deg.end());
  EXPECT_LE(pos_m[pos_m.size() / 2], 0.15);
  EXPECT_LE(rot_deg[rot_deg.size() / 2], 0.3);
}

}  // namespace
}  // namespace mavloc
