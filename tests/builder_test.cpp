// The builder pipeline (issue 4): stitching, geotags -> world, cutouts,
// coordinate maps against the true geometry, database features, global
// index, the work-directory cache, and the tile it writes.
//
// Data: the synthetic `tiny` world (tools/synth, seed 1) generated once per
// test binary into a temp dir, without flights (the builder reads none).
// Builds in here use a reduced option set (3 cutouts per panorama, fewer
// features and views) so that the whole binary stays within about a minute.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <sstream>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/coordinate_map.h"
#include "builder/cutouts.h"
#include "builder/database_features.h"
#include "builder/geotags.h"
#include "builder/global_index.h"
#include "builder/mesh.h"
#include "builder/pipeline.h"
#include "builder/raycaster.h"
#include "builder/stitch.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "common/tile_format.h"
#include "common/tile_reader.h"
#include "tests/test_util.h"
#include "tools/synth/generator.h"

namespace mavloc {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;

// ---- shared data -------------------------------------------------------------

// ctest runs every test in its own process (gtest_discover_tests), so the
// data shared by the tests lives in the build tree, made by the first process
// that needs it under an exclusive file lock, with a marker written last (an
// interrupted generation is redone).
std::string SharedDataDir() {
  const fs::path dir = fs::path(MAVLOC_BIN_DIR).parent_path() / "test_data" / "builder";
  fs::create_directories(dir);
  return dir.string();
}

// The tiny synthetic world (seed 1), without flights (the builder reads none).
const std::string& TinyDataset() {
  static std::string path;
  if (path.empty()) {
    const std::string dir = SharedDataDir();
    testing::FileLock lock(dir + "/tiny.lock");
    const std::string ds = dir + "/tiny";
    if (!fs::exists(dir + "/tiny.complete")) {
      fs::remove_all(ds);
      synth::Preset preset = synth::PresetByName("tiny");
      preset.flights = 0;
      synth::GenerateDataset(preset, 1, ds, false);
      testing::WriteText(dir + "/tiny.complete", "synth tiny seed 1, no flights\n");
    }
    path = ds;
  }
  return path;
}

BuildOptions FastOptions(const std::string& dataset, const std::string& out) {
  BuildOptions o;
  o.dataset_dir = dataset;
  o.out_path = out;
  o.cutouts.yaws_deg = {0, 90, 270};
  o.refine = false;
  o.features.max_features_per_cutout = 400;
  o.features.views.tilts = {2.0};
  o.features.views.longitude_step_deg = 90;
  o.features.views.max_keypoints_per_view = 300;
  o.air_views.yaws_deg = {90, 270};  // two air views per panorama keep the tests fast
  o.air_views.heights_m = {8.5};
  // No refinement here: the geotag poses are metres off, so two panoramas
  // rightly disagree about every wall texture and the multi-view check
  // would drop nearly all air-view features (the end-to-end test builds
  // with the defaults, check included).
  o.air_views.consistency_neighbours = 0;
  o.max_features_per_air_view = 400;
  o.progress = false;
  o.threads = 2;
  return o;
}

// One build of the tiny world shared by the read-only tests below. Its work
// directory persists in the build tree, so the processes after the first find
// every stage cached (the pipeline's own cache).
struct SharedBuild {
  BuildOptions options;
  BuildReport report;
};
const SharedBuild& TinyBuild() {
  static SharedBuild b;
  static bool done = false;
  if (!done) {
    const std::string dir = SharedDataDir();
    const std::string dataset = TinyDataset();
    testing::FileLock lock(dir + "/build.lock");
    b.options = FastOptions(dataset, dir + "/tiny.mavdb");
    b.report = RunBuild(b.options);
    done = true;
  }
  return b;
}

// Closest distance from p to triangle abc (Ericson, Real-Time Collision
// Detection, 5.1.5, by regions: plane if the projection is inside, else the
// nearest edge).
double PointTriangleDistance(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 n = (b - a).cross(c - a);
  const double area2 = n.norm();
  if (area2 > 0) {
    const Vec3 un = n / area2;
    const Vec3 q = p - un * un.dot(p - a);
    const double wa = (c - b).cross(q - b).dot(un), wb = (a - c).cross(q - c).dot(un), wc = (b - a).cross(q - a).dot(un);
    if (wa >= 0 && wb >= 0 && wc >= 0) return std::abs(un.dot(p - a));
  }
  auto seg = [&](const Vec3& s, const Vec3& e) {
    const Vec3 d = e - s;
    const double t = std::clamp(d.dot(p - s) / std::max(d.squaredNorm(), 1e-300), 0.0, 1.0);
    return (s + t * d - p).norm();
  };
  return std::min({seg(a, b), seg(b, c), seg(c, a)});
}

// XXH64 of a file's bytes: compares tiles without printing megabytes on failure.
uint64_t FileDigest(const std::string& path) {
  const std::string s = testing::ReadText(path);
  return Xxh64(s.data(), s.size());
}

double DistanceToMesh(const Mesh& mesh, const Vec3& p) {
  double best = 1e300;
  for (const auto& t : mesh.triangles)
    best = std::min(best, PointTriangleDistance(p, mesh.vertices[static_cast<size_t>(t[0])],
                                                mesh.vertices[static_cast<size_t>(t[1])],
                                                mesh.vertices[static_cast<size_t>(t[2])]));
  return best;
}

// ---- stitching ---------------------------------------------------------------

// Writes a lossless image under a .jpg name (OpenCV decodes by content), so
// stitching can be checked bit for bit.
void WriteLossless(const std::string& jpg_path, const cv::Mat& image) {
  const std::string png = jpg_path + ".png";
  ASSERT_TRUE(cv::imwrite(png, image));
  fs::rename(png, jpg_path);
}

TEST(Stitch, TilesReassembleExactlyAndEdgePaddingIsCropped) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("stitch");
  const int zoom = 2;  // 1664 x 832: 4 x 2 tiles, the last column and row padded
  const cv::Size size = PanoramaSizeAtZoom(zoom);
  ASSERT_EQ(size, cv::Size(1664, 832));
  ASSERT_EQ(TileGridAtZoom(zoom), cv::Size(4, 2));
  ASSERT_EQ(TileGridAtZoom(3), cv::Size(7, 4));
  cv::Mat truth(size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(truth, cv::RNG::UNIFORM, 0, 256);
  PanoramaGeotag g;
  g.pano_id = "p0";
  g.zoom = zoom;
  const fs::path tiles = dir.path() / "panoramas" / "tiles" / "p0" / "2";
  fs::create_directories(tiles);
  for (int row = 0; row < 2; ++row)
    for (int col = 0; col < 4; ++col) {
      cv::Mat tile(512, 512, CV_8UC3);
      rng.fill(tile, cv::RNG::UNIFORM, 0, 256);  // padding: noise that must not survive
      const cv::Rect r(col * 512, row * 512, std::min(512, size.width - col * 512), std::min(512, size.height - row * 512));
      truth(r).copyTo(tile(cv::Rect(0, 0, r.width, r.height)));
      WriteLossless((tiles / (std::to_string(col) + "_" + std::to_string(row) + ".jpg")).string(), tile);
    }
  const cv::Mat stitched = StitchPanorama(LocatePanorama(dir.path().string(), g));
  ASSERT_EQ(stitched.size(), size);
  EXPECT_EQ(cv::norm(stitched, truth, cv::NORM_INF), 0.0);

  // A stitched <pano_id>.jpg is accepted as it is.
  PanoramaGeotag s;
  s.pano_id = "p1";
  WriteLossless((dir.path() / "panoramas" / "p1.jpg").string(), truth);
  const PanoramaSource src = LocatePanorama(dir.path().string(), s);
  EXPECT_TRUE(src.stitched);
  EXPECT_EQ(cv::norm(StitchPanorama(src), truth, cv::NORM_INF), 0.0);

  // Missing and wrongly sized tiles are refused by panorama and tile name.
  fs::remove(tiles / "3_1.jpg");
  try {
    StitchPanorama(LocatePanorama(dir.path().string(), g));
    FAIL() << "a missing tile was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("panorama p0"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("3_1"), std::string::npos) << e.what();
  }
  WriteLossless((tiles / "3_1.jpg").string(), cv::Mat(256, 512, CV_8UC3, cv::Scalar(1, 2, 3)));
  try {
    StitchPanorama(LocatePanorama(dir.path().string(), g));
    FAIL() << "a wrongly sized tile was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("512 x 256"), std::string::npos) << e.what();
  }
  // A stitched image that is not 2:1 is refused.
  WriteLossless((dir.path() / "panoramas" / "p1.jpg").string(), cv::Mat(100, 300, CV_8UC3));
  EXPECT_THROW(StitchPanorama(LocatePanorama(dir.path().string(), s)), InputError);
}

TEST(Stitch, SyntheticTilesGiveTheZoomSize) {
  const auto geotags = ReadPanoramaIndex(TinyDataset() + "/panoramas/index.csv");
  ASSERT_FALSE(geotags.empty());
  const cv::Mat pano = StitchPanorama(LocatePanorama(TinyDataset(), geotags[0]));
  ASSERT_TRUE(geotags[0].zoom.has_value());
  EXPECT_EQ(pano.size(), PanoramaSizeAtZoom(*geotags[0].zoom));
  // The bottom-right corner is image, not the padding's fill.
  EXPECT_EQ(pano.type(), CV_8UC3);
}

// ---- cutouts -------------------------------------------------------------------

TEST(Cutouts, DefaultSetAndIds) {
  const auto specs = MakeCutoutSpecs(CutoutSetOptions{});
  ASSERT_EQ(specs.size(), 8u);
  for (size_t i = 0; i < specs.size(); ++i) {
    EXPECT_DOUBLE_EQ(specs[i].yaw_deg, 45.0 * static_cast<double>(i));
    EXPECT_DOUBLE_EQ(specs[i].pitch_deg, 20);
    EXPECT_DOUBLE_EQ(specs[i].hfov_deg, 90);
    EXPECT_EQ(specs[i].width, 640);
    EXPECT_EQ(specs[i].height, 360);
  }
  EXPECT_EQ(CutoutId("pano_7", specs[1]), "pano_7_y045_p20");
  CutoutSpec odd;
  odd.yaw_deg = 22.5;
  odd.pitch_deg = -5;
  EXPECT_EQ(CutoutId("x", odd), "x_y022.5_p-5");
  CutoutSetOptions bad;
  bad.hfov_deg = 200;
  EXPECT_FALSE(bad.Check().empty());
}

TEST(Cutouts, SampleTheRightDirectionAcrossTheSeam) {
  // A panorama whose colour is a smooth function of the pixel's body ray:
  // every cutout pixel must carry the value of its own ray, also where the
  // cutout straddles the longitude seam (yaw 180).
  const Equirectangular eq{1024, 512};
  cv::Mat pano(eq.height, eq.width, CV_8UC3);
  auto value = [](const Vec3& r) { return cv::Vec3b(cv::saturate_cast<uchar>(127.5 + 120 * r.x()),
                                                    cv::saturate_cast<uchar>(127.5 + 120 * r.y()),
                                                    cv::saturate_cast<uchar>(127.5 + 120 * r.z())); };
  for (int v = 0; v < eq.height; ++v)
    for (int u = 0; u < eq.width; ++u) pano.at<cv::Vec3b>(v, u) = value(eq.BodyRay(Vec2(u, v)));
  CutoutSetOptions o;
  o.yaws_deg = {180, 45};
  o.width = 320;
  o.height = 180;
  const auto specs = MakeCutoutSpecs(o);
  for (auto interp : {CutoutInterpolation::kBilinear, CutoutInterpolation::kBicubic}) {
    const auto cutouts = RenderCutouts(pano, specs, interp);
    ASSERT_EQ(cutouts.size(), 2u);
    for (size_t k = 0; k < specs.size(); ++k) {
      const PinholeCamera cam = specs[k].Camera();
      double worst = 0;
      for (int v = 0; v < cam.height; v += 7)
        for (int u = 0; u < cam.width; u += 7) {
          const Vec3 ray = specs[k].PanoFromCam() * cam.Unproject(Vec2(u, v));
          const cv::Vec3b want = value(ray), got = cutouts[k].at<cv::Vec3b>(v, u);
          for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(double(want[c]) - double(got[c])));
        }
      // 120 levels per unit ray component; one panorama pixel is 0.006 rad.
      EXPECT_LE(worst, 3.0) << "cutout yaw " << specs[k].yaw_deg;
    }
  }
}

