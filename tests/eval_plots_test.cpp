// Tests of the evaluation pictures (tools/eval/eval_plots.h) on a small dataset
// made here: three box buildings in cadastral.obj, a straight flight with
// ground truth, a GPS log 8 m south of it, and a poses.csv whose fixes and
// tracked rows lie 8 m north (so every path has pixels of its own), with
// rows without a pose and one NaN covariance. Checks: the files exist with
// the sizes of the exposed views, the true path is drawn where the exposed
// world-to-pixel mapping puts it, the GeoJSON parses and its first truth
// coordinate converts back to the truth's E, N within 1 cm, the ellipse
// maths is right, missing inputs give clear messages, and the output is
// deterministic. No ground truth beyond what is written here; fast.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "builder/mesh.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "tests/test_util.h"
#include "tools/eval/eval_plots.h"

namespace fs = std::filesystem;
using namespace mavloc;
using mavloc::testing::ScratchDir;

namespace {

// ---- a minimal JSON reader (enough for GeoJSON) ------------------------------
struct Json {
  enum Type { kNull, kBool, kNumber, kString, kArray, kObject } type = kNull;
  double number = 0;
  bool boolean = false;
  std::string string;
  std::vector<Json> array;
  std::vector<std::pair<std::string, Json>> object;
  const Json* Find(const std::string& key) const {
    for (const auto& [k, v] : object)
      if (k == key) return &v;
    return nullptr;
  }
};

class JsonParser {
 public:
  explicit JsonParser(const std::string& s) : s_(s) {}
  // Parses the whole text; false on any syntax error or trailing garbage.
  bool Parse(Json* out) {
    if (!Value(out)) return false;
    Skip();
    return i_ == s_.size();
  }

 private:
  void Skip() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_;
  }
  bool Literal(const char* word) {
    const std::string w(word);
    if (s_.compare(i_, w.size(), w) != 0) return false;
    i_ += w.size();
    return true;
  }
  bool String(std::string* out) {
    if (i_ >= s_.size() || s_[i_] != '"') return false;
    ++i_;
    while (i_ < s_.size() && s_[i_] != '"') {
      if (static_cast<unsigned char>(s_[i_]) < 0x20) return false;
      if (s_[i_] == '\\') {
        if (++i_ >= s_.size()) return false;
        const char e = s_[i_];
        if (e == 'u') {
          if (i_ + 4 >= s_.size()) return false;
          out->push_back('?');
          i_ += 4;
        } else if (std::string("\"\\/bfnrt").find(e) != std::string::npos) {
          out->push_back(e);
        } else {
          return false;
        }
        ++i_;
        continue;
      }
      out->push_back(s_[i_++]);
    }
    if (i_ >= s_.size()) return false;
    ++i_;
    return true;
  }
  bool Value(Json* v) {
    Skip();
    if (i_ >= s_.size()) return false;
    const char c = s_[i_];
    if (c == '{') {
      v->type = Json::kObject;
      ++i_;
      Skip();
      if (i_ < s_.size() && s_[i_] == '}') return ++i_, true;
      while (true) {
        Skip();
        std::string key;
        if (!String(&key)) return false;
        Skip();
        if (i_ >= s_.size() || s_[i_++] != ':') return false;
        Json child;
        if (!Value(&child)) return false;
        v->object.emplace_back(key, std::move(child));
        Skip();
        if (i_ < s_.size() && s_[i_] == ',') {
          ++i_;
          continue;
        }
        if (i_ < s_.size() && s_[i_] == '}') return ++i_, true;
        return false;
      }
    }
    if (c == '[') {
      v->type = Json::kArray;
      ++i_;
      Skip();
      if (i_ < s_.size() && s_[i_] == ']') return ++i_, true;
      while (true) {
        Json child;
        if (!Value(&child)) return false;
        v->array.push_back(std::move(child));
        Skip();
        if (i_ < s_.size() && s_[i_] == ',') {
          ++i_;
          continue;
        }
        if (i_ < s_.size() && s_[i_] == ']') return ++i_, true;
        return false;
      }
    }
    if (c == '"') {
      v->type = Json::kString;
      return String(&v->string);
    }
    if (Literal("null")) return v->type = Json::kNull, true;
    if (Literal("true")) return v->type = Json::kBool, v->boolean = true, true;
    if (Literal("false")) return v->type = Json::kBool, v->boolean = false, true;
    // A number by JSON's grammar (no NaN, no leading '+').
    const size_t start = i_;
    if (s_[i_] == '-') ++i_;
    if (i_ >= s_.size() || !std::isdigit(static_cast<unsigned char>(s_[i_]))) return false;
    while (i_ < s_.size() && (std::isdigit(static_cast<unsigned char>(s_[i_])) || std::string(".eE+-").find(s_[i_]) != std::string::npos))
      ++i_;
    char* end = nullptr;
    const std::string text = s_.substr(start, i_ - start);
    v->type = Json::kNumber;
    v->number = std::strtod(text.c_str(), &end);
    return end == text.c_str() + text.size();
  }
  const std::string& s_;
  size_t i_ = 0;
};

