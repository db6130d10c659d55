// The dataset readers and writers of common/dataset_io.h: round trips, and
// every reader refusing each kind of malformed input with a message that
// names the file, the line and column, and the problem.
#include <gtest/gtest.h>

#include <cmath>

#include "common/csv.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "tests/test_util.h"
#include "tools/synth/generator.h"

namespace mavloc {
namespace {

using testing::ScratchDir;
using testing::WriteText;

// Runs fn, expects an InputError whose message contains every fragment.
template <typename Fn>
void ExpectInputError(Fn fn, const std::vector<std::string>& fragments) {
  try {
    fn();
    ADD_FAILURE() << "no error thrown; expected one containing '" << fragments.front() << "'";
  } catch (const InputError& e) {
    const std::string what = e.what();
    for (const auto& f : fragments) EXPECT_NE(what.find(f), std::string::npos) << "message: " << what << "\nmissing: " << f;
  }
}

const char* kIndexHeader = "pano_id,lat,lon,height_m,yaw_deg,pitch_deg,roll_deg,zoom,captured\n";

TEST(Csv, ParsesHeaderRowsAndBlanks) {
  const CsvTable t = CsvTable::Parse("a,b , c\r\n1, 2,\n\n3,4,5\n", "x.csv");
  EXPECT_EQ(t.rows(), 2u);
  EXPECT_EQ(t.Column("c"), 2);
  EXPECT_TRUE(t.Empty(0, 2));
  EXPECT_DOUBLE_EQ(t.Double(1, t.Column("b")), 4);
  EXPECT_EQ(t.LineOf(1), 4);
}

TEST(Csv, RefusesMalformedTables) {
  ExpectInputError([] { CsvTable::Parse("", "e.csv"); }, {"e.csv", "empty file"});
  ExpectInputError([] { CsvTable::Parse("a,a\n1,2\n", "d.csv"); }, {"d.csv:1:2", "duplicate column 'a'"});
  ExpectInputError([] { CsvTable::Parse("a,b\n1,2\n3\n", "f.csv"); }, {"f.csv:3", "1 fields, header has 2"});
  ExpectInputError([] { CsvTable::Parse("a,b\n\"1\",2\n", "q.csv"); }, {"q.csv:2:1", "quotes"});
  ExpectInputError([] { CsvTable::Read("/nonexistent/dir/x.csv"); }, {"x.csv", "cannot open"});
  const CsvTable t = CsvTable::Parse("a,b\n1.5x,nan\n", "n.csv");
  ExpectInputError([&] { t.Double(0, 0); }, {"n.csv:2:1", "column 'a'", "'1.5x' is not a number"});
  ExpectInputError([&] { t.Double(0, 1); }, {"n.csv:2:2", "not a finite number"});
  ExpectInputError([&] { t.Int(0, 0); }, {"n.csv:2:1", "not an integer"});
  ExpectInputError([&] { t.Column("zz"); }, {"n.csv", "missing column 'zz'"});
}

TEST(Csv, WriterIsAtomicAndFormatsRoundTrip) {
  ScratchDir dir("csv");
  const std::string path = dir.File("t.csv");
  {
    CsvWriter w(path, {"a", "b"});
    w.Row({"1", "2"});
    // Destroyed without Close(): as if an exception unwound the writer.
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  for (double v : {0.1, 683833.804, 1e-17, -2.5e300, 1.0 / 3.0}) EXPECT_EQ(std::strtod(FormatDouble(v).c_str(), nullptr), v);
  EXPECT_EQ(FormatOptional(std::nullopt, 3), "");
  EXPECT_EQ(FormatFixed(1.23456, 2), "1.23");
}

TEST(PanoramaIndex, RoundTrip) {
  ScratchDir dir("idx");
  std::vector<PanoramaGeotag> rows(2);
  rows[0] = {"p_000", 47.376645, 8.548712, 472.5, {12.5, -0.5, 0.25}, 3, "2012-05-01"};
  rows[1] = {"p-001", 47.3767, 8.5488, std::nullopt, {-170, 1, 0}, std::nullopt, ""};
  WritePanoramaIndex(dir.File("index.csv"), rows);
  const auto back = ReadPanoramaIndex(dir.File("index.csv"));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].pano_id, "p_000");
  EXPECT_NEAR(back[0].lat_deg, 47.376645, 1e-9);
  EXPECT_EQ(*back[0].height_m, 472.5);
  EXPECT_EQ(*back[0].zoom, 3);
  EXPECT_EQ(back[0].captured, "2012-05-01");
  EXPECT_NEAR(back[0].orientation.roll_deg, 0.25, 1e-9);
  EXPECT_FALSE(back[1].height_m.has_value());
  EXPECT_FALSE(back[1].zoom.has_value());
}

TEST(PanoramaIndex, RefusesMalformedInput) {
  ScratchDir dir("idxbad");
  const std::string p = dir.File("index.csv");
  auto expect = [&](const std::string& body, std::vector<std::string> fragments, bool with_header = true) {
    WriteText(p, (with_header ? std::string(kIndexHeader) : std::string()) + body);
    fragments.insert(fragments.begin(), "index.csv");
    ExpectInputError([&] { ReadPanoramaIndex(p); }, fragments);
  };
  expect("a b,47,8,,0,0,0,3,\n", {":2:1", "not a valid id"});
  expect(",47,8,,0,0,0,3,\n", {":2:1", "empty"});
  expect("a,47,8,,0,0,0,3,\na,47,8,,0,0,0,3,\n", {":3:1", "duplicate pano_id 'a'"});
  expect("a,97,8,,0,0,0,3,\n", {":2:2", "outside [-90, 90]"});
  // Inside the globe but outside the Swiss grids of every dataset: refused at its row, not stages later.
  expect("a,10,8.5,,0,0,0,3,\n", {":2:2", "lat 10 is outside the LV03/LV95 area"});
  expect("a,47.3,170,,0,0,0,3,\n", {":2:3", "lon 170 is outside the LV03/LV95 area"});
  expect("a,47,east,,0,0,0,3,\n", {":2:3", "'east' is not a number"});
  expect("a,47,8,high,0,0,0,3,\n", {":2:4", "column 'height_m'"});
  expect("a,47,8,,0,0,0,3.5,\n", {":2:8", "not an integer"});
  expect("a,47,8,,0,0,0,9,\n", {":2:8", "zoom 9 is outside"});
  expect("a,47,8,,inf,0,0,3,\n", {":2:5", "not a finite number"});
  expect("a,47,8,,0,0,0\n", {":2", "7 fields, header has 9"});
  expect("pano_id,lat,height_m,yaw_deg,pitch_deg,roll_deg,zoom\na,47,,0,0,0,3\n", {"missing column 'lon'"}, false);
}

TEST(CameraYaml, RoundTripAndDefaultMounting) {
  ScratchDir dir("cam");
  CameraInfo info;
  info.camera.width = 640;
  info.camera.height = 360;
  info.camera.fx = 558.27;
  info.camera.fy = 558.61;
  info.camera.cx = 329.0;
  info.camera.cy = 178.92;
  info.camera.dist = {-0.514, 0.277, 0.0004, -0.0001, 0};
  WriteCameraYaml(dir.File("camera.yaml"), info);
  const CameraInfo back = ReadCameraYaml(dir.File("camera.yaml"));
  EXPECT_EQ(back.camera.width, 640);
  EXPECT_NEAR(back.camera.fy, 558.61, 1e-9);
  EXPECT_NEAR(back.camera.dist[0], -0.514, 1e-12);
  EXPECT_NEAR(back.camera.dist[3], -0.0001, 1e-12);
  EXPECT_LT((back.body_from_cam - BodyFromCamDefault()).norm(), 1e-12);
  // Without R_body_from_cam the default mounting applies.
  WriteText(dir.File("c2.yaml"),
            "%YAML:1.0\n---\nimage_width: 640\nimage_height: 360\ncamera_matrix: !!opencv-matrix\n   rows: 3\n"
            "   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 180., 0., 0., 1. ]\ndistortion_model: radtan\n"
            "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n");
  EXPECT_LT((ReadCameraYaml(dir.File("c2.yaml")).body_from_cam - BodyFromCamDefault()).norm(), 1e-12);
}

TEST(CameraYaml, RefusesMalformedInput) {
  ScratchDir dir("cambad");
  const std::string p = dir.File("camera.yaml");
  const std::string k = "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                        "   data: [ 500., 0., 320., 0., 500., 180., 0., 0., 1. ]\n";
  const std::string d = "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
                        "   data: [ 0., 0., 0., 0., 0. ]\n";
  const std::string head = "%YAML:1.0\n---\n";
  const std::string size = "image_width: 640\nimage_height: 360\n";
  auto expect = [&](const std::string& text, const std::string& fragment) {
    WriteText(p, text);
    ExpectInputError([&] { ReadCameraYaml(p); }, {"camera.yaml", fragment});
  };
  expect(head + "image_height: 360\n" + k + "distortion_model: radtan\n" + d, "missing key 'image_width'");
  expect(head + "image_width: -3\nimage_height: 360\n" + k + "distortion_model: radtan\n" + d, "must be positive");
  expect(head + size + "distortion_model: radtan\n" + d, "missing key 'camera_matrix'");
  expect(head + size + k + d, "missing key 'distortion_model'");
  expect(head + size + k + "distortion_model: fisheye\n" + d, "'fisheye' is not supported");
  expect(head + size + k + "distortion_model: radtan\n" +
             "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n   data: [ 0., 0., 0., 0. ]\n",
         "must be 1x5, is 1x4");
  expect(head + size + k + "distortion_model: radtan\n" + d +
             "R_body_from_cam: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2., 0., 0., 0., 0., 1., 0., -1., 0. ]\n",
         "not a rotation");
  expect("image_width: [unclosed\n", "not valid YAML");
  ExpectInputError([&] { ReadCameraYaml(dir.File("missing.yaml")); }, {"missing.yaml", "cannot open"});
}

TEST(Frames, RoundTripWithEmptyFields) {
  ScratchDir dir("frames");
  std::vector<FrameRecord> rows(2);
  rows[0] = {0, 0.0, "000000.jpg", 47.3766, 8.5487, 480.2, 91.5, 3.2};
  rows[1] = {1, 0.5, "000001.jpg", std::nullopt, std::nullopt, std::nullopt, std::nullopt, std::nullopt};
  WriteFrames(dir.File("frames.csv"), rows);
  const auto back = ReadFrames(dir.File("frames.csv"));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].image, "000000.jpg");
  EXPECT_NEAR(*back[0].gps_lat_deg, 47.3766, 1e-9);
  EXPECT_NEAR(*back[0].agl_m, 3.2, 1e-9);
  EXPECT_FALSE(back[1].gps_lat_deg.has_value());
  EXPECT_FALSE(back[1].mag_yaw_deg.has_value());
}