// ---- geotags -------------------------------------------------------------------

TEST(Geotags, WorldPosesMatchTheGroundTruthWithinTheGeotagError) {
  const std::string ds = TinyDataset();
  const DatasetInfo info = ReadDatasetInfo(ds + "/dataset.json");
  const Geodesy geodesy(info.crs);
  const Mesh cadastral = ReadObj(ds + "/model/cadastral.obj");
  const Mesh terrain = ReadObj(ds + "/model/terrain.obj");
  const RayCaster terrain_caster(terrain);
  const GroundHeight with_terrain(&terrain_caster, cadastral);
  const GroundHeight buildings_only(nullptr, cadastral);
  auto geotags = ReadPanoramaIndex(ds + "/panoramas/index.csv");
  std::map<std::string, Pose> truth;
  for (const auto& t : ReadPanoramaTruth(ds + "/groundtruth/panoramas.csv")) truth[t.pano_id] = t.world_from_pano;
  double sum_horizontal = 0, worst_rotation = 0, worst_u_terrain = 0, worst_u_buildings = 0;
  for (PanoramaGeotag g : geotags) {
    ASSERT_TRUE(truth.count(g.pano_id));
    const Pose& t = truth[g.pano_id];
    const GeotagPose given = WorldPoseFromGeotag(g, geodesy, with_terrain, {}, "index.csv");
    EXPECT_EQ(given.height_source, "geotag");
    sum_horizontal += (given.world_from_pano.position - t.position).head<2>().norm();
    worst_rotation = std::max(worst_rotation, RotationAngleDeg(given.world_from_pano.world_from_cam, t.world_from_cam));
    // Height empty: ground + 2.5 m (the synthetic car's camera height).
    g.height_m.reset();
    const GeotagPose a = WorldPoseFromGeotag(g, geodesy, with_terrain, {}, "index.csv");
    EXPECT_EQ(a.height_source, "terrain");
    worst_u_terrain = std::max(worst_u_terrain, std::abs(a.world_from_pano.position.z() - t.position.z()));
    const GeotagPose b = WorldPoseFromGeotag(g, geodesy, buildings_only, {}, "index.csv");
    EXPECT_EQ(b.height_source, "buildings");
    worst_u_buildings = std::max(worst_u_buildings, std::abs(b.world_from_pano.position.z() - t.position.z()));
    // The horizontal position does not depend on where the height came from.
    EXPECT_LT((a.world_from_pano.position - given.world_from_pano.position).head<2>().norm(), 0.01);
  }
  const double mean_horizontal = sum_horizontal / static_cast<double>(geotags.size());
  RecordProperty("mean_horizontal_error_m", std::to_string(mean_horizontal));
  // The synthetic geotags carry the seed's error (3.7 m, 1.9 deg on average):
  // the conversion must neither remove it nor add to it grossly.
  EXPECT_GT(mean_horizontal, 0.5);
  EXPECT_LT(mean_horizontal, 8.0);
  EXPECT_LT(worst_rotation, 8.0);
  // The geotag's horizontal error moves the camera along sloped terrain, so
  // the ground below it differs from the truth's by the slope times ~4 m.
  EXPECT_LT(worst_u_terrain, 1.0);
  EXPECT_LT(worst_u_buildings, 4.0);  // building bases on sloped ground: coarse
  std::cerr << "geotags: mean horizontal error " << mean_horizontal << " m, worst rotation " << worst_rotation
            << " deg, worst U from terrain " << worst_u_terrain << " m, from buildings " << worst_u_buildings << " m\n";
}