// ---- the small dataset --------------------------------------------------------
constexpr double kE0 = 683800, kN0 = 247900;  // near ETH Zurich in LV03
constexpr int kFrames = 41;
constexpr double kOffsetM = 8;  // fixes north of the truth, GPS south

void AddBox(Mesh* m, double e0, double n0, double e1, double n1, double h, int id) {
  const int base = static_cast<int>(m->vertices.size());
  for (double z : {400.0, 400.0 + h})
    for (auto [e, n] : {std::pair{e0, n0}, {e1, n0}, {e1, n1}, {e0, n1}}) m->AddVertex(Vec3(e, n, z));
  auto quad = [&](int a, int b, int c, int d) {
    m->AddTriangle(base + a, base + b, base + c, 0, id);
    m->AddTriangle(base + a, base + c, base + d, 0, id);
  };
  quad(4, 5, 6, 7);  // roof
  quad(0, 3, 2, 1);  // floor
  quad(0, 1, 5, 4);
  quad(1, 2, 6, 5);
  quad(2, 3, 7, 6);
  quad(3, 0, 4, 7);
}

FrameTruth TruthAt(int i) {
  FrameTruth t;
  t.frame_id = i;
  t.t_s = 0.5 * i;
  t.body = {90, 0, 0};  // flying east
  t.world_from_cam.world_from_cam = WorldFromBody(t.body) * BodyFromCamDefault();
  t.world_from_cam.position = Vec3(kE0 + 1.5 * i, kN0 + 30 + 0.1 * i, 410 + 0.05 * i);
  return t;
}