TEST(Frames, RefusesMalformedInput) {
  ScratchDir dir("framesbad");
  const std::string p = dir.File("frames.csv");
  const std::string h = "frame_id,t_s,image,gps_lat,gps_lon,gps_height_m,mag_yaw_deg,agl_m\n";
  auto expect = [&](const std::string& body, const std::string& where, const std::string& fragment) {
    WriteText(p, h + body);
    ExpectInputError([&] { ReadFrames(p); }, {"frames.csv" + where, fragment});
  };
  expect("1,0,a.jpg,,,,,\n1,0.5,b.jpg,,,,,\n", ":3:1", "does not increase");
  expect("x,0,a.jpg,,,,,\n", ":2:1", "not an integer");
  expect("1,,a.jpg,,,,,\n", ":2:2", "empty");
  expect("1,0,,,,,,\n", ":2:3", "empty");
  expect("1,0,../a.jpg,,,,,\n", ":2:3", "file name under images/");
  expect("1,0,a.jpg,47,,,,\n", ":2:5", "both be given");
  expect("1,0,a.jpg,47,8,nan,,\n", ":2:6", "not a finite number");
  expect("1,0,a.jpg,,,,400,\n", ":2:7", "outside");
  WriteText(p, "frame_id,t_s,image\n1,0,a.jpg\n");
  ExpectInputError([&] { ReadFrames(p); }, {"frames.csv", "missing column 'gps_lat'"});
}