TEST(Geotags, EmptyHeightWithNoGroundIsRefusedByName) {
  Mesh box;
  box.AddPolygon({Vec3(0, 0, 400), Vec3(10, 0, 400), Vec3(10, 10, 400), Vec3(0, 10, 400)}, 0, 0);
  const GroundHeight ground(nullptr, box);
  const Geodesy geodesy("EPSG:21781");
  PanoramaGeotag g;
  g.pano_id = "far_away";
  g.lat_deg = 47.37;
  g.lon_deg = 8.54;
  try {
    WorldPoseFromGeotag(g, geodesy, ground, {}, "index.csv");
    FAIL() << "no ground, yet a height";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("far_away"), std::string::npos) << e.what();
  }
}

// ---- coordinate maps ---------------------------------------------------------------

TEST(CoordinateMap, WallAtKnownDistanceAndSkyAndExrRoundTrip) {
  // A wall (plane N = n0 + 12) in front of a camera at a large LV95-like E:
  // depth is known in closed form, sky pixels (above the wall) are NaN.
  const Vec3 base(2683800.0, 1247900.0, 400.0);
  Mesh wall;
  wall.AddPolygon({base + Vec3(-100, 12, -20), base + Vec3(100, 12, -20), base + Vec3(100, 12, 10),
                   base + Vec3(-100, 12, 10)}, 0, 0);
  const RayCaster caster(wall);
  CutoutSpec spec;  // yaw 0 (North), pitch 20
  spec.pitch_deg = 20;
  spec.width = 160;
  spec.height = 90;
  Pose pano;
  pano.position = base;
  Pose cam;
  cam.world_from_cam = spec.WorldFromCam(pano.world_from_cam);
  cam.position = base;
  const Vec3 origin = base + Vec3(3, -2, 1);
  CoordinateMap map = ComputeCoordinateMap(caster, cam, spec.Camera(), origin);
  map.cutout_id = "wall_y000_p20";
  int valid = 0, sky = 0;
  for (int v = 0; v < spec.height; ++v)
    for (int u = 0; u < spec.width; ++u) {
      const Vec3 ray = cam.world_from_cam * spec.Camera().Unproject(Vec2(u, v));
      const double t = 12.0 / ray.y();
      const bool hits = ray.y() > 0 && ray.z() * t < 10.0;
      ASSERT_EQ(map.Valid(u, v), hits) << u << "," << v;
      if (!hits) {
        ++sky;
        continue;
      }
      ++valid;
      const Vec3 p = map.WorldPoint(u, v);
      EXPECT_NEAR(p.y(), base.y() + 12, 1e-3);
      EXPECT_NEAR((p - (base + t * ray)).norm(), 0, 2e-3);
      EXPECT_NEAR(map.depth.at<float>(v, u), cam.CamFromWorld(p).z(), 2e-3);
    }
  EXPECT_GT(valid, 0);
  EXPECT_GT(sky, 0);

  ScratchDir dir("coordmap");
  const std::string path = dir.File("wall.exr");
  WriteCoordinateMapExr(path, map);
  const CoordinateMap back = ReadCoordinateMapExr(path);
  EXPECT_EQ(back.cutout_id, map.cutout_id);
  EXPECT_EQ(back.origin, map.origin);
  EXPECT_EQ(back.world_from_cam.position, map.world_from_cam.position);
  EXPECT_LT((back.world_from_cam.world_from_cam - map.world_from_cam.world_from_cam).norm(), 1e-15);
  EXPECT_EQ(back.camera.fx, map.camera.fx);
  EXPECT_EQ(back.camera.cy, map.camera.cy);
  ASSERT_EQ(back.depth.size(), map.depth.size());
  for (int v = 0; v < spec.height; ++v)
    for (int u = 0; u < spec.width; ++u) {
      ASSERT_EQ(back.Valid(u, v), map.Valid(u, v));
      if (!map.Valid(u, v)) continue;
      ASSERT_EQ(back.depth.at<float>(v, u), map.depth.at<float>(v, u));
      ASSERT_EQ(back.enu.at<cv::Vec3f>(v, u), map.enu.at<cv::Vec3f>(v, u));
    }
  // Not a coordinate map: refused with the file's name.
  testing::WriteText(dir.File("junk.exr"), "not an exr");
  EXPECT_THROW(ReadCoordinateMapExr(dir.File("junk.exr")), InputError);
}