// Writes the dataset under dir; returns the poses path.
std::string MakeDataset(const fs::path& dir) {
  fs::create_directories(dir / "model");
  fs::create_directories(dir / "groundtruth" / "flights");
  fs::create_directories(dir / "flights" / "flight_00");
  DatasetInfo info;
  info.name = "plots_test";
  info.crs = "EPSG:21781";
  WriteDatasetInfo((dir / "dataset.json").string(), info);
  Mesh mesh;
  AddBox(&mesh, kE0, kN0, kE0 + 20, kN0 + 20, 15, 0);
  AddBox(&mesh, kE0 + 30, kN0, kE0 + 50, kN0 + 18, 12, 1);
  AddBox(&mesh, kE0 + 5, kN0 + 45, kE0 + 40, kN0 + 60, 20, 2);
  WriteObj((dir / "model" / "cadastral.obj").string(), mesh);

  std::vector<FrameTruth> truth;
  for (int i = 0; i < kFrames; ++i) truth.push_back(TruthAt(i));
  WriteFrameTruth((dir / "groundtruth" / "flights" / "flight_00.csv").string(), truth);

  const Geodesy geo("EPSG:21781");
  std::vector<FrameRecord> frames;
  for (int i = 0; i < kFrames; ++i) {
    FrameRecord f;
    f.frame_id = i;
    f.t_s = 0.5 * i;
    f.image = std::to_string(i) + ".png";
    if (i % 10 != 7) {  // a few frames without GPS
      const Vec3 p = truth[i].world_from_cam.position - Vec3(0, kOffsetM, -5);
      const Vec3 llh = geo.Wgs84FromWorld(p);
      f.gps_lat_deg = llh.x();
      f.gps_lon_deg = llh.y();
      f.gps_height_m = llh.z();
    }
    frames.push_back(f);
  }
  WriteFrames((dir / "flights" / "flight_00" / "frames.csv").string(), frames);

  std::vector<PoseRecord> poses;
  for (int i = 0; i < kFrames; ++i) {
    if (i == 20) continue;  // a missing row
    PoseRecord r;
    r.frame_id = i;
    r.t_s = 0.5 * i;
    r.ms = 10;
    if (i % 9 == 4) {  // no pose
      r.status = PoseStatus::kNoMatch;
    } else {
      r.status = PoseStatus::kOk;
      r.source = i % 4 == 0 ? PoseSource::kGlobal : PoseSource::kTracked;
      r.has_pose = true;
      r.world_from_cam = truth[i].world_from_cam;
      r.world_from_cam.position += Vec3(0.3, kOffsetM, 0.2);
      const Vec3 llh = geo.Wgs84FromWorld(r.world_from_cam.position);
      r.lat_deg = llh.x();
      r.lon_deg = llh.y();
      r.yaw_deg = 90;
      r.covariance = Eigen::Vector4d(4, 1, 9, 25).asDiagonal();
      r.covariance(0, 1) = r.covariance(1, 0) = 1.2;
      if (i == 8) r.covariance.setConstant(std::numeric_limits<double>::quiet_NaN());
      r.inliers = r.source == PoseSource::kGlobal ? 40 : 0;
      r.cutout = r.source == PoseSource::kGlobal ? "pano_000_c0" : "";
    }
    poses.push_back(r);
  }
  const std::string path = (dir / "poses.csv").string();
  WritePoses(path, poses);
  return path;
}

// True if some pixel within radius px of p has colour c (to within tol per
// channel: anti-aliased edges blend).
bool HasColourNear(const cv::Mat& img, cv::Point2d p, const cv::Scalar& c, int radius = 1, int tol = 12) {
  const int x0 = static_cast<int>(std::lround(p.x)), y0 = static_cast<int>(std::lround(p.y));
  for (int y = y0 - radius; y <= y0 + radius; ++y)
    for (int x = x0 - radius; x <= x0 + radius; ++x) {
      if (x < 0 || y < 0 || x >= img.cols || y >= img.rows) continue;
      const cv::Vec3b v = img.at<cv::Vec3b>(y, x);
      if (std::abs(v[0] - c[0]) <= tol && std::abs(v[1] - c[1]) <= tol && std::abs(v[2] - c[2]) <= tol) return true;
    }
  return false;
}

class EvalPlots : public ::testing::Test {
 protected:
  void SetUp() override {
    poses_path_ = MakeDataset(dir_.path() / "ds");
    in_ = LoadPlotInputs((dir_.path() / "ds").string(), "flight_00", poses_path_, {}, &load_messages_);
  }
  ScratchDir dir_{"eval_plots"};
  std::string poses_path_;
  std::vector<std::string> load_messages_;
  PlotInputs in_;
};

TEST_F(EvalPlots, LoadsEverySource) {
  EXPECT_EQ(in_.crs, "EPSG:21781");
  EXPECT_EQ(in_.truth.size(), size_t(kFrames));
  EXPECT_EQ(in_.frames.size(), size_t(kFrames));
  EXPECT_EQ(in_.poses.size(), size_t(kFrames - 1));
  // Walls have no area from above: 3 boxes x (2 roof + 2 floor) triangles.
  EXPECT_EQ(in_.building_triangles.size(), 12u);
  // Outlines: the 4 eaves of each flat roof (its diagonal is shared).
  EXPECT_EQ(in_.building_outlines.size(), 12u);
  // The NaN covariance row is kept (with NaN) and reported.
  bool said_nan = false;
  for (const auto& m : load_messages_) said_nan |= m.find("NaN covariance") != std::string::npos;
  EXPECT_TRUE(said_nan);
  EXPECT_TRUE(std::isnan(in_.poses[8].covariance(0, 0)));
}

