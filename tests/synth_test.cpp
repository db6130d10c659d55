// Tests of the synthetic world generator (mavloc-synth) and of the mesh and
// ray caster it shares with the builder. The tiny preset is generated once by
// the real program; the checks are that the dataset is right, not only
// present: tables parse with the common readers, tile grids match the zoom,
// the cadastral model seen from the TRUE poses lands on the rendered building
// outlines to about a pixel (panoramas and distorted flight frames), every
// frame looks at buildings, the sensor models have their stated statistics,
// and the same seed gives the same bytes.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <sstream>
#include <thread>

#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "tools/synth/generator.h"
#include "tools/synth/rng.h"
#include "tools/synth/sensors.h"
#include "tools/synth/shading.h"

namespace fs = std::filesystem;
using namespace mavloc;

namespace {

uint64_t TestSeed() {
  const char* s = std::getenv("MAVLOC_TEST_SEED");
  return s ? std::strtoull(s, nullptr, 10) : 20261213ull;
}

fs::path UniqueTempDir(const std::string& tag) {
  std::random_device rd;
  const fs::path p = fs::temp_directory_path() / ("mavloc_synth_" + tag + "_" + std::to_string(rd()));
  fs::create_directories(p);
  return p;
}

// The tiny dataset, generated once for the whole suite by the program itself.
class TinyDataset : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    seed_ = TestSeed();
    // MAVLOC_SYNTH_TINY_DIR: reuse an existing tiny dataset (made with the
    // same seed) instead of generating one, for quick iterations.
    if (const char* reuse = std::getenv("MAVLOC_SYNTH_TINY_DIR")) {
      dir_ = reuse;
      status_ = fs::exists(dir_ / "dataset.json") ? 0 : 1;
      return;
    }
    // ctest runs every test in its own process, so the dataset is cached in
    // the temp directory under a name made of the seed and the program's
    // size and time stamp (a rebuilt generator makes a new one). It is made
    // in a private directory and renamed into place, so concurrent tests
    // never see half a dataset.
    const fs::path bin = fs::path(MAVLOC_BIN_DIR) / "mavloc-synth";
    std::error_code ec;
    const auto stamp = fs::last_write_time(bin, ec).time_since_epoch().count();
    const std::string key = "mavloc_synth_tiny_" + std::to_string(seed_) + "_" +
                            std::to_string(fs::file_size(bin, ec)) + "_" + std::to_string(stamp);
    dir_ = fs::temp_directory_path() / key;
    // One process generates (it holds the lock directory), the others wait.
    const fs::path lock = fs::temp_directory_path() / (key + ".lock");
    for (int waited_s = 0;; ++waited_s) {
      if (fs::exists(dir_ / "dataset.json")) {
        status_ = 0;
        return;
      }
      if (fs::create_directory(lock, ec) || waited_s > 300) break;  // ours, or a stale lock
      std::this_thread::sleep_for(std::chrono::seconds(1));
    }
    const fs::path work = UniqueTempDir("tiny_work");
    const std::string cmd = bin.string() + " --preset tiny --seed " + std::to_string(seed_) + " --out " +
                            work.string() + " --quiet";
    status_ = std::system(cmd.c_str());
    if (status_ == 0) fs::rename(work, dir_, ec);
    if (status_ != 0 || ec) fs::remove_all(work, ec);
    fs::remove(lock, ec);
    if (status_ != 0) return;
    // Older caches of this seed (previous builds) are removed.
    for (const auto& e : fs::directory_iterator(fs::temp_directory_path(), ec)) {
      const std::string name = e.path().filename().string();
      if (name.rfind("mavloc_synth_tiny_" + std::to_string(seed_) + "_", 0) == 0 && e.path() != dir_)
        fs::remove_all(e.path(), ec);
    }
  }
  void SetUp() override {
    ASSERT_EQ(status_, 0) << "mavloc-synth failed (seed " << seed_ << ")";
  }
  static cv::Mat StitchedGray(const std::string& pano_id, int zoom) {
    const int w = 416 << zoom, h = w / 2;
    cv::Mat all((h + 511) / 512 * 512, (w + 511) / 512 * 512, CV_8UC3);
    for (int r = 0; r * 512 < h; ++r)
      for (int c = 0; c * 512 < w; ++c) {
        const fs::path t = dir_ / "panoramas" / "tiles" / pano_id / std::to_string(zoom) /
                           (std::to_string(c) + "_" + std::to_string(r) + ".jpg");
        cv::Mat tile = cv::imread(t.string());
        EXPECT_FALSE(tile.empty()) << t;
        if (!tile.empty()) tile.copyTo(all(cv::Rect(c * 512, r * 512, 512, 512)));
      }
    cv::Mat gray;
    cv::cvtColor(all(cv::Rect(0, 0, w, h)), gray, cv::COLOR_BGR2GRAY);
    return gray;
  }
  static inline uint64_t seed_ = 0;
  static inline fs::path dir_;
  static inline int status_ = -1;
};