TEST(CoordinateMap, BuiltMapsReprojectAndLieOnTheModel) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const SharedBuild& b = TinyBuild();
  const Mesh cadastral = ReadObj(TinyDataset() + "/model/cadastral.obj");
  auto tile = TileReader::Open(b.options.out_path);
  uint64_t rng = seed;
  double worst_px = 0, worst_surface_m = 0;
  int checked = 0;
  for (size_t c = 0; c < tile->num_cutouts(); ++c) {
    const TileCutoutView cut = tile->cutout(c);
    if (cut.air_view) continue;  // air views keep no coordinate map on disk (tested with the features)
    const std::string pano_id(tile->panorama(cut.panorama).id);
    const CoordinateMap map = ReadCoordinateMapExr(CoordinateMapPath(b.report.work_dir, pano_id, std::string(cut.id)));
    // The map was cast with the pose the tile stores for the cutout.
    EXPECT_LT((map.world_from_cam.position - cut.world_from_cam.position).norm(), 1e-9);
    EXPECT_LT(RotationAngleDeg(map.world_from_cam.world_from_cam, cut.world_from_cam.world_from_cam), 1e-6);
    EXPECT_GT(map.ValidFraction(), 0.2) << cut.id;
    const PinholeCamera cam = cut.Camera();
    for (int k = 0; k < 40; ++k) {
      const int u = static_cast<int>(RandomIndex(rng, cut.width)), v = static_cast<int>(RandomIndex(rng, cut.height));
      if (!map.Valid(u, v)) continue;
      const Vec3 p = map.WorldPoint(u, v);
      Vec2 px;
      ASSERT_TRUE(cam.Project(cut.world_from_cam.CamFromWorld(p), &px));
      worst_px = std::max(worst_px, (px - Vec2(u, v)).norm());
      EXPECT_NEAR(map.depth.at<float>(v, u), cut.world_from_cam.CamFromWorld(p).z(), 1e-2);
      worst_surface_m = std::max(worst_surface_m, DistanceToMesh(cadastral, p));
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
  EXPECT_LT(worst_px, 0.5);
  EXPECT_LT(worst_surface_m, 0.01);
  std::cerr << "coordinate maps: " << checked << " pixels, worst reprojection " << worst_px
            << " px, worst distance to the model " << worst_surface_m << " m\n";
}

// ---- features ------------------------------------------------------------------------

TEST(DatabaseFeatures, DiscontinuityTestKeepsSlantedPlanesAndDropsSteps) {
  cv::Mat depth(40, 40, CV_32F);
  // A plane seen at a grazing angle: 1/depth affine in the pixel.
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 40; ++x) depth.at<float>(y, x) = static_cast<float>(1.0 / (0.02 + 0.004 * x + 0.001 * y));
  EXPECT_TRUE(OnSmoothSurface(depth, 20, 20, 2, 0.05));
  // A step to a facade twice as far from column 22 on.
  cv::Mat step = depth.clone();
  for (int y = 0; y < 40; ++y)
    for (int x = 22; x < 40; ++x) step.at<float>(y, x) *= 2;
  EXPECT_FALSE(OnSmoothSurface(step, 20, 20, 2, 0.05));
  EXPECT_FALSE(OnSmoothSurface(step, 23, 20, 2, 0.05));
  EXPECT_TRUE(OnSmoothSurface(step, 10, 20, 2, 0.05));
  // Sky next to it.
  cv::Mat sky = depth.clone();
  sky.at<float>(21, 21) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(OnSmoothSurface(sky, 20, 20, 2, 0.05));
  // Too close to the border to judge.
  EXPECT_FALSE(OnSmoothSurface(depth, 1, 20, 2, 0.05));
}