TEST_F(EvalPlots, WritesFilesOfTheExposedSizes) {
  const std::string out = (dir_.path() / "plots").string();
  const PlotOptions opt;
  const PlotReport r = WriteEvaluationPlots(in_, out, opt);
  ASSERT_EQ(r.files.size(), 4u);
  // MAVLOC_PLOTS_TEST_OUT=DIR keeps a copy of the pictures, to look at them.
  if (const char* keep = std::getenv("MAVLOC_PLOTS_TEST_OUT")) WriteEvaluationPlots(in_, keep, opt);
  const cv::Mat top = cv::imread(out + "/flight_00_topview.png");
  const cv::Mat enu = cv::imread(out + "/flight_00_enu.png");
  const cv::Mat ell = cv::imread(out + "/flight_00_ellipses.png");
  ASSERT_FALSE(top.empty());
  ASSERT_FALSE(enu.empty());
  ASSERT_FALSE(ell.empty());
  EXPECT_TRUE(fs::exists(out + "/flight_00_paths.geojson"));
  EXPECT_EQ(top.size(), TopViewMapping(in_, opt).size_px);
  EXPECT_EQ(std::max(top.cols, top.rows), opt.topview_size_px);
  EXPECT_EQ(enu.size(), cv::Size(opt.enu_width_px, opt.enu_height_px));
  EXPECT_EQ(ell.size(), EllipseViewMapping(in_, opt).size_px);
  // Messages name what is missing: the missing row, no ok fixes missing.
  bool said_missing_row = false;
  for (const auto& m : r.messages) said_missing_row |= m.find("1 ground-truth frames have no row") != std::string::npos;
  EXPECT_TRUE(said_missing_row);
}

TEST_F(EvalPlots, TruthIsDrawnWhereTheMappingPutsIt) {
  const std::string out = (dir_.path() / "plots").string();
  WriteEvaluationPlots(in_, out);
  const cv::Mat top = cv::imread(out + "/flight_00_topview.png");
  const GroundView v = TopViewMapping(in_);
  ASSERT_FALSE(top.empty());
  // Points along the middle of the flight (away from the start label),
  // between frames too (the line, not only its vertices).
  int checked = 0;
  for (int i = 8; i < kFrames - 6; ++i) {
    const Vec3 a = in_.truth[i].world_from_cam.position, b = in_.truth[i + 1].world_from_cam.position;
    for (double f : {0.0, 0.5}) {
      const Vec3 p = a + f * (b - a);
      EXPECT_TRUE(HasColourNear(top, v.PixelFromWorld(p.x(), p.y()), plot_colour::kTruth))
          << "frame " << i << " + " << f;
      ++checked;
    }
  }
  EXPECT_GT(checked, 40);
  // The true path is where the mapping says and not elsewhere: 4 m beside
  // it (between truth and fused path) there is no truth colour.
  const Vec3 mid = in_.truth[20].world_from_cam.position;
  EXPECT_FALSE(HasColourNear(top, v.PixelFromWorld(mid.x(), mid.y() + 4), plot_colour::kTruth, 2, 40));
  // A global fix (frame 12, status ok) is a red dot at its position.
  const Vec3 fix = in_.poses[12].world_from_cam.position;
  ASSERT_EQ(in_.poses[12].source, PoseSource::kGlobal);
  EXPECT_TRUE(HasColourNear(top, v.PixelFromWorld(fix.x(), fix.y()), plot_colour::kFix));
  // Building roofs are grey where no path runs: the middle of box 0.
  EXPECT_TRUE(HasColourNear(top, v.PixelFromWorld(kE0 + 10, kN0 + 5), plot_colour::kBuilding, 0, 0));

  // The ellipse view: the fix and its true position in their colours.
  const cv::Mat ell = cv::imread(out + "/flight_00_ellipses.png");
  const GroundView ve = EllipseViewMapping(in_);
  const Vec3 t12 = in_.truth[12].world_from_cam.position;
  EXPECT_TRUE(HasColourNear(ell, ve.PixelFromWorld(fix.x(), fix.y()), plot_colour::kFix));
  EXPECT_TRUE(HasColourNear(ell, ve.PixelFromWorld(t12.x(), t12.y()), plot_colour::kTruth));
  // On the ellipse of fix 12: the end of its major semi-axis.
  double a = 0, b = 0, az = 0;
  ASSERT_TRUE(HorizontalEllipse95(in_.poses[12].covariance.topLeftCorner<2, 2>(), &a, &b, &az));
  const double azr = az * kPi / 180;
  EXPECT_TRUE(HasColourNear(ell, ve.PixelFromWorld(fix.x() + a * std::sin(azr), fix.y() + a * std::cos(azr)),
                            plot_colour::kEllipse, 1, 40));
}