// Top silhouette of the model per column: for each sampled column, the first
// row (from the top) whose pixel-centre ray hits the model, and the first row
// of the image (within +-window of it) that departs from the sky above.
// Returns |image - model| row differences of columns with a clear sky/roof edge.
template <typename RayOf>
std::vector<double> SilhouetteErrors(const cv::Mat& gray, const RayCaster& model, const Vec3& origin, RayOf ray_of,
                                     int column_step, double max_range_m) {
  std::vector<double> err;
  const int window = 5;
  for (int u = 0; u < gray.cols; u += column_step) {
    int v_model = -1;
    for (int v = 0; v < gray.rows * 3 / 4; ++v) {
      const RayHit h = model.Cast(origin, ray_of(u, v), 0.0, max_range_m);
      if (h.hit) {
        v_model = v;
        break;
      }
    }
    if (v_model < window + 2 || v_model + window + 1 >= gray.rows) continue;
    // The pixel above the edge must be sky over a few rows (no model there).
    bool sky = true;
    for (int dv = 1; dv <= window + 1 && sky; ++dv)
      sky = !model.Cast(origin, ray_of(u, v_model - dv), 0.0, 1e4).hit;
    if (!sky) continue;
    // Sky reference just above the window; the image edge is the first row
    // that departs from it (the building's first, partly covered pixel).
    double sky_ref = 0;
    for (int dv = window + 1; dv <= window + 3; ++dv) sky_ref += gray.at<uint8_t>(std::max(0, v_model - dv), u);
    sky_ref /= 3;
    int best_v = -1;
    for (int v = v_model - window; v <= v_model + window; ++v)
      if (std::abs(gray.at<uint8_t>(v, u) - sky_ref) > 18) {
        best_v = v;
        break;
      }
    if (best_v < 0) continue;  // low contrast (pale roof against bright cloud): no clear edge to compare
    err.push_back(std::abs(best_v - v_model));
  }
  return err;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 1e9;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

std::map<std::string, std::string> ReadAllFiles(const fs::path& root) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    std::ifstream f(e.path(), std::ios::binary);
    std::stringstream ss;
    ss << f.rdbuf();
    files[fs::relative(e.path(), root).string()] = ss.str();
  }
  return files;
}

synth::Preset Reduced(const std::string& base) {
  synth::Preset p = synth::PresetByName(base);
  p.panoramas = 2;
  p.zoom = 1;
  p.frames_per_flight = 3;
  p.frame_spp = 1;
  return p;
}

}  // namespace

// ---- the tiny dataset ------------------------------------------------------

TEST_F(TinyDataset, EveryTableParsesWithTheCommonReaders) {
  const DatasetInfo info = ReadDatasetInfo((dir_ / "dataset.json").string());
  EXPECT_EQ(info.crs, "EPSG:21781");
  EXPECT_FALSE(std::regex_search(info.generator, std::regex("[0-9]{4}-[0-9]{2}-[0-9]{2}")))
      << "generator text must not hold a date: " << info.generator;
  const auto index = ReadPanoramaIndex((dir_ / "panoramas" / "index.csv").string());
  const auto truth = ReadPanoramaTruth((dir_ / "groundtruth" / "panoramas.csv").string());
  ASSERT_EQ(index.size(), 5u);
  ASSERT_EQ(truth.size(), index.size());
  for (size_t i = 0; i < index.size(); ++i) {
    EXPECT_EQ(index[i].pano_id, truth[i].pano_id);
    ASSERT_TRUE(index[i].zoom.has_value());
    EXPECT_EQ(*index[i].zoom, 3);
    // Panorama camera 2.5 m above the terrain, inside the stated ground range.
    EXPECT_GT(truth[i].world_from_pano.position.z(), 450.0);
    EXPECT_LT(truth[i].world_from_pano.position.z(), 485.0);
  }
  const auto cam = ReadCameraYaml((dir_ / "flights" / "flight_00" / "camera.yaml").string());
  EXPECT_EQ(cam.camera.width, 640);
  EXPECT_EQ(cam.camera.height, 360);
  EXPECT_DOUBLE_EQ(cam.camera.fx, 558.27);
  EXPECT_DOUBLE_EQ(cam.camera.dist[0], -0.514);
  const auto frames = ReadFrames((dir_ / "flights" / "flight_00" / "frames.csv").string());
  const auto ftruth = ReadFrameTruth((dir_ / "groundtruth" / "flights" / "flight_00.csv").string());
  ASSERT_EQ(frames.size(), 30u);
  ASSERT_EQ(ftruth.size(), frames.size());
  for (size_t k = 0; k < frames.size(); ++k) {
    EXPECT_EQ(frames[k].frame_id, ftruth[k].frame_id);
    const cv::Mat img = cv::imread((dir_ / "flights" / "flight_00" / "images" / frames[k].image).string());
    ASSERT_FALSE(img.empty()) << frames[k].image;
    EXPECT_EQ(img.cols, 640);
    EXPECT_EQ(img.rows, 360);
    // The quaternion and the body angles agree.
    const Mat3 from_angles = WorldFromCamFromBody(WorldFromBody(ftruth[k].body));
    EXPECT_LT(RotationAngleDeg(from_angles, ftruth[k].world_from_cam.world_from_cam), 0.01);
  }
  const Mesh model = ReadObj((dir_ / "model" / "cadastral.obj").string());
  const Mesh terrain = ReadObj((dir_ / "model" / "terrain.obj").string());
  EXPECT_GT(model.NumTriangles(), 200u);
  EXPECT_GT(terrain.NumTriangles(), 100u);
  Vec3 lo, hi;
  model.Bounds(&lo, &hi);
  EXPECT_GT(lo.x(), 683000);
  EXPECT_LT(hi.x(), 684600);
  EXPECT_GT(lo.y(), 247100);
  EXPECT_LT(hi.y(), 248700);
  terrain.Bounds(&lo, &hi);
  EXPECT_GE(lo.z(), 450);
  EXPECT_LE(hi.z(), 480);
}