TEST(GroundTruth, PanoramasAndFlightsRoundTrip) {
  ScratchDir dir("gt");
  PanoramaTruth pt;
  pt.pano_id = "p_000";
  pt.world_from_pano.position = Vec3(683800.1234, 247900.5678, 472.5);
  pt.world_from_pano.world_from_cam = WorldFromBody({33, 1, -2});
  WritePanoramaTruth(dir.File("panoramas.csv"), {pt});
  const auto back = ReadPanoramaTruth(dir.File("panoramas.csv"));
  ASSERT_EQ(back.size(), 1u);
  EXPECT_LT((back[0].world_from_pano.position - pt.world_from_pano.position).norm(), 1e-4);
  EXPECT_LT(RotationAngleDeg(back[0].world_from_pano.world_from_cam, pt.world_from_pano.world_from_cam), 1e-6);

  FrameTruth ft;
  ft.frame_id = 7;
  ft.t_s = 3.5;
  ft.body = {91, -5, 0.5};
  ft.world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody(ft.body));
  ft.world_from_cam.position = Vec3(683820, 247910, 480);
  WriteFrameTruth(dir.File("f.csv"), {ft});
  const auto fb = ReadFrameTruth(dir.File("f.csv"));
  ASSERT_EQ(fb.size(), 1u);
  EXPECT_EQ(fb[0].frame_id, 7);
  EXPECT_NEAR(fb[0].body.yaw_deg, 91, 1e-5);
  EXPECT_LT(RotationAngleDeg(fb[0].world_from_cam.world_from_cam, ft.world_from_cam.world_from_cam), 1e-6);
}