TEST_F(EvalPlots, EnuShowsTheFusedBandOnlyWithACovariance) {
  auto band_pixels = [](const cv::Mat& img) {
    int n = 0;
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const cv::Vec3b v = img.at<cv::Vec3b>(y, x);
        // Anti-aliased 1-pixel lines rarely hit the exact colour.
        n += std::abs(v[0] - plot_colour::kFusedBand[0]) <= 25 && std::abs(v[1] - plot_colour::kFusedBand[1]) <= 25 &&
             std::abs(v[2] - plot_colour::kFusedBand[2]) <= 25;
      }
    return n;
  };
  WriteEvaluationPlots(in_, (dir_.path() / "a").string());
  const int with = band_pixels(cv::imread((dir_.path() / "a" / "flight_00_enu.png").string()));
  for (auto& p : in_.poses) p.covariance.setConstant(std::numeric_limits<double>::quiet_NaN());
  WriteEvaluationPlots(in_, (dir_.path() / "b").string());
  const int without = band_pixels(cv::imread((dir_.path() / "b" / "flight_00_enu.png").string()));
  // The legend swatch has the colour in both; the band adds hundreds of pixels.
  EXPECT_GT(with, without + 300) << with << " vs " << without;
}

TEST_F(EvalPlots, GeoJsonParsesAndRoundTrips) {
  const std::string out = (dir_.path() / "plots").string();
  WriteEvaluationPlots(in_, out);
  const std::string text = mavloc::testing::ReadText(out + "/flight_00_paths.geojson");
  Json root;
  ASSERT_TRUE(JsonParser(text).Parse(&root)) << text.substr(0, 400);
  ASSERT_EQ(root.type, Json::kObject);
  ASSERT_NE(root.Find("type"), nullptr);
  EXPECT_EQ(root.Find("type")->string, "FeatureCollection");
  const Json* features = root.Find("features");
  ASSERT_NE(features, nullptr);
  ASSERT_EQ(features->type, Json::kArray);
  std::map<std::string, int> kinds;
  const Json* truth = nullptr;
  int fixes = 0, null_sigma = 0;
  for (const Json& f : features->array) {
    ASSERT_EQ(f.Find("type")->string, "Feature");
    const Json* props = f.Find("properties");
    const Json* geom = f.Find("geometry");
    ASSERT_TRUE(props && geom);
    const std::string name = props->Find("name")->string;
    ++kinds[name];
    if (name == "truth") truth = geom;
    if (name == "fix") {
      ++fixes;
      EXPECT_EQ(geom->Find("type")->string, "Point");
      for (const char* key : {"frame_id", "status", "sigma_e_m", "sigma_n_m"}) EXPECT_NE(props->Find(key), nullptr) << key;
      EXPECT_EQ(props->Find("status")->string, "ok");
      if (props->Find("sigma_e_m")->type == Json::kNull) ++null_sigma;
      else EXPECT_NEAR(props->Find("sigma_e_m")->number, 2.0, 1e-6);
    } else {
      EXPECT_EQ(geom->Find("type")->string, "LineString");
      EXPECT_GE(geom->Find("coordinates")->array.size(), 2u);
    }
  }
  EXPECT_EQ(kinds["truth"], 1);
  EXPECT_GE(kinds["fused"], 2);  // broken at the rows without a pose
  EXPECT_GE(kinds["gps"], 2);    // broken at the frames without GPS
  // Global fixes: frames 0, 4, ..., 40 minus the no-pose frames 4, 40 and the missing row 20.
  EXPECT_EQ(fixes, 8);
  EXPECT_EQ(null_sigma, 1);  // frame 8, NaN covariance
  ASSERT_NE(truth, nullptr);
  const Json& first = truth->Find("coordinates")->array.at(0);
  ASSERT_EQ(first.array.size(), 2u);
  const double lon = first.array[0].number, lat = first.array[1].number;
  EXPECT_GT(lon, 8.0);  // RFC 7946 order: longitude (8.5 E) first
  EXPECT_LT(lon, 9.0);
  EXPECT_GT(lat, 47.0);
  EXPECT_LT(lat, 48.0);
  const Vec3 t0 = in_.truth[0].world_from_cam.position;
  const Vec3 back = Geodesy("EPSG:21781").WorldFromWgs84(lat, lon, t0.z());
  EXPECT_NEAR(back.x(), t0.x(), 0.01);
  EXPECT_NEAR(back.y(), t0.y(), 0.01);
}