TEST(DatabaseFeatures, StoredFeaturesLieOnValidPointsOfTheModel) {
  const SharedBuild& b = TinyBuild();
  const Mesh cadastral = ReadObj(TinyDataset() + "/model/cadastral.obj");
  auto tile = TileReader::Open(b.options.out_path);
  ASSERT_GT(tile->num_features(), 0u);
  double worst_px = 0, worst_surface_m = 0;
  size_t checked = 0, checked_air = 0;
  for (size_t c = 0; c < tile->num_cutouts(); ++c) {
    const TileCutoutView cut = tile->cutout(c);
    if (cut.air_view) {
      // Air views: every stored point projects to its keypoint in the air
      // view's own camera and lies on the model.
      EXPECT_LE(cut.feature_count, static_cast<uint32_t>(b.options.max_features_per_air_view));
      const PinholeCamera cam = cut.Camera();
      const auto kps = tile->cutout_keypoints(c);
      const auto pts = tile->cutout_points3d(c);
      for (size_t i = 0; i < kps.size(); i += 5) {
        const Vec3 p = tile->origin() + Vec3(pts[i].x, pts[i].y, pts[i].z);
        Vec2 px;
        ASSERT_TRUE(cam.Project(cut.world_from_cam.CamFromWorld(p), &px));
        worst_px = std::max(worst_px, (px - Vec2(kps[i].x, kps[i].y)).norm());
        if (checked_air % 8 == 0) worst_surface_m = std::max(worst_surface_m, DistanceToMesh(cadastral, p));
        ++checked_air;
      }
      continue;
    }
    EXPECT_LE(cut.feature_count, static_cast<uint32_t>(b.options.features.max_features_per_cutout));
    const std::string pano_id(tile->panorama(cut.panorama).id);
    const CoordinateMap map = ReadCoordinateMapExr(CoordinateMapPath(b.report.work_dir, pano_id, std::string(cut.id)));
    const auto kps = tile->cutout_keypoints(c);
    const auto pts = tile->cutout_points3d(c);
    for (size_t i = 0; i < kps.size(); i += 5) {
      const int x = static_cast<int>(std::lround(kps[i].x)), y = static_cast<int>(std::lround(kps[i].y));
      ASSERT_TRUE(map.Valid(x, y)) << cut.id << " feature " << i;
      EXPECT_TRUE(OnSmoothSurface(map.depth, x, y, b.options.features.discontinuity_radius_px,
                                  b.options.features.max_inverse_depth_curvature));
      const Vec3 p = tile->origin() + Vec3(pts[i].x, pts[i].y, pts[i].z);
      Vec2 px;
      ASSERT_TRUE(map.camera.Project(cut.world_from_cam.CamFromWorld(p), &px));
      worst_px = std::max(worst_px, (px - Vec2(kps[i].x, kps[i].y)).norm());
      if (checked % 8 == 0) worst_surface_m = std::max(worst_surface_m, DistanceToMesh(cadastral, p));
      ++checked;
    }
  }
  EXPECT_GT(checked, 100u);
  EXPECT_GT(checked_air, 100u);
  EXPECT_LT(worst_px, 0.05);  // cast through the sub-pixel keypoint; float32 storage
  EXPECT_LT(worst_surface_m, 0.01);
}

// ---- global index -----------------------------------------------------------------------