TEST(GroundTruth, RefusesMalformedInput) {
  ScratchDir dir("gtbad");
  const std::string p = dir.File("panoramas.csv");
  WriteText(p, "pano_id,E,N,U,qw,qx,qy,qz\na,1,2,3,0.5,0.5,0.5,0.6\n");
  ExpectInputError([&] { ReadPanoramaTruth(p); }, {"panoramas.csv:2:5", "quaternion norm"});
  WriteText(p, "pano_id,E,N,U,qw,qx,qz\na,1,2,3,1,0,0\n");
  ExpectInputError([&] { ReadPanoramaTruth(p); }, {"panoramas.csv", "missing column 'qy'"});
  WriteText(p, "pano_id,E,N,U,qw,qx,qy,qz\na,1,,3,1,0,0,0\n");
  ExpectInputError([&] { ReadPanoramaTruth(p); }, {"panoramas.csv:2:3", "column 'N'"});
  const std::string f = dir.File("flight.csv");
  WriteText(f, "frame_id,t_s,E,N,U,qw,qx,qy,qz,yaw_deg,pitch_deg,roll_deg\n2,0,1,2,3,1,0,0,0,0,0,0\n1,0,1,2,3,1,0,0,0,0,0,0\n");
  ExpectInputError([&] { ReadFrameTruth(f); }, {"flight.csv:3:1", "does not increase"});
}

TEST(Poses, RoundTripOkAndFailedRows) {
  ScratchDir dir("poses");
  std::vector<PoseRecord> rows(2);
  rows[0].frame_id = 3;
  rows[0].t_s = 1.5;
  rows[0].status = PoseStatus::kOk;
  rows[0].source = PoseSource::kGlobal;
  rows[0].has_pose = true;
  rows[0].world_from_cam.position = Vec3(683801.5, 247901.25, 475.125);
  rows[0].world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody({45, -10, 0}));
  rows[0].lat_deg = 47.1;
  rows[0].lon_deg = 8.5;
  rows[0].yaw_deg = 45;
  Eigen::Matrix4d c;
  c << 1.2, 0.1, 0.2, 0.3, 0.1, 2.0, 0.4, 0.5, 0.2, 0.4, 3.0, 0.6, 0.3, 0.5, 0.6, 40.0;
  rows[0].covariance = c;
  rows[0].inliers = 42;
  rows[0].cutout = "p_000_y090_p20";
  rows[0].ms = 31.25;
  rows[1].frame_id = 4;
  rows[1].t_s = 2.0;
  rows[1].status = PoseStatus::kOverBudget;
  WritePoses(dir.File("poses.csv"), rows);
  const auto back = ReadPoses(dir.File("poses.csv"));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].status, PoseStatus::kOk);
  EXPECT_EQ(back[0].source, PoseSource::kGlobal);
  EXPECT_LT((back[0].world_from_cam.position - rows[0].world_from_cam.position).norm(), 1e-4);
  EXPECT_LT((back[0].covariance - c).norm(), 1e-9);
  EXPECT_EQ(back[0].cutout, "p_000_y090_p20");
  EXPECT_EQ(back[1].status, PoseStatus::kOverBudget);
  EXPECT_FALSE(back[1].has_pose);
  // The allocation-free formatter refuses a buffer that is too small.
  char tiny[8];
  EXPECT_EQ(FormatPoseRow(rows[0], tiny, sizeof tiny), 0u);
}