TEST_F(TinyDataset, TileGridMatchesTheZoomLevel) {
  for (const auto& g : ReadPanoramaIndex((dir_ / "panoramas" / "index.csv").string())) {
    const fs::path d = dir_ / "panoramas" / "tiles" / g.pano_id / "3";
    int count = 0;
    for (const auto& e : fs::directory_iterator(d)) {
      (void)e;
      ++count;
    }
    EXPECT_EQ(count, 7 * 4) << g.pano_id;  // ceil(3328/512) x ceil(1664/512)
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 7; ++c) {
        const cv::Mat t = cv::imread((d / (std::to_string(c) + "_" + std::to_string(r) + ".jpg")).string());
        ASSERT_FALSE(t.empty());
        EXPECT_EQ(t.cols, 512);
        EXPECT_EQ(t.rows, 512);
      }
  }
}

TEST_F(TinyDataset, ModelOutlineLandsOnPanoramaEdges) {
  const RayCaster model(ReadObj((dir_ / "model" / "cadastral.obj").string()));
  const auto truth = ReadPanoramaTruth((dir_ / "groundtruth" / "panoramas.csv").string());
  std::vector<double> all;
  for (size_t i = 0; i < truth.size(); i += 2) {
    const cv::Mat gray = StitchedGray(truth[i].pano_id, 3);
    const Equirectangular eq{gray.cols, gray.rows};
    const Mat3 R = truth[i].world_from_pano.world_from_cam;
    auto ray = [&](int u, int v) { return Vec3(R * eq.BodyRay(Vec2(u, v))); };
    const auto err = SilhouetteErrors(gray, model, truth[i].world_from_pano.position, ray, 3, 150.0);
    all.insert(all.end(), err.begin(), err.end());
  }
  ASSERT_GT(all.size(), 200u) << "too few sky/roof edges to compare (seed " << seed_ << ")";
  std::printf("panorama outline error over %zu columns: median %.0f, 80%% %.0f, 95%% %.0f px\n", all.size(),
              Quantile(all, 0.5), Quantile(all, 0.8), Quantile(all, 0.95));
  EXPECT_LE(Quantile(all, 0.5), 1.0) << "seed " << seed_;
  EXPECT_LE(Quantile(all, 0.8), 1.0) << "seed " << seed_;
  EXPECT_LE(Quantile(all, 0.95), 2.0) << "seed " << seed_;
}

TEST_F(TinyDataset, ModelOutlineLandsOnDistortedFrameEdges) {
  const RayCaster model(ReadObj((dir_ / "model" / "cadastral.obj").string()));
  const auto cam = ReadCameraYaml((dir_ / "flights" / "flight_00" / "camera.yaml").string()).camera;
  const auto frames = ReadFrames((dir_ / "flights" / "flight_00" / "frames.csv").string());
  const auto truth = ReadFrameTruth((dir_ / "groundtruth" / "flights" / "flight_00.csv").string());
  std::vector<double> all;
  for (size_t k = 0; k < truth.size(); ++k) {
    cv::Mat img = cv::imread((dir_ / "flights" / "flight_00" / "images" / frames[k].image).string());
    cv::Mat gray;
    cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
    cv::GaussianBlur(gray, gray, cv::Size(3, 3), 0.8);  // the frames carry sensor noise
    const Pose& pose = truth[k].world_from_cam;
    auto ray = [&](int u, int v) { return Vec3(pose.world_from_cam * cam.Unproject(Vec2(u, v))); };
    const auto err = SilhouetteErrors(gray, model, pose.position, ray, 2, 150.0);
    all.insert(all.end(), err.begin(), err.end());
  }
  ASSERT_GT(all.size(), 100u) << "too few sky/roof edges in the frames (seed " << seed_ << ")";
  std::printf("frame outline error over %zu columns: median %.0f, 90%% %.0f, 95%% %.0f px\n", all.size(),
              Quantile(all, 0.5), Quantile(all, 0.9), Quantile(all, 0.95));
  // Motion blur spreads an edge over a pixel or two; the median stays put.
  EXPECT_LE(Quantile(all, 0.5), 1.0) << "seed " << seed_;
  EXPECT_LE(Quantile(all, 0.9), 2.0) << "seed " << seed_;
}