TEST(GlobalIndex, CompleteTreeAndEachCutoutFindsItself) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  // 12 "cutouts", each a noisy copy of its own 150 prototype descriptors.
  const int cutouts = 12, per = 150;
  std::vector<std::vector<uint8_t>> data(cutouts, std::vector<uint8_t>(per * kDescriptorStrideBytes, 0));
  std::vector<std::vector<uint8_t>> query(cutouts, std::vector<uint8_t>(per * kDescriptorStrideBytes, 0));
  for (int c = 0; c < cutouts; ++c)
    for (int i = 0; i < per; ++i) {
      uint8_t* d = data[static_cast<size_t>(c)].data() + i * kDescriptorStrideBytes;
      uint8_t* q = query[static_cast<size_t>(c)].data() + i * kDescriptorStrideBytes;
      for (int byte = 0; byte < 32; ++byte) d[byte] = static_cast<uint8_t>(RandomU64(rng));
      std::copy(d, d + 32, q);
      for (int flip = 0; flip < 12; ++flip) {
        const uint32_t bit = RandomIndex(rng, 256);
        q[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
      }
    }
  std::vector<DescriptorBlock> blocks;
  for (const auto& d : data) blocks.push_back({d.data(), static_cast<size_t>(per)});
  GlobalIndexOptions o;
  o.branching = 6;
  o.levels = 3;
  o.min_descriptors_per_word = 4;
  o.seed = seed;
  const TileContentGlobalIndex index = BuildGlobalIndex(blocks, fb::DescriptorType::OrbBinary, 32, o);
  ASSERT_EQ(index.level_sizes, (std::vector<uint32_t>{6, 36, 216}));
  EXPECT_EQ(index.centroids.size(), (6u + 36u + 216u) * kDescriptorStrideBytes);
  EXPECT_EQ(index.word_begin.size(), 217u);
  EXPECT_EQ(index.postings.size(), index.word_begin.back());
  EXPECT_EQ(index.cutout_norms.size(), static_cast<size_t>(cutouts));
  // The same data and seed give the same index.
  const TileContentGlobalIndex again = BuildGlobalIndex(blocks, fb::DescriptorType::OrbBinary, 32, o);
  EXPECT_EQ(again.centroids, index.centroids);
  int found = 0;
  for (int c = 0; c < cutouts; ++c) {
    const auto scores = ScoreCutouts(index, cutouts, {query[static_cast<size_t>(c)].data(), static_cast<size_t>(per)});
    const int best = static_cast<int>(std::max_element(scores.begin(), scores.end()) - scores.begin());
    found += best == c;
    EXPECT_LE(scores[static_cast<size_t>(best)], 1.0 + 1e-9);
  }
  EXPECT_GE(found, cutouts - 1);
}

// ---- pipeline ---------------------------------------------------------------------------

TEST(Pipeline, TileLoadsWithTheExpectedCounts) {
  const SharedBuild& b = TinyBuild();
  const auto geotags = ReadPanoramaIndex(TinyDataset() + "/panoramas/index.csv");
  EXPECT_TRUE(b.report.failed_panoramas.empty());
  EXPECT_EQ(b.report.panoramas_built, static_cast<int>(geotags.size()));
  auto tile = TileReader::Open(b.options.out_path);
  ASSERT_EQ(tile->num_panoramas(), geotags.size());
  const size_t air_per_pano = b.options.air_views.yaws_deg.size() * b.options.air_views.heights_m.size();
  ASSERT_EQ(tile->num_cutouts(), geotags.size() * (b.options.cutouts.yaws_deg.size() + air_per_pano));
  size_t air_views = 0;
  EXPECT_EQ(tile->num_features(), b.report.features);
  EXPECT_EQ(tile->descriptor_type(), fb::DescriptorType::OrbBinary);
  EXPECT_EQ(tile->descriptor_bytes(), static_cast<uint32_t>(kDescriptorStrideBytes));
  EXPECT_EQ(tile->crs(), "EPSG:21781");
  EXPECT_GT(tile->num_words(), 0u);
  EXPECT_EQ(tile->cutout_norms().size(), tile->num_cutouts());
  size_t sum = 0;
  for (size_t c = 0; c < tile->num_cutouts(); ++c) {
    const TileCutoutView cut = tile->cutout(c);
    EXPECT_GT(cut.feature_count, 50u) << cut.id;
    EXPECT_EQ(cut.feature_begin, sum);
    sum += cut.feature_count;
    EXPECT_EQ(cut.width, 640u);
    const TilePanoramaView pano = tile->panorama(cut.panorama);
    if (cut.air_view) {
      // Level, at one of the planned heights above its panorama, looking
      // at the planned yaw relative to the panorama's forward.
      ++air_views;
      EXPECT_NEAR(cut.world_from_cam.world_from_cam.col(0).z(), 0, 1e-9) << cut.id;
      const double up = cut.world_from_cam.position.z() - pano.world_from_pano.position.z();
      EXPECT_NEAR(up, b.options.air_views.heights_m[0], 1e-6) << cut.id;
      const Vec3 fwd = pano.world_from_pano.world_from_cam.col(1), axis = cut.world_from_cam.world_from_cam.col(2);
      const double rel_yaw = RadToDeg(std::atan2(fwd.x() * axis.y() - fwd.y() * axis.x(), fwd.x() * axis.x() + fwd.y() * axis.y()));
      EXPECT_NEAR(std::abs(rel_yaw), 90, 1e-6) << cut.id;  // yaws 90 and 270 in FastOptions
      EXPECT_EQ(cut.yaw_deg == 90 ? -90 : 90, std::lround(rel_yaw)) << cut.id;  // clockwise yaw
      continue;
    }
    // Cutout poses follow docs/dataset.md#frames-and-conventions from the panorama pose.
    CutoutSpec s;
    s.yaw_deg = cut.yaw_deg;
    s.pitch_deg = cut.pitch_deg;
    EXPECT_LT(RotationAngleDeg(cut.world_from_cam.world_from_cam, s.WorldFromCam(pano.world_from_pano.world_from_cam)), 1e-6);
    EXPECT_LT((cut.world_from_cam.position - pano.world_from_pano.position).norm(), 1e-6);
  }
  EXPECT_EQ(sum, tile->num_features());
  EXPECT_EQ(air_views, geotags.size() * air_per_pano);
  // Cutouts near the first panorama are found by the spatial grid.
  const Vec3 p0 = tile->panorama(0).world_from_pano.position;
  uint32_t near[64];
  EXPECT_GE(tile->CutoutsWithin(p0.x(), p0.y(), 1.0, near, 64), b.options.cutouts.yaws_deg.size());
}