TEST(Poses, RefusesMalformedInput) {
  ScratchDir dir("posesbad");
  const std::string p = dir.File("poses.csv");
  PoseRecord r;
  r.status = PoseStatus::kNoMatch;
  WritePoses(p, {r});
  std::string text = testing::ReadText(p);
  const std::string good = text;
  text.replace(text.find("no_match"), 8, "lost");
  WriteText(p, text);
  ExpectInputError([&] { ReadPoses(p); }, {"poses.csv:2:3", "unknown status 'lost'"});
  text = good;
  text.replace(text.find("no_match"), 8, "ok");
  WriteText(p, text);
  ExpectInputError([&] { ReadPoses(p); }, {"poses.csv:2:5", "status ok needs a pose"});
}

TEST(DatasetInfo, RoundTripAndCrsCheck) {
  ScratchDir dir("ds");
  DatasetInfo info{"tiny", "EPSG:2056", "a \"quoted\" description", "mavloc-synth"};
  WriteDatasetInfo(dir.File("dataset.json"), info);
  const DatasetInfo back = ReadDatasetInfo(dir.File("dataset.json"));
  EXPECT_EQ(back.name, "tiny");
  EXPECT_EQ(back.crs, "EPSG:2056");
  EXPECT_EQ(back.description, info.description);
  WriteText(dir.File("bad.json"), "{\"name\": \"x\", \"crs\": \"EPSG:4326\"}\n");
  ExpectInputError([&] { ReadDatasetInfo(dir.File("bad.json")); }, {"bad.json", "'EPSG:4326' is not supported"});
  WriteText(dir.File("broken.json"), "{\"name\": \n");
  ExpectInputError([&] { ReadDatasetInfo(dir.File("broken.json")); }, {"broken.json", "not valid"});
}

}  // namespace
}  // namespace mavloc

namespace mavloc {
namespace {
TEST(FirmwareConfig, ArDroneCameraParses) {
  const CameraInfo c = ReadCameraYaml(std::string(MAVLOC_SOURCE_DIR) + "/firmware_cfg/cameras/ardrone2_front.yaml");
  EXPECT_EQ(c.camera.width, 640);
  EXPECT_EQ(c.camera.height, 360);
  EXPECT_NEAR(c.camera.fx, 558.27, 1e-9);
  EXPECT_NEAR(c.camera.dist[0], -0.514, 1e-12);
  // The deployable camera and the one the synthetic world renders with are
  // the same camera: they must not drift apart.
  const PinholeCamera synth_cam = synth::ArDroneCamera();
  EXPECT_EQ(c.camera.width, synth_cam.width);
  EXPECT_EQ(c.camera.height, synth_cam.height);
  EXPECT_DOUBLE_EQ(c.camera.fx, synth_cam.fx);
  EXPECT_DOUBLE_EQ(c.camera.fy, synth_cam.fy);
  EXPECT_DOUBLE_EQ(c.camera.cx, synth_cam.cx);
  EXPECT_DOUBLE_EQ(c.camera.cy, synth_cam.cy);
  for (int i = 0; i < 5; ++i) EXPECT_DOUBLE_EQ(c.camera.dist[i], synth_cam.dist[i]) << i;
}
}  // namespace
}  // namespace mavloc