TEST_F(TinyDataset, EveryFrameLooksAtBuildings) {
  const RayCaster model(ReadObj((dir_ / "model" / "cadastral.obj").string()));
  const auto cam = ReadCameraYaml((dir_ / "flights" / "flight_00" / "camera.yaml").string()).camera;
  const auto truth = ReadFrameTruth((dir_ / "groundtruth" / "flights" / "flight_00.csv").string());
  for (const auto& f : truth) {
    int hits = 0, n = 0;
    double nearest = 1e9;
    for (int v = cam.height / 4; v < cam.height * 3 / 4; v += 6)
      for (int u = cam.width / 4; u < cam.width * 3 / 4; u += 6) {
        const Vec3 d = f.world_from_cam.world_from_cam * cam.Unproject(Vec2(u, v));
        const RayHit h = model.Cast(f.world_from_cam.position, d, 0.0, 200.0);
        ++n;
        if (h.hit && std::abs(h.normal.z()) < 0.3) {
          ++hits;
          nearest = std::min(nearest, h.distance_m);
        }
      }
    EXPECT_GE(hits, 0.3 * n) << "frame " << f.frame_id << " (seed " << seed_ << ")";
    EXPECT_GT(nearest, 3.0) << "frame " << f.frame_id << " flies too close to a wall";
  }
}

TEST_F(TinyDataset, FlightSensorsHaveUrbanCanyonErrors) {
  const Geodesy geo("EPSG:21781");
  const auto frames = ReadFrames((dir_ / "flights" / "flight_00" / "frames.csv").string());
  const auto truth = ReadFrameTruth((dir_ / "groundtruth" / "flights" / "flight_00.csv").string());
  double dh = 0, dyaw = 0;
  int n_gps = 0;
  for (size_t k = 0; k < frames.size(); ++k) {
    const auto& fr = frames[k];
    ASSERT_TRUE(fr.mag_yaw_deg.has_value());
    dyaw += std::abs(WrapDeg180(*fr.mag_yaw_deg - truth[k].body.yaw_deg));
    if (fr.agl_m) {
      EXPECT_LE(*fr.agl_m, 6.2);
    }
    if (!fr.gps_lat_deg) continue;
    const Vec3 w = geo.WorldFromWgs84(*fr.gps_lat_deg, *fr.gps_lon_deg, *fr.gps_height_m);
    const Vec3 e = w - truth[k].world_from_cam.position;
    EXPECT_LT(e.head<2>().norm(), 25.0);
    dh += e.z();
    ++n_gps;
  }
  ASSERT_GT(n_gps, 5);
  EXPECT_GT(dh / n_gps, 6.0) << "GPS heights must be overestimated (urban canyon)";
  EXPECT_GT(dyaw / frames.size(), 1.0);
  EXPECT_LT(dyaw / frames.size(), 10.0);
}

TEST_F(TinyDataset, GeotagsAreTruthPlusBoundedErrors) {
  const Geodesy geo("EPSG:21781");
  const auto index = ReadPanoramaIndex((dir_ / "panoramas" / "index.csv").string());
  const auto truth = ReadPanoramaTruth((dir_ / "groundtruth" / "panoramas.csv").string());
  for (size_t i = 0; i < index.size(); ++i) {
    const Vec3 w = geo.WorldFromWgs84(index[i].lat_deg, index[i].lon_deg, index[i].height_m.value_or(0));
    const double dxy = (w - truth[i].world_from_pano.position).head<2>().norm();
    EXPECT_GT(dxy, 0.0);
    EXPECT_LT(dxy, 20.0) << index[i].pano_id;
    const double rot = RotationAngleDeg(WorldFromBody(index[i].orientation), truth[i].world_from_pano.world_from_cam);
    EXPECT_LT(rot, 10.0) << index[i].pano_id;
  }
}

// ---- the sensor models over many samples -------------------------------------