TEST_F(EvalPlots, ExtraPathAppearsInTheGeoJsonAndTheTopView) {
  // A "pure VO" path 4 m south of the truth.
  std::string csv = "frame_id,E,N,U\n";
  for (int i = 0; i < kFrames; ++i) {
    const Vec3 p = in_.truth[i].world_from_cam.position;
    char buf[128];
    std::snprintf(buf, sizeof buf, "%d,%.3f,%.3f,%.3f\n", i, p.x(), p.y() - 4, p.z());
    csv += buf;
  }
  const std::string file = dir_.File("vo.csv");
  mavloc::testing::WriteText(file, csv);
  in_.extra_paths.push_back(ReadExtraPath("pure VO", file));
  const std::string out = (dir_.path() / "plots").string();
  WriteEvaluationPlots(in_, out);
  const std::string text = mavloc::testing::ReadText(out + "/flight_00_paths.geojson");
  EXPECT_NE(text.find("\"name\":\"pure VO\""), std::string::npos);
  const cv::Mat top = cv::imread(out + "/flight_00_topview.png");
  const GroundView v = TopViewMapping(in_);
  const Vec3 p = in_.truth[25].world_from_cam.position;
  EXPECT_TRUE(HasColourNear(top, v.PixelFromWorld(p.x(), p.y() - 4), plot_colour::kExtra[0]));
  // A missing extra path file is the user's error, named.
  try {
    ReadExtraPath("x", dir_.File("nope.csv"));
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.csv"), std::string::npos);
  }
}

TEST_F(EvalPlots, DeterministicBytes) {
  const std::string a = (dir_.path() / "a").string(), b = (dir_.path() / "b").string();
  WriteEvaluationPlots(in_, a);
  WriteEvaluationPlots(in_, b);
  for (const char* f : {"flight_00_topview.png", "flight_00_enu.png", "flight_00_ellipses.png", "flight_00_paths.geojson"})
    EXPECT_EQ(mavloc::testing::ReadText(a + "/" + f), mavloc::testing::ReadText(b + "/" + f)) << f;
}

// A 10 m x 10 m building (two triangles): a pose inside it counts only where
// the truth of its frame is outside; poses outside, failed rows and frames
// without truth do not count.
TEST(EvalPlotsRobust, PosesInsideBuildingsCountsOnlyWrongOnes) {
  PlotInputs in;
  const Vec2 a(0, 0), b(10, 0), c(10, 10), d(0, 10);
  in.building_triangles = {{a, b, c}, {a, c, d}};
  EXPECT_TRUE(InsideAnyTriangle(Vec2(2, 7), in.building_triangles));
  EXPECT_TRUE(InsideAnyTriangle(Vec2(10, 5), in.building_triangles));  // on the edge
  EXPECT_FALSE(InsideAnyTriangle(Vec2(10.1, 5), in.building_triangles));
  auto truth_at = [](int id, double e, double n) {
    FrameTruth t;
    t.frame_id = id;
    t.world_from_cam.position = Vec3(e, n, 5);
    return t;
  };
  auto pose_at = [](int id, double e, double n, PoseStatus status) {
    PoseRecord r;
    r.frame_id = id;
    r.status = status;
    r.has_pose = status == PoseStatus::kOk;
    r.world_from_cam.position = Vec3(e, n, 5);
    return r;
  };
  in.truth = {truth_at(0, 15, 5), truth_at(1, 5, 5), truth_at(2, 15, 5), truth_at(3, 15, 5)};
  in.poses = {pose_at(0, 5, 5, PoseStatus::kOk),            // inside, truth outside: counts
              pose_at(1, 6, 6, PoseStatus::kOk),            // inside, truth inside too
              pose_at(2, 14, 5, PoseStatus::kOk),           // outside
              pose_at(3, 5, 5, PoseStatus::kNoMatch),       // no pose
              pose_at(4, 5, 5, PoseStatus::kOk)};           // no truth
  EXPECT_EQ(PosesInsideBuildings(in), 1);
}

