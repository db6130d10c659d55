// Tests of the runtime localizer (issue 5): profile parsing and refusals,
// frame sources with bad frames, camera/frame size mismatch, a tile of
// another schema version, the zero-allocation steady state from matching to
// output, determinism, and the two-thread pipeline.
//
// The synthetic scene is built here: a street with a textured facade plane,
// database cutouts looking at it with random but consistent binary
// descriptors tied to 3D points on the facade, and drone frames that see
// the same points (projected, with noise, a few flipped descriptor bits and
// outliers).
#include <sys/stat.h>

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <fstream>
#include <new>
#include <set>
#include <sstream>
#include <variant>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/tile_writer.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "common/tile_reader.h"
#include "runtime/budget.h"
#include "runtime/frame_source.h"
#include "runtime/localizer.h"
#include "runtime/pipeline.h"
#include "runtime/poses_sink.h"
#include "runtime/profile.h"
#include "tests/support/alloc_counter.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

using testing::ScratchDir;
using testing::TestSeed;
using testing::WriteText;
using testing::ReadText;

// ---- the synthetic scene -----------------------------------------------------------

// A facade plane N = kFacadeN (absolute: origin + it), facing south, seen by
// cutouts on the street at N = 0.
const Vec3 kOrigin(683000.0, 247000.0, 400.0);
constexpr double kFacadeN = 15.0;
constexpr double kFacadeMinE = -70, kFacadeMaxE = 70, kFacadeMinU = 0, kFacadeMaxU = 18;
constexpr int kDescriptorBytesUsed = 32;  // ORB

Mat3 WorldFromCamYawPitch(double yaw_deg, double pitch_deg) {
  return WorldFromBody({yaw_deg, pitch_deg, 0}) * BodyFromCamDefault();
}

// Ray from a camera through a pixel hits the facade: returns false if not
// (behind, or outside the facade rectangle). Relative coordinates.
bool HitFacade(const Pose& cam_rel, const PinholeCamera& camera, const Vec2& pixel, Vec3* hit) {
  const Vec3 ray = cam_rel.world_from_cam * camera.Unproject(pixel);
  if (ray.y() <= 1e-6) return false;
  const double t = (kFacadeN - cam_rel.position.y()) / ray.y();
  const Vec3 p = cam_rel.position + t * ray;
  if (p.x() < kFacadeMinE || p.x() > kFacadeMaxE || p.z() < kFacadeMinU || p.z() > kFacadeMaxU) return false;
  *hit = p;
  return true;
}

struct ScenePoint {
  Vec3 rel;              // relative to kOrigin
  uint8_t desc[64] = {};  // random, zero padded
};

struct Scene {
  std::vector<ScenePoint> points;
  TileContent content;
  PinholeCamera cutout_camera = PinholeCamera::Centred(640, 360, 90);
};

// Cutouts every 20 m along the street looking north (pitch 10 deg), each
// with points_per_cutout random facade points of its own.
Scene MakeScene(uint64_t seed, int points_per_cutout = 300, int num_cutouts = 7) {
  Scene s;
  uint64_t rng = seed;
  TileContent& c = s.content;
  c.crs = "EPSG:21781";
  c.origin = kOrigin;
  c.descriptor_type = fb::DescriptorType::OrbBinary;
  c.descriptor_bytes = 64;
  c.grid_cell_m = 25;
  for (int k = 0; k < num_cutouts; ++k) {
    const double e = -60.0 + 20.0 * k;
    TileContentPanorama pano;
    pano.id = "pano" + std::to_string(k);
    pano.world_from_pano.position = kOrigin + Vec3(e, 0, 2.5);
    pano.geotag_world_from_pano = pano.world_from_pano;
    pano.refined = true;
    c.panoramas.push_back(pano);
    TileContentCutout cut;
    cut.id = "pano" + std::to_string(k) + "_y000_p10";
    cut.panorama = static_cast<uint32_t>(k);
    cut.pitch_deg = 10;
    cut.hfov_deg = 90;
    cut.width = 640;
    cut.height = 360;
    cut.fx = s.cutout_camera.fx;
    cut.fy = s.cutout_camera.fy;
    cut.cx = s.cutout_camera.cx;
    cut.cy = s.cutout_camera.cy;
    Pose cam_rel{WorldFromCamYawPitch(0, 10), Vec3(e, 0, 2.5)};
    cut.world_from_cam = Pose{cam_rel.world_from_cam, cam_rel.position + kOrigin};
    cut.feature_begin = static_cast<uint32_t>(c.keypoints.size());
    int made = 0;
    while (made < points_per_cutout) {
      const Vec2 px(RandomUniform(rng, 0, 639), RandomUniform(rng, 0, 359));
      Vec3 hit;
      if (!HitFacade(cam_rel, s.cutout_camera, px, &hit)) continue;
      ScenePoint sp;
      sp.rel = hit;
      for (int b = 0; b < kDescriptorBytesUsed; b += 8) {
        const uint64_t r = RandomU64(rng);
        std::memcpy(sp.desc + b, &r, 8);
      }
      TileKeypoint kp;
      kp.x = static_cast<float>(px.x());
      kp.y = static_cast<float>(px.y());
      kp.size = 31;
      kp.angle = 0;
      kp.response = 1;
      c.keypoints.push_back(kp);
      c.descriptors.insert(c.descriptors.end(), sp.desc, sp.desc + 64);
      c.points3d.push_back(TilePoint3f{static_cast<float>(hit.x()), static_cast<float>(hit.y()),
                                       static_cast<float>(hit.z())});
      s.points.push_back(sp);
      ++made;
    }
    cut.feature_count = static_cast<uint32_t>(made);
    c.cutouts.push_back(cut);
  }
  return s;
}

// PROJ, to make the frames' GPS fixes independently of the tile's transform.
const Geodesy& TestGeodesy() {
  static const Geodesy geodesy("EPSG:21781");
  return geodesy;
}

// The drone's camera: undistorted, 640 x 360, 80 deg.
PinholeCamera DroneCamera() { return PinholeCamera::Centred(640, 360, 80); }