TEST(SynthSensors, GeotagErrorsHaveTheSeedStatistics) {
  const uint64_t seed = TestSeed();
  synth::Rng rng(seed);
  const auto model = synth::GeotagErrorModel::Calibrated(3.7, 1.9);
  const auto err = model.Sample(20000, rng);
  double pos = 0, rot = 0, horiz = 0;
  for (const auto& e : err) {
    pos += e.position_m.norm();
    horiz += e.position_m.head<2>().norm();
    const YawPitchRoll truth{rng.Uniform(-180, 180), rng.Uniform(-3, 3), rng.Uniform(-3, 3)};
    const YawPitchRoll tag{truth.yaw_deg + e.angles.yaw_deg, truth.pitch_deg + e.angles.pitch_deg,
                           truth.roll_deg + e.angles.roll_deg};
    rot += RotationAngleDeg(WorldFromBody(truth), WorldFromBody(tag));
  }
  pos /= err.size();
  rot /= err.size();
  horiz /= err.size();
  EXPECT_NEAR(pos, 3.7, 0.25) << "seed " << seed;
  EXPECT_NEAR(rot, 1.9, 0.15) << "seed " << seed;
  EXPECT_GT(horiz, 0.8 * pos) << "mostly horizontal";
}

TEST(SynthSensors, GpsHasBiasHeightOffsetAndDropouts) {
  const uint64_t seed = TestSeed();
  synth::Rng rng(seed);
  synth::GpsModel gps;
  std::vector<double> t;
  for (int k = 0; k < 20000; ++k) t.push_back(k * 0.5);
  const auto e = gps.Sample(t, rng);
  int missing = 0;
  double up = 0, horiz = 0;
  int n = 0;
  for (const auto& x : e) {
    if (!x) {
      ++missing;
      continue;
    }
    up += x->z();
    horiz += x->head<2>().norm();
    ++n;
  }
  EXPECT_GT(missing, 0.03 * e.size()) << "seed " << seed;
  EXPECT_LT(missing, 0.35 * e.size()) << "seed " << seed;
  EXPECT_GT(up / n, 10.0);
  EXPECT_GT(horiz / n, 3.0);
  EXPECT_LT(horiz / n, 9.0);
}

// ---- determinism and options ----------------------------------------------------

TEST(SynthGenerator, SameSeedSameBytesOtherSeedOtherWorld) {
  const uint64_t seed = TestSeed();
  const fs::path a = UniqueTempDir("det_a"), b = UniqueTempDir("det_b"), c = UniqueTempDir("det_c");
  synth::Preset p = Reduced("tiny");
  synth::GenerateDataset(p, seed, a.string(), false);
  p.threads = 1;  // thread count must not change a byte
  synth::GenerateDataset(p, seed, b.string(), false);
  p.threads = 2;
  synth::GenerateDataset(p, seed + 1, c.string(), false);
  const auto fa = ReadAllFiles(a), fb = ReadAllFiles(b), fc = ReadAllFiles(c);
  ASSERT_GT(fa.size(), 10u);
  EXPECT_EQ(fa.size(), fb.size());
  for (const auto& [name, bytes] : fa) {
    ASSERT_TRUE(fb.count(name)) << name;
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs between two runs with seed " << seed;
  }
  ASSERT_TRUE(fc.count("model/cadastral.obj"));
  EXPECT_NE(fa.at("model/cadastral.obj"), fc.at("model/cadastral.obj"));
  EXPECT_NE(fa.at("flights/flight_00/images/000000.jpg"), fc.at("flights/flight_00/images/000000.jpg"));
  // Zoom 1: 832 x 416 in 2 x 1 tiles.
  int tiles = 0;
  for (const auto& [name, bytes] : fa)
    if (name.rfind("panoramas/tiles/pano_000/1/", 0) == 0) ++tiles;
  EXPECT_EQ(tiles, 2);
  for (const auto& d : {a, b, c}) fs::remove_all(d);
}

TEST(SynthGenerator, StitchedOptionWritesWholePanoramas) {
  const fs::path d = UniqueTempDir("stitched");
  synth::Preset p = Reduced("tiny");
  p.stitched = true;
  p.flights = 0;
  synth::GenerateDataset(p, TestSeed(), d.string(), false);
  const auto index = ReadPanoramaIndex((d / "panoramas" / "index.csv").string());
  ASSERT_EQ(index.size(), 2u);
  for (const auto& g : index) {
    EXPECT_FALSE(g.zoom.has_value());
    const cv::Mat img = cv::imread((d / "panoramas" / (g.pano_id + ".jpg")).string());
    EXPECT_EQ(img.cols, 832);
    EXPECT_EQ(img.rows, 416);
  }
  fs::remove_all(d);
}

TEST(SynthGenerator, UnknownPresetIsAnInputError) {
  EXPECT_THROW(synth::PresetByName("paris"), InputError);
}

// ---- a city that changed between panoramas and flights ---------------------------