TEST(EvalPlotsRobust, EmptyInputsStillWriteEverything) {
  ScratchDir dir("eval_plots_empty");
  PlotInputs in;
  in.flight_id = "empty";
  const PlotReport r = WriteEvaluationPlots(in, dir.File("out"));
  EXPECT_EQ(r.files.size(), 4u);
  EXPECT_FALSE(r.messages.empty());
  for (const auto& f : r.files) EXPECT_TRUE(fs::exists(f)) << f;
  Json root;
  EXPECT_TRUE(JsonParser(mavloc::testing::ReadText(dir.File("out/empty_paths.geojson"))).Parse(&root));
  // A bad CRS: pictures still written, the GeoJSON left out with a message.
  in.crs = "EPSG:4326";
  const PlotReport r2 = WriteEvaluationPlots(in, dir.File("out2"));
  EXPECT_EQ(r2.files.size(), 3u);
  bool said = false;
  for (const auto& m : r2.messages) said |= m.find("GeoJSON not written") != std::string::npos;
  EXPECT_TRUE(said);
}

TEST(EvalPlotsRobust, DatasetWithoutTruthOrModelStillPlots) {
  ScratchDir dir("eval_plots_partial");
  const std::string poses = MakeDataset(dir.path() / "ds");
  fs::remove(dir.path() / "ds" / "groundtruth" / "flights" / "flight_00.csv");
  fs::remove(dir.path() / "ds" / "model" / "cadastral.obj");
  std::vector<std::string> messages;
  const PlotInputs in = LoadPlotInputs((dir.path() / "ds").string(), "flight_00", poses, {}, &messages);
  EXPECT_TRUE(in.truth.empty());
  int named = 0;
  for (const auto& m : messages)
    named += (m.find("flight_00.csv") != std::string::npos) + (m.find("cadastral.obj") != std::string::npos);
  EXPECT_EQ(named, 2);
  const PlotReport r = WriteEvaluationPlots(in, dir.File("out"));
  EXPECT_EQ(r.files.size(), 4u);
}

TEST(EvalPlotsRobust, MissingPosesFileIsOneClearError) {
  ScratchDir dir("eval_plots_missing");
  MakeDataset(dir.path() / "ds");
  const std::string missing = dir.File("no_such_poses.csv");
  try {
    LoadPlotInputs((dir.path() / "ds").string(), "flight_00", missing, {}, nullptr);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), missing);
  }
  // The program: exit code 1, the file named once, nothing written.
  const fs::path bin = fs::path(MAVLOC_BIN_DIR) / "mavloc-eval";
  if (!fs::exists(bin)) GTEST_SKIP() << "mavloc-eval not built";
  const std::string err = dir.File("stderr.txt");
  const std::string cmd = bin.string() + " --dataset " + (dir.path() / "ds").string() +
                          " --flight flight_00 --poses " + missing + " --plots " + dir.File("plots") + " 2> " + err;
  const int rc = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(rc));
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  const std::string text = mavloc::testing::ReadText(err);
  size_t count = 0;
  for (size_t at = text.find(missing); at != std::string::npos; at = text.find(missing, at + 1)) ++count;
  EXPECT_EQ(count, 1u) << text;
  EXPECT_FALSE(fs::exists(dir.File("plots/flight_00_topview.png")));
}