// Fills a PreparedFrame as the front end would for a drone at pose_rel.
void MakeFrame(const Scene& s, const Pose& pose_rel, long long frame_id, uint64_t& rng, const Geodesy& geo,
               PreparedFrame* f) {
  f->frame_id = frame_id;
  f->t_s = 0.1 * static_cast<double>(frame_id);
  f->bad = f->over_budget = false;
  f->message.clear();
  f->captured = SteadyClock::now();
  f->deadline = Deadline::Unlimited();
  f->times = StageTimes{};
  const Vec3 llh = geo.Wgs84FromWorld(pose_rel.position + kOrigin + Vec3(2.0, -1.5, 0));  // a GPS 2.5 m off
  f->gps_lat_deg = llh.x();
  f->gps_lon_deg = llh.y();
  f->gps_height_m = llh.z();
  f->features.Clear(FeatureType::kOrb);
  const PinholeCamera cam = DroneCamera();
  for (const ScenePoint& p : s.points) {
    Vec2 px;
    if (!cam.Project(pose_rel.CamFromWorld(p.rel), &px)) continue;
    if (px.x() < 0 || px.y() < 0 || px.x() > 639 || px.y() > 359) continue;
    Keypoint kp;
    kp.x = static_cast<float>(px.x() + 0.5 * RandomGaussian(rng));
    kp.y = static_cast<float>(px.y() + 0.5 * RandomGaussian(rng));
    kp.size_px = 31;
    uint8_t d[64];
    std::memcpy(d, p.desc, 64);
    for (int flip = 0; flip < 3; ++flip) {
      const uint32_t bit = RandomIndex(rng, kDescriptorBytesUsed * 8);
      d[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
    }
    if (!f->features.Push(kp, d, kDescriptorBytesUsed)) break;
  }
  // Outliers: random keypoints with random descriptors.
  for (int i = 0; i < 100; ++i) {
    Keypoint kp;
    kp.x = static_cast<float>(RandomUniform(rng, 0, 639));
    kp.y = static_cast<float>(RandomUniform(rng, 0, 359));
    uint8_t d[64] = {};
    for (int b = 0; b < kDescriptorBytesUsed; b += 8) {
      const uint64_t r = RandomU64(rng);
      std::memcpy(d + b, &r, 8);
    }
    if (!f->features.Push(kp, d, kDescriptorBytesUsed)) break;
  }
}

// A drone pose along the street: 4-8 m from the facade, 4-9 m up, looking
// roughly north and slightly down.
Pose DronePose(uint64_t& rng, double e) {
  const double yaw = RandomUniform(rng, -12, 12), pitch = RandomUniform(rng, -8, 4);
  Pose p;
  p.world_from_cam = WorldFromCamYawPitch(yaw, pitch);
  p.position = Vec3(e, RandomUniform(rng, 7, 11), RandomUniform(rng, 4, 9));
  return p;
}

CameraInfo DroneCameraInfo() {
  CameraInfo info;
  info.camera = DroneCamera();
  return info;
}

RuntimeProfile TestProfile() {
  RuntimeProfile p;
  p.budget_ms = 0;
  p.max_keypoints = 1500;
  p.monte_carlo_subsets = 100;
  return p;
}

std::string WriteSceneTile(const ScratchDir& dir, const Scene& s, const std::string& name = "tile.mavdb") {
  const std::string path = dir.File(name);
  WriteTile(path, s.content);
  return path;
}

// ---- profile --------------------------------------------------------------------------

// The files generated from the descriptor table (runtime/profile.h) equal
// it; on a difference the expected text is written beside the test binary.
void ExpectFileIsGenerated(const std::string& repo_path, const std::string& expected, const std::string& begin = "",
                           const std::string& end = "") {
  const std::string path = std::string(MAVLOC_SOURCE_DIR) + "/" + repo_path;
  std::string text = ReadText(path);
  if (!begin.empty()) {
    const size_t from = text.find(begin), to = text.find(end);
    ASSERT_NE(from, std::string::npos) << path << " lacks the line " << begin;
    ASSERT_NE(to, std::string::npos) << path << " lacks the line " << end;
    text = text.substr(from + begin.size() + 1, to - from - begin.size() - 1);
  }
  if (text == expected) return;
  const std::string out = std::string(MAVLOC_BIN_DIR) + "/expected_" + std::filesystem::path(repo_path).filename().string();
  WriteText(out, expected);
  ADD_FAILURE() << repo_path << " differs from runtime/profile.h; the generated text is in " << out;
}

TEST(RuntimeProfile, DefaultYamlAndReadmeTableAreTheDescriptorTable) {
  ExpectFileIsGenerated("firmware_cfg/profiles/default.yaml", RuntimeProfile{}.ToYaml());
  ExpectFileIsGenerated("firmware_cfg/README.md", ProfileMarkdownTable(), "<!-- profile table: generated -->",
                        "<!-- end of profile table -->");
  const RuntimeProfile loaded = RuntimeProfile::Load(std::string(MAVLOC_SOURCE_DIR) + "/firmware_cfg/profiles/default.yaml");
  EXPECT_EQ(loaded.ToYaml(), RuntimeProfile{}.ToYaml());
  EXPECT_EQ(RuntimeProfile{}.Check(), "");
  // Every field is in the table once, with a meaning.
  std::set<std::string> keys;
  for (const ProfileField& f : ProfileFields()) {
    EXPECT_TRUE(keys.insert(f.key).second) << f.key;
    EXPECT_GT(std::strlen(f.meaning), 10u) << f.key;
  }
  EXPECT_EQ(keys.size(), ProfileFields().size());
}

TEST(RuntimeProfile, RoundTripAndOverrides) {
  ScratchDir dir("profile");
  RuntimeProfile p;
  p.budget_ms = 75.5;
  p.threads = 1;
  p.seed = 12345678901234ull;
  p.match_mutual = false;
  p.covariance = "analytic";
  WriteText(dir.File("p.yaml"), p.ToYaml());
  const RuntimeProfile q = RuntimeProfile::Load(dir.File("p.yaml"));
  EXPECT_EQ(q.ToYaml(), p.ToYaml());
  EXPECT_EQ(q.seed, 12345678901234ull);
  EXPECT_FALSE(q.match_mutual);
  // Absent keys keep the defaults.
  WriteText(dir.File("partial.yaml"), "%YAML:1.0\n---\nbudget_ms: 50\n");
  const RuntimeProfile r = RuntimeProfile::Load(dir.File("partial.yaml"));
  EXPECT_EQ(r.budget_ms, 50);
  EXPECT_EQ(r.max_keypoints, RuntimeProfile{}.max_keypoints);
}

// Sets a field to a value (through the table's member pointer); false if
// the field is not numeric.
bool SetNumber(const ProfileField& f, RuntimeProfile* p, double v) {
  return std::visit(
      [&](auto member) {
        using T = std::decay_t<decltype(p->*member)>;
        if constexpr (std::is_same_v<T, double> || std::is_same_v<T, float> || std::is_same_v<T, int>) {
          p->*member = static_cast<T>(v);
          return true;
        } else {
          return false;
        }
      },
      f.member);
}

bool IsInteger(const ProfileField& f) { return std::holds_alternative<int RuntimeProfile::*>(f.member); }

// Whether Check() names the field's own range (not a rule between fields).
bool RangeRefused(const ProfileField& f, const RuntimeProfile& p) {
  const std::string why = p.Check();
  return why.rfind(std::string(f.key) + " must be ", 0) == 0 && why.find(", not ") != std::string::npos;
}

TEST(RuntimeProfile, EveryFieldIsRefusedJustOutsideItsRangeAndAcceptedAtItsBounds) {
  int checked = 0;
  for (const ProfileField& f : ProfileFields()) {
    SCOPED_TRACE(f.key);
    const ProfileRange& r = f.range;
    if (r.choices) {
      RuntimeProfile p;
      std::visit([&](auto member) {
        if constexpr (std::is_same_v<std::decay_t<decltype(p.*member)>, std::string>) p.*member = "no-such-choice";
      }, f.member);
      EXPECT_TRUE(RangeRefused(f, p)) << p.Check();
      ++checked;
      continue;
    }
    RuntimeProfile probe;
    if (!SetNumber(f, &probe, 0)) continue;  // flags and the seed take any value of their type
    const double step = IsInteger(f) ? 1.0 : 1e-6;
    for (const bool low : {true, false}) {
      const double bound = low ? r.lo : r.hi;
      if (!std::isfinite(bound)) continue;
      const bool open = low ? r.lo_open : r.hi_open;
      const double outside = open ? bound : (low ? bound - step * std::max(1.0, std::abs(bound)) : bound + step * std::max(1.0, std::abs(bound)));
      const double inside = !open ? bound : (low ? bound + step * std::max(1.0, std::abs(bound)) : bound - step * std::max(1.0, std::abs(bound)));
      RuntimeProfile out, in;
      SetNumber(f, &out, outside);
      SetNumber(f, &in, inside);
      EXPECT_TRUE(RangeRefused(f, out)) << "value " << outside << ": '" << out.Check() << "'";
      EXPECT_FALSE(RangeRefused(f, in)) << "value " << inside << ": '" << in.Check() << "'";
      ++checked;
    }
    if (!IsInteger(f)) {
      for (const double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
        RuntimeProfile p;
        SetNumber(f, &p, bad);
        EXPECT_TRUE(RangeRefused(f, p)) << bad;
      }
    }
  }
  EXPECT_GT(checked, 60);
  // The rules between fields name both.
  struct Case {
    const char* text;
    void (*set)(RuntimeProfile&);
  };
  const Case cases[] = {
      {"global_candidates must be <= max_candidates", [](RuntimeProfile& p) { p.global_candidates = 100; }},
      {"pnp_lo_max_points must be 0", [](RuntimeProfile& p) { p.pnp_lo_max_points = 5; }},
      {"min_inliers must be <= max_matches", [](RuntimeProfile& p) { p.min_inliers = 5000; }},
      {"monte_carlo_subset_size must be <= min_inliers", [](RuntimeProfile& p) { p.monte_carlo_subset_size = 13; }},
      {"max_height_above_ground_m must be > min_height_above_ground_m",
       [](RuntimeProfile& p) { p.max_height_above_ground_m = -5; }},
  };
  for (const Case& c : cases) {
    RuntimeProfile p;
    c.set(p);
    EXPECT_EQ(p.Check().rfind(c.text, 0), 0u) << c.text << ": '" << p.Check() << "'";
  }
}

TEST(RuntimeProfile, LoadRefusesBadFiles) {
  ScratchDir dir("profile_bad");
  auto expect_refused = [&](const std::string& text, const std::string& needle) {
    WriteText(dir.File("p.yaml"), text);
    try {
      RuntimeProfile::Load(dir.File("p.yaml"));
      ADD_FAILURE() << "accepted: " << text;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_EQ(e.file(), dir.File("p.yaml"));
    }
  };
  expect_refused("%YAML:1.0\n---\nbudget_msec: 10\n", "unknown key 'budget_msec'");
  expect_refused("%YAML:1.0\n---\nthreads: two\n", "threads");
  expect_refused("%YAML:1.0\n---\nthreads: 1.5\n", "threads");
  expect_refused("%YAML:1.0\n---\nmatch_mutual: maybe\n", "match_mutual");
  expect_refused("%YAML:1.0\n---\nthreads: 7\n", "threads must be in [1, 2], not 7");
  expect_refused("%YAML:1.0\n---\nbudget_ms: [1, 2\n", "YAML");
  EXPECT_THROW(RuntimeProfile::Load(dir.File("absent.yaml")), InputError);
}

// A fix is `ok` only within the profile's sigma limits: the position's
// largest axis in any direction (a covariance whose E, N and U variances
// are each inside the limit can still be long along a diagonal), and the
// yaw (every fix above 2.5 deg on small and zurich was a gross error).
TEST(RuntimeLocalizer, FixCovarianceLimitsTakeTheLargestAxisAndTheYaw) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  const double max_pos = 10.0, max_yaw = 2.5;
  for (int t = 0; t < 200; ++t) {
    // Random axes: the largest 0.8-1.2x the limit, the others smaller.
    const double largest = max_pos * RandomUniform(rng, 0.8, 1.2);
    const Eigen::Vector3d sigmas(largest, largest * RandomUniform(rng, 0.1, 0.7), largest * RandomUniform(rng, 0.1, 0.7));
    const Eigen::Matrix3d rot =
        Eigen::Quaterniond(RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng), RandomGaussian(rng))
            .normalized()
            .toRotationMatrix();
    Eigen::Matrix4d c = Eigen::Matrix4d::Zero();
    c.topLeftCorner<3, 3>() = rot * sigmas.cwiseProduct(sigmas).asDiagonal() * rot.transpose();
    const double yaw = max_yaw * RandomUniform(rng, 0.5, 1.5);
    c(3, 3) = yaw * yaw;
    EXPECT_EQ(FixCovarianceWithinLimits(c, max_pos, max_yaw), largest <= max_pos && yaw <= max_yaw)
        << "largest axis " << largest << " m, yaw " << yaw << " deg";
  }
  // Along a diagonal: E, N and U each at 7.5 m, the axis at 12.1 m.
  Eigen::Matrix4d diagonal = Eigen::Matrix4d::Zero();
  diagonal.topLeftCorner<3, 3>().setConstant(45.0);
  diagonal.topLeftCorner<3, 3>().diagonal().setConstant(56.25);
  diagonal(3, 3) = 1.0;
  EXPECT_FALSE(FixCovarianceWithinLimits(diagonal, max_pos, max_yaw));
  Eigen::Matrix4d bad = Eigen::Matrix4d::Identity();
  bad(0, 1) = bad(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(FixCovarianceWithinLimits(bad, max_pos, max_yaw));
  EXPECT_TRUE(FixCovarianceWithinLimits(Eigen::Matrix4d::Identity(), max_pos, max_yaw));
}