namespace {

bool SameLook(const synth::Building& a, const synth::Building& b) {
  return a.material == b.material && a.wall_rgb == b.wall_rgb && a.trim_rgb == b.trim_rgb &&
         a.frame_rgb == b.frame_rgb && a.shutter_rgb == b.shutter_rgb && a.shutters == b.shutters &&
         a.stone_base == b.stone_base && a.shop == b.shop && a.window_h_m == b.window_h_m &&
         a.recess_m == b.recess_m && a.seed == b.seed;
}

bool SameGeometry(const synth::Building& a, const synth::Building& b) {
  return a.footprint == b.footprint && a.z_ground == b.z_ground && a.z_eave == b.z_eave && a.z_ridge == b.z_ridge &&
         a.roof == b.roof && a.wall_windows == b.wall_windows && a.ground_floor_m == b.ground_floor_m &&
         a.floor_m == b.floor_m && a.window_w_m == b.window_w_m && a.window_spacing_m == b.window_spacing_m;
}

synth::CityOptions SmallCity(double changes) {
  synth::CityOptions o = synth::PresetByName("small").city;
  o.changes = changes;
  return o;
}

}  // namespace

TEST(SynthChanges, AQuarterOfTheBuildingsChangeInTheFlightWorldOnly) {
  const uint64_t seed = TestSeed();
  const synth::City before(SmallCity(0), seed), after(SmallCity(0.25), seed);
  ASSERT_EQ(before.buildings().size(), after.buildings().size());
  const int n = static_cast<int>(after.buildings().size());
  int changed = 0, scaffolded = 0;
  for (int i = 0; i < n; ++i) {
    const synth::Building& b = after.buildings()[i];
    EXPECT_TRUE(SameGeometry(b, before.buildings()[i])) << "building " << i;
    EXPECT_TRUE(SameLook(after.Look(i, 0), before.Look(i, 0))) << "building " << i << " changed in the panoramas";
    EXPECT_TRUE(SameGeometry(after.Look(i, 1), b)) << "building " << i;
    const bool differs = !SameLook(after.Look(i, 1), after.Look(i, 0));
    EXPECT_EQ(differs, b.change != synth::FacadeChange::kNone) << "building " << i;
    EXPECT_EQ(before.buildings()[i].change, synth::FacadeChange::kNone);
    changed += b.change != synth::FacadeChange::kNone;
    scaffolded += b.scaffolding;
    if (b.scaffolding) EXPECT_NE(b.change, synth::FacadeChange::kNone);
  }
  EXPECT_EQ(changed, static_cast<int>(std::lround(0.25 * n))) << "seed " << seed;
  EXPECT_GT(scaffolded, 0) << "seed " << seed;
  // The cadastral model and the panoramas' world know nothing of it; the
  // flight world is the unchanged one plus the scaffolds, appended.
  EXPECT_EQ(after.cadastral().vertices, before.cadastral().vertices);
  EXPECT_EQ(after.world(0).vertices, before.world(0).vertices);
  EXPECT_EQ(after.world(0).material, before.world(0).material);
  const Mesh& b1 = before.world(1);
  const Mesh& a1 = after.world(1);
  ASSERT_GT(a1.triangles.size(), b1.triangles.size());
  EXPECT_TRUE(std::equal(b1.material.begin(), b1.material.end(), a1.material.begin()));
  for (size_t t = b1.triangles.size(); t < a1.triangles.size(); ++t) {
    const synth::Surface& s = after.surfaces()[a1.material[t]];
    ASSERT_TRUE(s.kind == synth::SurfaceKind::kScaffold || s.kind == synth::SurfaceKind::kScaffoldNet);
    ASSERT_TRUE(after.buildings()[s.building].scaffolding);
    ASSERT_TRUE(after.IsChanged(a1.material[t]));
  }
}