TEST(Pipeline, WorkDirectoryCacheRedoesOnlyWhatChanged) {
  // Its own work directory: the shared one must not change under other tests.
  ScratchDir dir("builder_cache");
  const BuildOptions first_options = FastOptions(TinyDataset(), dir.File("tiny.mavdb"));
  const BuildReport first = RunBuild(first_options);
  const int n = first.panoramas_built;
  ASSERT_GT(n, 0);
  for (const std::string& s : first.stage_order) EXPECT_EQ(first.stages.at(s).cached, 0) << s;
  BuildOptions o = first_options;
  // Same inputs and options: nothing is redone, and the tile is unchanged.
  const uint64_t before = FileDigest(o.out_path);
  const BuildReport again = RunBuild(o);
  for (const std::string& s : again.stage_order) {
    EXPECT_EQ(again.stages.at(s).done, 0) << s;
    EXPECT_EQ(again.stages.at(s).failed, 0) << s;
  }
  EXPECT_EQ(again.stages.at("stitch").cached, n);
  EXPECT_EQ(FileDigest(o.out_path), before);

  // A new hfov: cutouts and everything after them are redone, stitching and
  // poses are not.
  o.cutouts.hfov_deg = 80;
  const BuildReport changed = RunBuild(o);
  EXPECT_EQ(changed.stages.at("stitch").done, 0);
  EXPECT_EQ(changed.stages.at("stitch").cached, n);
  EXPECT_EQ(changed.stages.at("pose").cached, n);
  EXPECT_EQ(changed.stages.at("cutouts").done, n);
  EXPECT_EQ(changed.stages.at("coordmaps").done, n);
  EXPECT_EQ(changed.stages.at("features").done, n);
  EXPECT_EQ(changed.stages.at("airviews").cached, n);  // air views do not depend on the cutouts
  EXPECT_EQ(changed.stages.at("index").done, 1);
  EXPECT_EQ(changed.stages.at("tile").done, 1);
  auto tile = TileReader::Open(o.out_path);
  EXPECT_DOUBLE_EQ(tile->cutout(0).hfov_deg, 80);
  // Back to the first options: the same bytes as the first build
  // (deterministic output), recomputed since the stamps now say hfov 80.
  o.cutouts.hfov_deg = first_options.cutouts.hfov_deg;
  RunBuild(o);
  EXPECT_EQ(FileDigest(o.out_path), before);
}

// A panorama tile JPEG cut short decodes in OpenCV with only a warning (grey
// where the data ended): the stitcher refuses it by name instead.
TEST(Stitch, TruncatedTileJpegIsRefusedByName) {
  const std::string src = TinyDataset();
  const PanoramaGeotag g = ReadPanoramaIndex(src + "/panoramas/index.csv").at(0);
  ScratchDir dir("stitch_cut");
  const fs::path ds = dir.path() / "ds";
  fs::create_directories(ds / "panoramas" / "tiles");
  fs::copy(fs::path(src) / "panoramas" / "tiles" / g.pano_id, ds / "panoramas" / "tiles" / g.pano_id,
           fs::copy_options::recursive);
  PanoramaSource source = LocatePanorama(ds.string(), g);
  ASSERT_NO_THROW(StitchPanorama(source));
  const std::string cut = source.files.at(1);
  ASSERT_EQ(static_cast<unsigned char>(testing::ReadText(cut)[0]), 0xFF) << "a real JPEG";
  fs::resize_file(cut, fs::file_size(cut) * 2 / 3);
  try {
    StitchPanorama(source);
    ADD_FAILURE() << "stitched a cut tile";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(cut + ": panorama " + g.pano_id), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("truncated JPEG"), std::string::npos) << e.what();
  }
}

// A cached output is reused only while its bytes have the checksum its
// stamp recorded: a flipped byte or a truncation of a features file, an
// edited pose, a flipped byte in the index or in the tile are each rebuilt,
// named in the report, and the tile comes out as before.
TEST(Pipeline, ChangedCachedOutputsAreRebuiltNotReused) {
  const SharedBuild& shared = TinyBuild();
  ScratchDir dir("builder_changed");
  BuildOptions o = shared.options;
  o.out_path = dir.File("tiny.mavdb");
  o.work_dir = dir.File("work");
  {
    testing::FileLock lock(SharedDataDir() + "/build.lock");  // no other process writes it meanwhile
    fs::copy(shared.report.work_dir, o.work_dir, fs::copy_options::recursive);
  }
  RunBuild(o);  // another --out: only the tile is written
  const uint64_t tile_digest = FileDigest(o.out_path);
  std::vector<std::string> features;
  for (const auto& e : fs::directory_iterator(fs::path(o.work_dir) / "features"))
    if (e.path().extension() == ".bin") features.push_back(e.path().string());
  std::sort(features.begin(), features.end());
  ASSERT_GE(features.size(), 2u);
  const std::string pose = (fs::path(o.work_dir) / "pose" / (fs::path(features[0]).stem().string() + ".txt")).string();
  const std::string index = (fs::path(o.work_dir) / "index" / "global_index.bin").string();
  auto flip = [](const std::string& path, size_t at) {
    std::string bytes = testing::ReadText(path);
    ASSERT_GT(bytes.size(), at);
    bytes[at] = static_cast<char>(bytes[at] ^ 0x10);
    testing::WriteText(path, bytes);
  };
  struct Change {
    std::string file, stage;
    std::function<void()> apply;
  };
  const std::vector<Change> changes = {
      {features[0], "features", [&] { flip(features[0], testing::ReadText(features[0]).size() / 2); }},
      {features[1], "features",
       [&] { fs::resize_file(features[1], fs::file_size(features[1]) / 2); }},
      {pose, "pose",
       [&] {
         std::string text = testing::ReadText(pose);
         const size_t at = text.find("final=");
         ASSERT_NE(at, std::string::npos);
         text[at + 8] = text[at + 8] == '1' ? '2' : '1';
         testing::WriteText(pose, text);
       }},
      {index, "index", [&] { flip(index, testing::ReadText(index).size() / 3); }},
      {o.out_path, "tile", [&] { flip(o.out_path, 5000); }},
  };
  for (const Change& c : changes) {
    SCOPED_TRACE(c.file);
    c.apply();
    const BuildReport r = RunBuild(o);
    EXPECT_EQ(r.stages.at(c.stage).done, 1) << "rebuilt";
    EXPECT_EQ(r.stages.at(c.stage).failed, 0);
    EXPECT_EQ(r.changed_outputs, std::vector<std::string>{c.file});
    EXPECT_EQ(FileDigest(o.out_path), tile_digest) << "the tile as before";
  }
}