// ---- budget ----------------------------------------------------------------------

TEST(RuntimeBudget, DeadlinesAndPercentiles) {
  EXPECT_FALSE(Deadline::Unlimited().Passed());
  EXPECT_TRUE(Deadline::After(SteadyClock::now(), 0).unlimited());
  EXPECT_TRUE(Deadline::After(SteadyClock::now() - std::chrono::seconds(1), 10).Passed());
  EXPECT_FALSE(Deadline::After(SteadyClock::now(), 60000).Passed());
  TimingCounters t(64);
  for (int i = 1; i <= 100; ++i) t.Add(Stage::kMatch, i);  // the ring keeps the last 64: 37..100
  const auto s = t.Summarise(Stage::kMatch);
  EXPECT_EQ(s.samples, 100u);
  EXPECT_DOUBLE_EQ(s.median_ms, 68.5);
  EXPECT_DOUBLE_EQ(s.p99_ms, 100);
  EXPECT_DOUBLE_EQ(s.max_ms, 100);
  EXPECT_NE(t.Table().find("match"), std::string::npos);
  EXPECT_EQ(t.Summarise(Stage::kPose).samples, 0u);
}

// A recorded frame that waited in the ring: deadline and capture time move
// by the wait (after the front end), an unlimited deadline stays unlimited,
// and a frame taken at once or not yet prepared is left alone.
TEST(RuntimeBudget, RecordedFramesDoNotCountTheirWaitInTheRing) {
  using std::chrono::milliseconds;
  const SteadyClock::time_point t0 = SteadyClock::now();
  PreparedFrame f(16);
  f.captured = t0;
  f.deadline = Deadline::After(t0, 200);
  ForgetTimeInTheRing(&f, t0 + milliseconds(500));  // not prepared: no-op
  EXPECT_EQ(f.captured, t0);
  f.prepared = t0 + milliseconds(30);
  ForgetTimeInTheRing(&f, t0 + milliseconds(20));  // "taken" before it was ready: no-op
  EXPECT_EQ(f.captured, t0);
  ForgetTimeInTheRing(&f, t0 + milliseconds(530));  // waited 500 ms
  EXPECT_EQ(f.captured, t0 + milliseconds(500));
  EXPECT_EQ(f.deadline.at, t0 + milliseconds(700));
  EXPECT_FALSE(f.deadline.PassedAt(t0 + milliseconds(600)));
  PreparedFrame u(16);
  u.captured = t0;
  u.prepared = t0;
  ForgetTimeInTheRing(&u, t0 + milliseconds(100));
  EXPECT_TRUE(u.deadline.unlimited());
  EXPECT_EQ(u.captured, t0 + milliseconds(100));
}