// Rays onto every front wall: a changed building looks different in the
// flights than in the same city unchanged, an unchanged one the same to the
// bit. Both are traced through the unchanged flight world (the changed one
// is it plus the scaffolds, appended), so that a neighbour's scaffold
// shading a wall does not count as a change of that wall.
TEST(SynthChanges, ChangedFacadesRenderDifferentlyInTheFlights) {
  const uint64_t seed = TestSeed();
  const synth::City before(SmallCity(0), seed), after(SmallCity(0.25), seed);
  const RayCaster walls(before.world(1));
  const synth::Appearance look = synth::Appearance::ConditionB(seed);
  const synth::Shader shade_before(before, walls, look), shade_after(after, walls, look);
  int changed_seen = 0, unchanged_seen = 0;
  for (const synth::Building& b : after.buildings()) {
    const Vec3 p0(b.footprint[0].x(), b.footprint[0].y(), 0), p1(b.footprint[1].x(), b.footprint[1].y(), 0);
    const Vec3 t = (p1 - p0).normalized(), out = t.cross(Vec3::UnitZ());
    // A new shop front changes the ground floor only.
    const double top = b.change == synth::FacadeChange::kShopFront ? b.ground_floor_m : b.z_eave - b.z_ground;
    int differ = 0, n = 0;
    for (int i = 1; i < 8; ++i)
      for (int k = 1; k < 8; ++k, ++n) {
        const Vec3 on_wall = p0 + (p1 - p0) * (i / 8.0) + Vec3(0, 0, b.z_ground + top * k / 8.0);
        const Vec3 from = on_wall + out * 0.3;  // inside any balcony: the wall itself
        differ += shade_after.Trace(from, -out) != shade_before.Trace(from, -out);
      }
    if (b.change == synth::FacadeChange::kNone) {
      EXPECT_EQ(differ, 0) << "unchanged building " << b.id << " (seed " << seed << ")";
      ++unchanged_seen;
    } else {
      EXPECT_GE(differ, n / 2) << "building " << b.id << " (" << synth::ToString(b.change)
                               << ") looks unchanged (seed " << seed << ")";
      ++changed_seen;
    }
  }
  EXPECT_GT(changed_seen, 0);
  EXPECT_GT(unchanged_seen, 0);
}

TEST(SynthChanges, GroundTruthSaysWhatChangedAndWhatEachFrameSees) {
  const uint64_t seed = TestSeed();
  const fs::path d = UniqueTempDir("changed");
  synth::Preset p = Reduced("tiny-changed");
  p.panoramas = 1;
  EXPECT_EQ(p.city.changes, synth::kChangedPresetShare);
  const auto report = synth::GenerateDataset(p, seed, d.string(), false);
  const auto changes = ReadBuildingChanges((d / "groundtruth" / "changes.csv").string());
  EXPECT_EQ(static_cast<int>(changes.size()), static_cast<int>(std::lround(0.25 * report.buildings)));
  const synth::City city(p.city, synth::Hash(seed, 0xC17));
  for (const auto& c : changes) {
    ASSERT_LT(c.building_id, report.buildings);
    const synth::Building& b = city.buildings()[c.building_id];
    EXPECT_EQ(c.change, synth::ToString(b.change));
    EXPECT_EQ(c.scaffolding, b.scaffolding);
  }
  // Each frame's shares against a recount with the cadastral model alone.
  const auto views = ReadFrameViews((d / "groundtruth" / "changes" / "flight_00.csv").string());
  const auto truth = ReadFrameTruth((d / "groundtruth" / "flights" / "flight_00.csv").string());
  ASSERT_EQ(views.size(), truth.size());
  const RayCaster model(city.cadastral());
  const PinholeCamera cam = synth::ArDroneCamera();
  for (size_t i = 0; i < views.size(); ++i) {
    EXPECT_EQ(views[i].frame_id, truth[i].frame_id);
    EXPECT_LE(views[i].changed_share, 1.0);
    int model_walls = 0, n = 0, changed_walls = 0;
    for (int v = 4; v < cam.height; v += 8)
      for (int u = 4; u < cam.width; u += 8, ++n) {
        const Vec3 dir = truth[i].world_from_cam.world_from_cam * cam.Unproject(Vec2(u, v));
        const RayHit h = model.Cast(truth[i].world_from_cam.position, dir.normalized(), 0.0, 6000.0);
        if (!h.hit || city.surfaces()[city.cadastral().material[h.triangle]].kind != synth::SurfaceKind::kWall) continue;
        ++model_walls;
        changed_walls += city.IsChanged(city.cadastral().material[h.triangle]);
      }
    // Within the sampling error of two grids (about 3% of the image): what
    // the world adds in front of the walls can only hide them, and the
    // extras of the flight world (bare trees, low cars) cannot hide most of
    // a changed facade that fills a fifth of the image.
    EXPECT_LE(views[i].facade_share, static_cast<double>(model_walls) / n + 0.04) << "frame " << i;
    if (changed_walls > 0.2 * n) EXPECT_GT(views[i].changed_share, 0.05) << "frame " << i;
    if (changed_walls == 0) EXPECT_LE(views[i].changed_share, 0.04) << "frame " << i << " (only scaffold poles)";
  }
  fs::remove_all(d);
}

// ---- mesh and ray caster ----------------------------------------------------------