TEST(EvalPlotsProgram, WritesPlotsWithAnExtraPathAndRefusesABadSpec) {
  const fs::path bin = fs::path(MAVLOC_BIN_DIR) / "mavloc-eval";
  if (!fs::exists(bin)) GTEST_SKIP() << "mavloc-eval not built";
  ScratchDir dir("eval_plots_program");
  const std::string poses = MakeDataset(dir.path() / "ds");
  std::string csv = "frame_id,E,N\n";
  for (int i = 0; i < kFrames; i += 2) {
    const Vec3 p = TruthAt(i).world_from_cam.position;
    csv += std::to_string(i) + "," + std::to_string(p.x()) + "," + std::to_string(p.y() - 3) + "\n";
  }
  mavloc::testing::WriteText(dir.File("vo.csv"), csv);
  const std::string base = bin.string() + " --dataset " + (dir.path() / "ds").string() + " --flight flight_00 --poses " +
                           poses + " --plots " + dir.File("plots");
  // The strict metrics reader refuses the NaN covariance after the plots are
  // written: exit status 1, every picture there.
  const int rc = std::system((base + " --extra-path 'pure VO=" + dir.File("vo.csv") + "' > " + dir.File("out.txt") +
                              " 2> " + dir.File("err.txt"))
                                 .c_str());
  ASSERT_TRUE(WIFEXITED(rc));
  EXPECT_EQ(WEXITSTATUS(rc), 1) << mavloc::testing::ReadText(dir.File("err.txt"));
  for (const char* f : {"flight_00_topview.png", "flight_00_enu.png", "flight_00_ellipses.png", "flight_00_paths.geojson"})
    EXPECT_TRUE(fs::exists(dir.File(std::string("plots/") + f))) << f;
  EXPECT_NE(mavloc::testing::ReadText(dir.File("plots/flight_00_paths.geojson")).find("pure VO"), std::string::npos);
  const int bad = std::system((base + " --extra-path novalue 2> " + dir.File("err2.txt")).c_str());
  ASSERT_TRUE(WIFEXITED(bad));
  EXPECT_EQ(WEXITSTATUS(bad), 2);
  EXPECT_NE(mavloc::testing::ReadText(dir.File("err2.txt")).find("NAME=FILE.csv"), std::string::npos);
}

TEST(EvalPlotsEllipse, AxesAndAzimuthOfRandomCovariances) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t state = seed;
  for (int trial = 0; trial < 200; ++trial) {
    const double sa = RandomUniform(state, 0.05, 20), sb = RandomUniform(state, 0.02, 1) * sa;
    const double az = RandomUniform(state, 0, 179.9) * kPi / 180;
    const Eigen::Vector2d major(std::sin(az), std::cos(az)), minor(std::cos(az), -std::sin(az));
    const Eigen::Matrix2d cov = sa * sa * major * major.transpose() + sb * sb * minor * minor.transpose();
    double a = 0, b = 0, got = 0;
    ASSERT_TRUE(HorizontalEllipse95(cov, &a, &b, &got));
    EXPECT_NEAR(a, std::sqrt(kChi2_2dof_95) * sa, 1e-9 * sa);
    EXPECT_NEAR(b, std::sqrt(kChi2_2dof_95) * sb, 1e-9 * sa);
    if (sb < 0.95 * sa) {  // the azimuth is defined (mod 180 deg)
      double d = std::fmod(std::abs(got - az * 180 / kPi), 180.0);
      EXPECT_LT(std::min(d, 180 - d), 1e-6) << trial;
    }
  }
  double a = 0, b = 0, az = 0;
  EXPECT_FALSE(HorizontalEllipse95(Eigen::Matrix2d::Constant(std::nan("")), &a, &b, &az));
  EXPECT_FALSE(HorizontalEllipse95(Eigen::Matrix2d::Zero(), &a, &b, &az));
  EXPECT_FALSE(HorizontalEllipse95((Eigen::Matrix2d() << 1, 2, 2, 1).finished(), &a, &b, &az));  // indefinite
}

}  // namespace