// ---- frame sources and bad input ------------------------------------------------------

cv::Mat NoiseImage(int w, int h, uint64_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  uint64_t rng = seed;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.at<uint8_t>(y, x) = static_cast<uint8_t>(RandomU64(rng) & 0xFF);
  cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
  return img;
}

// A flight folder: frames 0 ok, 1 missing, 2 corrupt PNG, 3 truncated JPEG, 4 ok.
void MakeBadFlight(const ScratchDir& dir, int image_w, int image_h) {
  namespace fs = std::filesystem;
  fs::create_directories(dir.path() / "images");
  CameraInfo cam = DroneCameraInfo();
  WriteCameraYaml(dir.File("camera.yaml"), cam);
  const cv::Mat img = NoiseImage(image_w, image_h, 7);
  cv::imwrite(dir.File("images/f0.png"), img);
  cv::imwrite(dir.File("images/f4.png"), img);
  WriteText(dir.File("images/f2.png"), std::string("\x89PNG\r\n\x1a\nthis is not really a png", 33));
  std::vector<uchar> jpg;
  cv::imencode(".jpg", img, jpg);
  WriteText(dir.File("images/f3.jpg"), std::string(reinterpret_cast<const char*>(jpg.data()), jpg.size() / 2));
  std::vector<FrameRecord> frames;
  const char* names[] = {"f0.png", "f1.png", "f2.png", "f3.jpg", "f4.png"};
  for (int i = 0; i < 5; ++i) {
    FrameRecord r;
    r.frame_id = 10 + i;
    r.t_s = 0.5 * i;
    r.image = names[i];
    frames.push_back(r);
  }
  WriteFrames(dir.File("frames.csv"), frames);
}

TEST(RuntimeFrameSource, MissingAndCorruptImagesAreBadFramesAndTheRunGoesOn) {
  ScratchDir dir("flight_bad");
  MakeBadFlight(dir, 640, 360);
  FlightFolderSource source(dir.path().string());
  ASSERT_NE(source.camera(), nullptr);
  EXPECT_EQ(source.expected_frames(), 5);
  Frame f;
  const FrameRead expected[] = {FrameRead::kFrame, FrameRead::kBadFrame, FrameRead::kBadFrame, FrameRead::kBadFrame,
                                FrameRead::kFrame};
  const char* needles[] = {"", "missing", "corrupt", "truncated", ""};
  for (int i = 0; i < 5; ++i) {
    const FrameRead r = source.Next(&f);
    EXPECT_EQ(r, expected[i]) << "frame " << i << ": " << f.message;
    EXPECT_EQ(f.frame_id, 10 + i);
    if (r == FrameRead::kFrame) {
      EXPECT_EQ(f.gray.cols, 640);
      EXPECT_EQ(f.gray.type(), CV_8UC1);
    } else {
      EXPECT_NE(f.message.find(needles[i]), std::string::npos) << f.message;
    }
  }
  EXPECT_EQ(source.Next(&f), FrameRead::kEnd);

  // Through the whole pipeline: a row for every frame, bad_frame for 1..3.
  const Scene scene = MakeScene(TestSeed(), 60, 3);
  const std::string tile_path = WriteSceneTile(dir, scene);
  auto tile = TileReader::Open(tile_path);
  for (int threads : {1, 2}) {
    FlightFolderSource src(dir.path().string());
    RuntimeProfile profile = TestProfile();
    profile.threads = threads;
    Localizer localizer(*tile, *src.camera(), profile);
    FrontEnd front(*src.camera(), profile, QueryFeatureOptionsForTile(*tile));
    const std::string out = dir.File("poses.csv");
    PosesSink sink(out);
    TimingCounters counters;
    PipelineOptions po;
    po.threads = threads;
    const PipelineStats stats = RunPipeline(src, front, localizer, sink, profile, po, &counters);
    sink.Close();
    EXPECT_EQ(stats.frames, 5);
    const std::vector<PoseRecord> rows = ReadPoses(out);
    ASSERT_EQ(rows.size(), 5u);
    for (int i = 0; i < 5; ++i) {
      EXPECT_EQ(rows[i].frame_id, 10 + i);
      EXPECT_EQ(rows[i].status == PoseStatus::kBadFrame, i >= 1 && i <= 3) << i << " " << ToString(rows[i].status);
    }
  }
}

TEST(RuntimeFrameSource, CameraYamlOfAnotherSizeGivesBadFrameRowsWithAClearMessage) {
  ScratchDir dir("flight_size");
  MakeBadFlight(dir, 320, 240);  // camera.yaml says 640 x 360
  FlightFolderSource source(dir.path().string());
  RuntimeProfile profile = TestProfile();
  FrontEnd front(*source.camera(), profile, FeatureOptions{});
  Frame f;
  PreparedFrame prepared(profile.max_keypoints);
  // The source reads the size from the header and refuses the frame before decoding it.
  const FrameRead read = source.Next(&f);
  ASSERT_EQ(read, FrameRead::kBadFrame);
  front.Prepare(read, f, &prepared);
  EXPECT_TRUE(prepared.bad);
  EXPECT_NE(prepared.message.find("320x240"), std::string::npos) << prepared.message;
  EXPECT_NE(prepared.message.find("640x360"), std::string::npos) << prepared.message;
  EXPECT_NE(prepared.message.find("f0.png"), std::string::npos) << prepared.message;
  // Without a source-side size (a frame handed over directly), the front end checks it.
  Frame direct;
  direct.gray = cv::Mat(240, 320, CV_8UC1, cv::Scalar(0));
  front.Prepare(FrameRead::kFrame, direct, &prepared);
  EXPECT_TRUE(prepared.bad);
  EXPECT_NE(prepared.message.find("640x360"), std::string::npos) << prepared.message;
}