TEST(Mesh, ObjRoundTripWithConcavePolygon) {
  // An L-shaped (concave) roof polygon at Swiss coordinates, plus a quad.
  const std::string obj =
      "# test\nv 683800 247900 470\nv 683810 247900 470\nv 683810 247905 470\nv 683805 247905 470\n"
      "v 683805 247910 470\nv 683800 247910 470\no roof\nf 1 2 3 4 5 6\no wall\nf 1/1/1 2/2/2 -4//1\n";
  const Mesh m = ParseObj(obj, "l.obj");
  ASSERT_EQ(m.NumTriangles(), 5u);  // 6-gon -> 4 triangles, plus 1
  double area = 0;
  for (size_t t = 0; t < 4; ++t) {
    const auto& tri = m.triangles[t];
    const Vec3 n = (m.vertices[tri[1]] - m.vertices[tri[0]]).cross(m.vertices[tri[2]] - m.vertices[tri[0]]);
    EXPECT_GT(n.z(), 0) << "orientation kept";
    area += n.norm() / 2;
  }
  EXPECT_NEAR(area, 75.0, 1e-6);  // 10x5 + 5x5
  EXPECT_EQ(m.object[0], 0);
  EXPECT_EQ(m.object[4], 1);
  const fs::path d = UniqueTempDir("obj");
  WriteObj((d / "m.obj").string(), m, 3);
  const Mesh r = ReadObj((d / "m.obj").string());
  ASSERT_EQ(r.NumTriangles(), m.NumTriangles());
  for (size_t i = 0; i < m.vertices.size(); ++i) EXPECT_LT((r.vertices[i] - m.vertices[i]).norm(), 1e-3);
  fs::remove_all(d);
}

TEST(Mesh, MalformedObjNamesTheLine) {
  auto line_of = [](const std::string& text) {
    try {
      ParseObj(text, "bad.obj");
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), "bad.obj");
      return e.line();
    }
    return -1;
  };
  EXPECT_EQ(line_of("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"), 4);   // missing vertex
  EXPECT_EQ(line_of("v 0 0 0\nv 1 x 0\n"), 2);                     // not a number
  EXPECT_EQ(line_of("v 0 0 0\nv 1 0 0\nf 1 2\n"), 3);              // too few vertices
  EXPECT_EQ(line_of("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3 4\n"), 5);  // degenerate polygon
  EXPECT_EQ(line_of("v 0 0 nan\n"), 1);
}

TEST(RayCaster, HitsAtSwissCoordinatesToAMillimetre) {
  const uint64_t seed = TestSeed();
  synth::Rng rng(seed);
  // A wall 40 m long facing south at N = 247900, E around 683800.
  Mesh m;
  const int a = m.AddVertex(Vec3(683780.0, 247900.0, 460.0)), b = m.AddVertex(Vec3(683820.0, 247900.0, 460.0));
  const int c = m.AddVertex(Vec3(683820.0, 247900.0, 490.0)), d = m.AddVertex(Vec3(683780.0, 247900.0, 490.0));
  m.AddTriangle(a, b, c, 7, 0);
  m.AddTriangle(a, c, d, 7, 0);
  const RayCaster caster(m);
  std::vector<Ray> rays;
  std::vector<Vec3> targets;
  for (int i = 0; i < 100; ++i) {
    const Vec3 target(683780.5 + rng.Uniform(0, 39), 247900.0, 460.5 + rng.Uniform(0, 29));
    const Vec3 origin(683800.0 + rng.Uniform(-20, 20), 247900.0 - rng.Uniform(3, 60), 465.0 + rng.Uniform(0, 10));
    Ray r;
    r.origin = origin;
    r.direction = target - origin;
    rays.push_back(r);
    targets.push_back(target);
    const RayHit h = caster.Cast(origin, target - origin);
    ASSERT_TRUE(h.hit) << "seed " << seed;
    EXPECT_NEAR(h.distance_m, (target - origin).norm(), 1e-3) << "seed " << seed;
    EXPECT_LT((h.Point(origin, (target - origin).normalized()) - target).norm(), 2e-3);
    EXPECT_NEAR(std::abs(h.normal.y()), 1.0, 1e-9);
    EXPECT_TRUE(caster.Occluded(origin, target - origin, 0, 1e4));
    EXPECT_FALSE(caster.Occluded(origin, target - origin, 0, (target - origin).norm() - 0.01));
  }
  // Packets give the same answers as single rays, from several threads at once.
  std::vector<RayHit> hits(rays.size());
  std::vector<std::thread> pool;
  std::vector<std::vector<RayHit>> per_thread(2, std::vector<RayHit>(rays.size()));
  for (int t = 0; t < 2; ++t) pool.emplace_back([&, t] { caster.CastMany(rays.data(), rays.size(), per_thread[t].data()); });
  for (auto& th : pool) th.join();
  for (size_t i = 0; i < rays.size(); ++i)
    for (int t = 0; t < 2; ++t) {
      ASSERT_TRUE(per_thread[t][i].hit);
      EXPECT_NEAR(per_thread[t][i].distance_m, (targets[i] - rays[i].origin).norm(), 1e-3);
      EXPECT_EQ(per_thread[t][i].triangle, caster.Cast(rays[i]).triangle);
    }
  // Miss.
  EXPECT_FALSE(caster.Cast(Vec3(683800, 247890, 470), Vec3(0, -1, 0)).hit);
}