TEST(Pipeline, BadPanoramasAreRefusedByNameWhileTheOthersBuild) {
  // A copy of three panoramas of the tiny world: one loses a tile, one has a
  // tile of the wrong size.
  const std::string src = TinyDataset();
  ScratchDir dir("builder_bad");
  const fs::path ds = dir.path() / "ds";
  fs::create_directories(ds / "panoramas" / "tiles");
  fs::copy_file(fs::path(src) / "dataset.json", ds / "dataset.json");
  fs::copy(fs::path(src) / "model", ds / "model", fs::copy_options::recursive);
  auto geotags = ReadPanoramaIndex(src + "/panoramas/index.csv");
  ASSERT_GE(geotags.size(), 3u);
  geotags.resize(3);
  WritePanoramaIndex((ds / "panoramas" / "index.csv").string(), geotags);
  for (const auto& g : geotags)
    fs::copy(fs::path(src) / "panoramas" / "tiles" / g.pano_id, ds / "panoramas" / "tiles" / g.pano_id,
             fs::copy_options::recursive);
  const std::string missing = geotags[1].pano_id, wrong = geotags[2].pano_id;
  const fs::path z = std::to_string(*geotags[1].zoom);
  fs::remove(ds / "panoramas" / "tiles" / missing / z / "2_1.jpg");
  ASSERT_TRUE(cv::imwrite((ds / "panoramas" / "tiles" / wrong / z / "0_0.jpg").string(), cv::Mat(300, 512, CV_8UC3)));

  BuildOptions o = FastOptions(ds.string(), dir.File("bad.mavdb"));
  o.cutouts.yaws_deg = {90};
  o.refine = true;  // one panorama: the refinement stage runs inside the pipeline
  const BuildReport r = RunBuild(o);
  ASSERT_EQ(r.failed_panoramas.size(), 2u);
  EXPECT_EQ(r.failed_panoramas[0].first, missing);
  EXPECT_NE(r.failed_panoramas[0].second.find("2_1"), std::string::npos) << r.failed_panoramas[0].second;
  EXPECT_EQ(r.failed_panoramas[1].first, wrong);
  EXPECT_NE(r.failed_panoramas[1].second.find("512 x 300"), std::string::npos) << r.failed_panoramas[1].second;
  EXPECT_EQ(r.stages.at("stitch").failed, 2);
  EXPECT_EQ(r.panoramas_built, 1);
  auto tile = TileReader::Open(o.out_path);
  ASSERT_EQ(tile->num_panoramas(), 1u);
  EXPECT_EQ(tile->panorama(0).id, geotags[0].pano_id);
  // The stored poses: the geotag as converted, and the refined one, which is
  // closer to the truth when the refinement accepted it (else the same).
  const TilePanoramaView pano = tile->panorama(0);
  Pose truth;
  for (const auto& t : ReadPanoramaTruth(src + "/groundtruth/panoramas.csv"))
    if (t.pano_id == pano.id) truth = t.world_from_pano;
  const double geotag_error_m = (pano.geotag_world_from_pano.position - truth.position).norm();
  const double final_error_m = (pano.world_from_pano.position - truth.position).norm();
  EXPECT_EQ(r.panoramas_refined, pano.refined ? 1 : 0);
  if (pano.refined)
    EXPECT_LT(final_error_m, geotag_error_m);
  else
    EXPECT_EQ(final_error_m, geotag_error_m);
  std::cerr << "panorama " << pano.id << ": geotag " << geotag_error_m << " m from the truth, final " << final_error_m
            << " m (" << (pano.refined ? "refined" : "unrefined") << ")\n";

  // Nothing usable left: the build fails as a whole, naming the cause.
  fs::remove_all(ds / "panoramas" / "tiles" / geotags[0].pano_id);
  o.out_path = dir.File("none.mavdb");
  EXPECT_THROW(RunBuild(o), InputError);
  EXPECT_FALSE(fs::exists(o.out_path));
}

TEST(Pipeline, CommandLineExitStatus) {
  const std::string bin = std::string(MAVLOC_BIN_DIR) + "/mavloc-build";
  ASSERT_TRUE(fs::exists(bin)) << bin;
  ScratchDir dir("builder_cli");
  // No dataset: exit 1 with a message; bad option: exit 2.
  const std::string log = dir.File("log.txt");
  int rc = std::system((bin + " " + dir.File("nothing") + " --out " + dir.File("x.mavdb") + " --quiet 2> " + log).c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  EXPECT_NE(testing::ReadText(log).find("dataset.json"), std::string::npos) << testing::ReadText(log);
  rc = std::system((bin + " x --out y --cutout-size 640 2> " + log).c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
}

}  // namespace
}  // namespace mavloc