// Every way an image file can fail is a bad frame with its reason, never an
// ok frame and never a wait: an empty file, a directory, a FIFO (nobody
// writes to it), a JPEG cut in the middle with its end marker kept, one of
// another size, bytes that are no image; a good colour JPEG decodes to the
// gray of OpenCV's decoder within rounding.
TEST(RuntimeFrameSource, DecodeFailuresAreBadFramesAndNeverBlock) {
  namespace fs = std::filesystem;
  ScratchDir dir("flight_decode");
  fs::create_directories(dir.path() / "images");
  WriteCameraYaml(dir.File("camera.yaml"), DroneCameraInfo());  // 640 x 360
  cv::Mat colour(360, 640, CV_8UC3);
  cv::randu(colour, cv::Scalar::all(0), cv::Scalar::all(255));
  cv::GaussianBlur(colour, colour, cv::Size(5, 5), 1.5);
  std::vector<uchar> jpg;
  cv::imencode(".jpg", colour, jpg, {cv::IMWRITE_JPEG_QUALITY, 90});
  const std::string good(reinterpret_cast<const char*>(jpg.data()), jpg.size());
  WriteText(dir.File("images/good.jpg"), good);
  WriteText(dir.File("images/empty.jpg"), "");
  fs::create_directories(dir.path() / "images" / "dir.jpg");
  ASSERT_EQ(mkfifo(dir.File("images/fifo.jpg").c_str(), 0600), 0);
  // The first half and the end-of-image marker: the decoder meets EOI early (a warning).
  WriteText(dir.File("images/cut.jpg"), good.substr(0, good.size() / 2) + good.substr(good.size() - 2));
  std::vector<uchar> small;
  cv::imencode(".jpg", cv::Mat(240, 320, CV_8UC1, cv::Scalar(9)), small);
  WriteText(dir.File("images/small.jpg"), std::string(reinterpret_cast<const char*>(small.data()), small.size()));
  WriteText(dir.File("images/text.jpg"), "this is not an image at all");
  const char* names[] = {"good.jpg", "empty.jpg", "dir.jpg", "fifo.jpg", "cut.jpg", "small.jpg", "text.jpg"};
  const char* needles[] = {"", "empty", "directory", "not a regular file", "corrupt JPEG", "320x240", "not a JPEG or PNG"};
  std::vector<FrameRecord> frames;
  for (int i = 0; i < 7; ++i) {
    FrameRecord r;
    r.frame_id = i;
    r.t_s = i;
    r.image = names[i];
    frames.push_back(r);
  }
  WriteFrames(dir.File("frames.csv"), frames);
  FlightFolderSource source(dir.path().string());
  Frame f;
  for (int i = 0; i < 7; ++i) {
    const FrameRead r = source.Next(&f);
    if (i == 0) {
      ASSERT_EQ(r, FrameRead::kFrame) << f.message;
      cv::Mat reference;
      cv::cvtColor(cv::imdecode(jpg, cv::IMREAD_COLOR), reference, cv::COLOR_BGR2GRAY);
      cv::Mat diff;
      cv::absdiff(f.gray, reference, diff);
      double worst;
      cv::minMaxLoc(diff, nullptr, &worst);
      EXPECT_LE(worst, 3.0) << "TurboJPEG's luma against OpenCV's BGR -> gray";
      continue;
    }
    EXPECT_EQ(r, FrameRead::kBadFrame) << names[i];
    EXPECT_NE(f.message.find(needles[i]), std::string::npos) << names[i] << ": " << f.message;
    EXPECT_NE(f.message.find(names[i]), std::string::npos) << f.message;
  }
  EXPECT_EQ(source.Next(&f), FrameRead::kEnd);
}

TEST(RuntimeFrameSource, AbsentDevicesAndFilesAreRefusedClearly) {
  try {
    V4l2Source v("/dev/video-mavloc-absent", 640, 360);
    ADD_FAILURE() << "opened an absent camera";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no such V4L2 device"), std::string::npos) << e.what();
  }
  EXPECT_THROW(FlightFolderSource("/nonexistent/flight"), InputError);
}

TEST(RuntimeTile, AnotherSchemaVersionIsRefused) {
  ScratchDir dir("schema");
  const Scene scene = MakeScene(TestSeed(), 20, 2);
  const std::string path = WriteSceneTile(dir, scene);
  // Rewrite the header's schema version (and its checksum, so that only the
  // version is wrong).
  std::string bytes = testing::ReadText(path);
  TileHeader header;
  std::memcpy(&header, bytes.data(), sizeof header);
  header.schema_version = kTileSchemaVersion + 1;
  header.header_checksum = TileHeaderChecksum(header);
  std::memcpy(bytes.data(), &header, sizeof header);
  const std::string foreign = dir.File("foreign.mavdb");
  WriteText(foreign, bytes);
  try {
    TileReader::Open(foreign);
    ADD_FAILURE() << "opened a tile of another schema version";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("schema"), std::string::npos) << e.what();
  }
  // The program refuses to start (exit 2), names the problem, writes nothing.
  const std::string bin = std::string(MAVLOC_BIN_DIR) + "/mavloc-localize";
  if (!std::filesystem::exists(bin)) GTEST_SKIP() << bin << " not built";
  MakeBadFlight(dir, 640, 360);
  const std::string out = dir.File("poses.csv"), log = dir.File("log.txt");
  const std::string cmd = bin + " --db " + foreign + " --flight " + dir.path().string() + " --out " + out + " > " +
                          log + " 2>&1";
  const int rc = std::system(cmd.c_str());
  EXPECT_TRUE(WIFEXITED(rc));
  EXPECT_EQ(WEXITSTATUS(rc), 2);
  EXPECT_NE(testing::ReadText(log).find("schema"), std::string::npos) << testing::ReadText(log);
  EXPECT_FALSE(std::filesystem::exists(out));
}

// ---- poses sink ------------------------------------------------------------------------

TEST(RuntimePosesSink, AtomicFinalisationAndNoHalfFiles) {
  ScratchDir dir("sink");
  const std::string out = dir.File("poses.csv");
  {
    PosesSink sink(out);
    PoseRecord r;
    r.frame_id = 1;
    EXPECT_TRUE(sink.Write(r));
    EXPECT_FALSE(std::filesystem::exists(out));  // only the temp file exists before Close
  }
  EXPECT_FALSE(std::filesystem::exists(out));  // destroyed without Close: nothing that looks complete
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) ADD_FAILURE() << "left " << e.path();
  PosesSink sink(out);
  for (int i = 0; i < 3; ++i) {
    PoseRecord r;
    r.frame_id = i;
    r.status = PoseStatus::kNoCandidates;
    sink.Write(r);
  }
  sink.Close();
  EXPECT_EQ(ReadPoses(out).size(), 3u);
  EXPECT_THROW(PosesSink(dir.File("no/such/dir/poses.csv")), InputError);
}

// ---- the localizer on the synthetic scene ------------------------------------------------

struct RunResult {
  std::vector<std::string> rows;  // FormatPoseRow with ms = 0
  int ok = 0;
  double max_error_m = 0;
};

TEST(RuntimeLocalizer, ZeroAllocationsFromMatchingToOutputInSteadyState) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("zero_alloc");
  const Scene scene = MakeScene(seed);
  auto tile = TileReader::Open(WriteSceneTile(dir, scene));
  const RuntimeProfile profile = TestProfile();
  Localizer localizer(*tile, DroneCameraInfo(), profile);
  const Geodesy& geo = TestGeodesy();
  uint64_t rng = seed * 7 + 1;
  constexpr int kFrames = 24;
  std::vector<std::unique_ptr<PreparedFrame>> frames;
  std::vector<Pose> truth;
  for (int i = 0; i < kFrames; ++i) {
    truth.push_back(DronePose(rng, -40.0 + 3.5 * i));
    frames.push_back(std::make_unique<PreparedFrame>(profile.max_keypoints));
    MakeFrame(scene, truth.back(), i, rng, geo, frames.back().get());
  }
  PosesSink sink(dir.File("poses.csv"));
  PoseRecord record;
  Localizer::PrepareRecord(&record);
  StageTimes times;
  // Warm-up pass (first touches of lazily allocated library state), then
  // three counted passes over the same frames.
  int ok_warm = 0;
  for (int i = 0; i < kFrames; ++i) {
    localizer.Solve(*frames[i], &record, &times);
    sink.Write(record);
    if (record.status == PoseStatus::kOk) {
      ++ok_warm;
      EXPECT_LT((record.world_from_cam.position - (truth[i].position + kOrigin)).norm(), 0.5) << "frame " << i;
    }
  }
  EXPECT_GE(ok_warm, kFrames * 9 / 10) << "the steady state must exercise pose, covariance and output";
  // The counter itself works (else zero would prove nothing).
  alloc_counter::Start();
  { std::vector<int> probe(100); probe[0] = 1; }
  ASSERT_GE(alloc_counter::Stop(), 1);
  alloc_counter::Start();
  int ok = 0;
  for (int pass = 0; pass < 3; ++pass)
    for (int i = 0; i < kFrames; ++i) {
      localizer.Solve(*frames[i], &record, &times);
      sink.Write(record);
      ok += record.status == PoseStatus::kOk;
    }
  const long long steady_allocations = alloc_counter::Stop();
  EXPECT_EQ(steady_allocations, 0) << "heap allocations in " << 3 * kFrames << " steady-state frames";
  EXPECT_GE(ok, 3 * kFrames * 9 / 10);
  sink.Close();
}

TEST(RuntimeLocalizer, SameSeedSameOutputAndStatusesSayWhy) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("determinism");
  const Scene scene = MakeScene(seed);
  auto tile = TileReader::Open(WriteSceneTile(dir, scene));
  auto run = [&](uint64_t profile_seed) {
    RuntimeProfile profile = TestProfile();
    profile.seed = profile_seed;
    Localizer localizer(*tile, DroneCameraInfo(), profile);
    uint64_t rng = seed + 3;
    PreparedFrame f(profile.max_keypoints);
    PoseRecord record;
    StageTimes times;
    RunResult r;
    for (int i = 0; i < 16; ++i) {
      const Pose truth = DronePose(rng, -30.0 + 4 * i);
      MakeFrame(scene, truth, i, rng, TestGeodesy(), &f);
      localizer.Solve(f, &record, &times);
      record.ms = 0;
      r.rows.push_back(FormatPoseRow(record));
      if (record.status == PoseStatus::kOk) {
        ++r.ok;
        r.max_error_m = std::max(r.max_error_m, (record.world_from_cam.position - truth.position - kOrigin).norm());
      }
    }
    return r;
  };
  const RunResult a = run(5), b = run(5);
  EXPECT_EQ(a.rows, b.rows);
  EXPECT_GE(a.ok, 14);
  EXPECT_LT(a.max_error_m, 0.5);

  // Statuses that say why there is no pose.
  RuntimeProfile profile = TestProfile();
  Localizer localizer(*tile, DroneCameraInfo(), profile);
  PreparedFrame f(profile.max_keypoints);
  PoseRecord record;
  StageTimes times;
  uint64_t rng = seed;
  const Pose first_pose = DronePose(rng, 0);
  MakeFrame(scene, first_pose, 1, rng, TestGeodesy(), &f);
  f.bad = true;
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kBadFrame);
  f.bad = false;
  f.deadline = Deadline::After(SteadyClock::now() - std::chrono::seconds(1), 1.0);
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kOverBudget);
  f.deadline = Deadline::Unlimited();
  // A GPS fix 1 km away and no global index in this tile: no candidates.
  const Vec3 far = TestGeodesy().Wgs84FromWorld(kOrigin + Vec3(1000, 1000, 0));
  f.gps_lat_deg = far.x();
  f.gps_lon_deg = far.y();
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kNoCandidates);
  EXPECT_FALSE(record.has_pose);
  // A GPS fix outside the extent of the tile's WGS84 transform is refused
  // as a prior: no candidates, and the prior says why.
  const GeoBox& extent = tile->geo_transform().wgs84_extent;
  for (const Vec3& outside : {Vec3(extent.max.x() + 0.01, 0.5 * (extent.min.y() + extent.max.y()), 450.0),
                              Vec3(0.5 * (extent.min.x() + extent.max.x()), extent.min.y() - 0.01, 450.0),
                              Vec3(0.5 * (extent.min.x() + extent.max.x()), 0.5 * (extent.min.y() + extent.max.y()),
                                   extent.max.z() + 100.0)}) {
    f.gps_lat_deg = outside.x();
    f.gps_lon_deg = outside.y();
    f.gps_height_m = outside.z();
    localizer.ResetPrior();
    localizer.Solve(f, &record, &times);
    EXPECT_EQ(record.status, PoseStatus::kNoCandidates);
    EXPECT_EQ(localizer.last_info().prior, PriorKind::kGpsOutsideTile);
    EXPECT_STREQ(PriorKindName(localizer.last_info().prior), "gps_outside_tile");
    Vec3 world;
    EXPECT_EQ(GpsFixInWorld(tile->geo_transform(), f, &world), GpsFix::kOutsideTile);
  }
  f.gps_height_m.reset();
  // The tracker's pose handed over as the prior (SetPrior, profile
  // tracker_prior): a frame without GPS, which has no candidates without a
  // prior in this tile (no global index), is solved from the ones near it.
  f.gps_lat_deg.reset();
  f.gps_lon_deg.reset();
  localizer.ResetPrior();
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kNoCandidates);
  Pose tracked = first_pose;
  tracked.position = kOrigin + first_pose.position + Vec3(2, -1, 0.5);  // the scene is relative to kOrigin
  localizer.SetPrior(tracked, f.t_s);
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(localizer.last_info().prior, PriorKind::kLastPose);
  EXPECT_EQ(record.status, PoseStatus::kOk) << ToString(record.status);
  EXPECT_LT((record.world_from_cam.position - (kOrigin + first_pose.position)).norm(), 0.5);
  localizer.ResetPrior();
  // Only outliers: no match.
  MakeFrame(scene, DronePose(rng, 0), 2, rng, TestGeodesy(), &f);
  PreparedFrame noise(profile.max_keypoints);
  noise.frame_id = 3;
  noise.gps_lat_deg = f.gps_lat_deg;
  noise.gps_lon_deg = f.gps_lon_deg;
  noise.captured = SteadyClock::now();
  noise.features.Clear(FeatureType::kOrb);
  for (int i = 0; i < 300; ++i) {
    Keypoint kp;
    kp.x = static_cast<float>(RandomUniform(rng, 0, 639));
    kp.y = static_cast<float>(RandomUniform(rng, 0, 359));
    uint8_t d[64] = {};
    for (int b = 0; b < 32; b += 8) {
      const uint64_t v = RandomU64(rng);
      std::memcpy(d + b, &v, 8);
    }
    noise.features.Push(kp, d, 32);
  }
  localizer.ResetPrior();
  localizer.Solve(noise, &record, &times);
  EXPECT_TRUE(record.status == PoseStatus::kNoMatch || record.status == PoseStatus::kTooFewInliers)
      << ToString(record.status);

  // A magnetometer heading opposite to the fix: implausible (the candidates
  // fall back to all directions, so a wrong compass cannot starve a frame);
  // a heading that agrees: ok.
  localizer.ResetPrior();
  MakeFrame(scene, DronePose(rng, 10), 4, rng, TestGeodesy(), &f);
  f.mag_yaw_deg = 180.0;
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kImplausible) << ToString(record.status);
  localizer.ResetPrior();
  f.mag_yaw_deg = 5.0;
  localizer.Solve(f, &record, &times);
  EXPECT_EQ(record.status, PoseStatus::kOk) << ToString(record.status);

  // A fix farther from the frame's GPS fix than max_distance_to_gps_m is
  // implausible (outside the tile, a look-alike is all there is to find);
  // closer, it is kept.
  RuntimeProfile gps_profile = TestProfile();
  gps_profile.max_distance_to_gps_m = 20;
  Localizer gps_checked(*tile, DroneCameraInfo(), gps_profile);
  const Vec3 fix = record.world_from_cam.position;
  for (const double offset_m : {25.0, 12.0}) {
    const Vec3 gps = TestGeodesy().Wgs84FromWorld(fix + Vec3(0, offset_m, 0));
    f.gps_lat_deg = gps.x();
    f.gps_lon_deg = gps.y();
    gps_checked.ResetPrior();
    gps_checked.Solve(f, &record, &times);
    EXPECT_EQ(record.status, offset_m > 20 ? PoseStatus::kImplausible : PoseStatus::kOk)
        << "GPS " << offset_m << " m away: " << ToString(record.status);
  }
}


// ---- images end to end: rendered facade, real features, both thread modes ----------

// A facade texture of random rectangles and discs (corners for ORB), 25 px/m.
constexpr double kTexturePxPerM = 25.0;
cv::Mat FacadeTexture(uint64_t seed) {
  const int w = static_cast<int>((kFacadeMaxE - kFacadeMinE) * kTexturePxPerM);
  const int h = static_cast<int>((kFacadeMaxU - kFacadeMinU) * kTexturePxPerM);
  cv::Mat t(h, w, CV_8UC1, cv::Scalar(120));
  uint64_t rng = seed;
  for (int i = 0; i < w * h / 400; ++i) {
    const int x = static_cast<int>(RandomIndex(rng, static_cast<uint32_t>(w)));
    const int y = static_cast<int>(RandomIndex(rng, static_cast<uint32_t>(h)));
    const int s = 4 + static_cast<int>(RandomIndex(rng, 30));
    const cv::Scalar grey(static_cast<double>(RandomIndex(rng, 256)));
    if (RandomIndex(rng, 2))
      cv::rectangle(t, cv::Rect(x, y, s, s / 2 + 3), grey, cv::FILLED);
    else
      cv::circle(t, cv::Point(x, y), s / 2, grey, cv::FILLED);
  }
  cv::GaussianBlur(t, t, cv::Size(3, 3), 0.8);
  return t;
}

// Renders the facade seen by a camera (with its distortion) at pose_rel.
cv::Mat RenderFacade(const cv::Mat& texture, const Pose& pose_rel, const PinholeCamera& camera) {
  cv::Mat map_x(camera.height, camera.width, CV_32FC1), map_y(camera.height, camera.width, CV_32FC1);
  for (int v = 0; v < camera.height; ++v)
    for (int u = 0; u < camera.width; ++u) {
      Vec3 hit;
      float tx = -1000, ty = -1000;
      if (HitFacade(pose_rel, camera, Vec2(u, v), &hit)) {
        tx = static_cast<float>((hit.x() - kFacadeMinE) * kTexturePxPerM);
        ty = static_cast<float>((kFacadeMaxU - hit.z()) * kTexturePxPerM);
      }
      map_x.at<float>(v, u) = tx;
      map_y.at<float>(v, u) = ty;
    }
  cv::Mat out;
  cv::remap(texture, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(200));
  return out;
}

// Tile from rendered cutouts with real ORB features; 3D points by ray cast.
TileContent RenderedTile(const cv::Mat& texture) {
  Scene s = MakeScene(1, 0, 0);
  TileContent& c = s.content;
  FeatureOptions fo;
  fo.max_keypoints = 1500;
  FeatureExtractor extractor(fo);
  FeatureSet features(fo.max_keypoints);
  for (int k = 0; k < 7; ++k) {
    const double e = -60.0 + 20.0 * k;
    TileContentPanorama pano;
    pano.id = "pano" + std::to_string(k);
    pano.world_from_pano.position = kOrigin + Vec3(e, 0, 2.5);
    pano.geotag_world_from_pano = pano.world_from_pano;
    c.panoramas.push_back(pano);
    const Pose cam_rel{WorldFromCamYawPitch(0, 10), Vec3(e, 0, 2.5)};
    const cv::Mat image = RenderFacade(texture, cam_rel, s.cutout_camera);
    extractor.Extract(image, cv::Mat(), &features);
    TileContentCutout cut;
    cut.id = pano.id + "_y000_p10";
    cut.panorama = static_cast<uint32_t>(k);
    cut.pitch_deg = 10;
    cut.hfov_deg = 90;
    cut.width = 640;
    cut.height = 360;
    cut.fx = s.cutout_camera.fx;
    cut.fy = s.cutout_camera.fy;
    cut.cx = s.cutout_camera.cx;
    cut.cy = s.cutout_camera.cy;
    cut.world_from_cam = Pose{cam_rel.world_from_cam, cam_rel.position + kOrigin};
    cut.feature_begin = static_cast<uint32_t>(c.keypoints.size());
    for (int i = 0; i < features.size(); ++i) {
      const Keypoint& kp = features.keypoints()[i];
      Vec3 hit;
      if (!HitFacade(cam_rel, s.cutout_camera, Vec2(kp.x, kp.y), &hit)) continue;
      TileKeypoint tk;
      tk.x = kp.x;
      tk.y = kp.y;
      tk.size = kp.size_px;
      tk.angle = kp.angle_deg;
      tk.response = kp.response;
      tk.octave = kp.octave;
      c.keypoints.push_back(tk);
      c.descriptors.insert(c.descriptors.end(), features.descriptor(i), features.descriptor(i) + 64);
      c.points3d.push_back(TilePoint3f{static_cast<float>(hit.x()), static_cast<float>(hit.y()),
                                       static_cast<float>(hit.z())});
    }
    cut.feature_count = static_cast<uint32_t>(c.keypoints.size() - cut.feature_begin);
    c.cutouts.push_back(cut);
  }
  return c;
}

TEST(RuntimePipeline, RenderedFlightSameOutputInBothThreadModesAndRuns) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  namespace fs = std::filesystem;
  ScratchDir dir("rendered");
  const cv::Mat texture = FacadeTexture(seed);
  WriteTile(dir.File("tile.mavdb"), RenderedTile(texture));
  auto tile = TileReader::Open(dir.File("tile.mavdb"));

  // The AR.Drone front camera of docs/design.md#numbers-from-the-seed, with its strong distortion.
  CameraInfo camera;
  camera.camera.width = 640;
  camera.camera.height = 360;
  camera.camera.fx = 558.27;
  camera.camera.fy = 558.61;
  camera.camera.cx = 329.0;
  camera.camera.cy = 178.92;
  camera.camera.dist = {-0.514, 0.277, 0.0004, -0.0001, 0};
  if (std::getenv("MAVLOC_TEST_NODIST")) camera.camera.dist = {0, 0, 0, 0, 0};
  fs::create_directories(dir.path() / "flight" / "images");
  WriteCameraYaml(dir.File("flight/camera.yaml"), camera);
  const Geodesy geo("EPSG:21781");
  uint64_t rng = seed + 11;
  std::vector<FrameRecord> frames;
  std::vector<Pose> truth;
  constexpr int kFrames = 10;
  for (int i = 0; i < kFrames; ++i) {
    Pose p = DronePose(rng, -20.0 + 4.0 * i);
    p.position.y() -= 5.0;  // 9-13 m from the facade: scale within ORB's pyramid of the cutouts'
    truth.push_back(p);
    char name[32];
    std::snprintf(name, sizeof name, "%06d.png", i);
    cv::imwrite(dir.File(std::string("flight/images/") + name), RenderFacade(texture, p, camera.camera));
    FrameRecord r;
    r.frame_id = i;
    r.t_s = 0.5 * i;
    r.image = name;
    const Vec3 llh = geo.Wgs84FromWorld(p.position + kOrigin + Vec3(3, -2, 1));
    r.gps_lat_deg = llh.x();
    r.gps_lon_deg = llh.y();
    r.gps_height_m = llh.z();
    frames.push_back(r);
  }
  WriteFrames(dir.File("flight/frames.csv"), frames);

  auto run = [&](int threads, const std::string& out, double budget_ms = 0) {
    FlightFolderSource source(dir.File("flight"));
    RuntimeProfile profile = TestProfile();
    profile.threads = threads;
    profile.budget_ms = budget_ms;
    Localizer localizer(*tile, *source.camera(), profile);
    FrontEnd front(*source.camera(), profile, QueryFeatureOptionsForTile(*tile));
    PosesSink sink(out);
    TimingCounters counters;
    PipelineOptions po;
    po.threads = threads;
    po.verbose = std::getenv("MAVLOC_TEST_VERBOSE") != nullptr;
    RunPipeline(source, front, localizer, sink, profile, po, &counters);
    sink.Close();
    if (budget_ms == 0) {
      EXPECT_GT(counters.Summarise(Stage::kFeatures).samples, 0u);
    }
    std::vector<PoseRecord> rows = ReadPoses(out);
    for (auto& r : rows) r.ms = 0;  // wall time: the only column allowed to differ
    return rows;
  };
  const auto one = run(1, dir.File("one.csv"));
  int inside95 = 0;
  const auto two = run(2, dir.File("two.csv"));
  const auto again = run(2, dir.File("again.csv"));
  ASSERT_EQ(one.size(), static_cast<size_t>(kFrames));
  int ok = 0;
  for (int i = 0; i < kFrames; ++i) {
    EXPECT_EQ(FormatPoseRow(one[i]), FormatPoseRow(two[i])) << "frame " << i;
    EXPECT_EQ(FormatPoseRow(two[i]), FormatPoseRow(again[i])) << "frame " << i;
    if (one[i].status != PoseStatus::kOk) continue;
    ++ok;
    const double err = (one[i].world_from_cam.position - truth[i].position - kOrigin).norm();
    if (std::getenv("MAVLOC_TEST_VERBOSE"))
      std::printf("frame %d: %.3f m %.3f deg, sigma E %.3f m\n", i, err,
                  RotationAngleDeg(one[i].world_from_cam.world_from_cam, truth[i].world_from_cam),
                  std::sqrt(one[i].covariance(0, 0)));
    const Vec3 d = one[i].world_from_cam.position - truth[i].position - kOrigin;
    inside95 += InsidePositionEllipsoid95(d, one[i].covariance);
    // One planar facade seen from 10 m with a 60 deg lens, database points
    // from ORB keypoints of coarse pyramid levels (~0.1 m off): position and
    // rotation trade off along the plane, so the bounds are loose.
    EXPECT_LT(err, 1.5) << "frame " << i;
    EXPECT_LT(RotationAngleDeg(one[i].world_from_cam.world_from_cam, truth[i].world_from_cam), 8.0) << "frame " << i;
  }
  EXPECT_GE(ok, kFrames * 7 / 10) << "rendered frames localized";
  // A budget no frame can meet: every frame still gets its row, over_budget.
  for (int threads : {1, 2}) {
    const auto late = run(threads, dir.File("late.csv"), 1e-3);
    ASSERT_EQ(late.size(), static_cast<size_t>(kFrames));
    for (const PoseRecord& r : late) EXPECT_EQ(r.status, PoseStatus::kOverBudget) << r.frame_id;
  }
  std::printf("[ rendered ] %d of %d frames ok, %d inside their 95%% position ellipsoid\n", ok, kFrames, inside95);
}
}  // namespace
}  // namespace mavloc
