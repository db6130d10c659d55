#include "common/dataset_io.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <opencv2/core/persistence.hpp>

#include "common/csv.h"
#include "common/error.h"
#include "common/swiss_area.h"
#include "common/yaml_text.h"

namespace mavloc {
namespace {

void CheckRange(const CsvTable& t, size_t row, int col, double v, double lo, double hi) {
  if (v < lo || v > hi)
    t.Fail(row, col, FormatDouble(v) + " is outside [" + FormatDouble(lo) + ", " + FormatDouble(hi) + "]");
}

// Reads qw,qx,qy,qz; refuses a quaternion whose norm is far from 1 (a sign
// of a wrong column order or a corrupted row).
Mat3 ReadQuaternion(const CsvTable& t, size_t row) {
  const int cw = t.Column("qw"), cx = t.Column("qx"), cy = t.Column("qy"), cz = t.Column("qz");
  const double w = t.Double(row, cw), x = t.Double(row, cx), y = t.Double(row, cy), z = t.Double(row, cz);
  const double n = std::sqrt(w * w + x * x + y * y + z * z);
  if (std::abs(n - 1.0) > 1e-3)
    t.Fail(row, cw, "quaternion norm is " + FormatDouble(n) + ", expected 1");
  return RotationFromQuaternion(w, x, y, z);
}

std::vector<std::string> QuatFields(const Mat3& r) {
  Quat q(r);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1;  // canonical sign: qw >= 0
  return {FormatFixed(q.w(), 9), FormatFixed(q.x(), 9), FormatFixed(q.y(), 9), FormatFixed(q.z(), 9)};
}

// An opencv-matrix of rows x cols numbers (any shape with that many), read
// field by field: OpenCV's own reader allocates whatever rows x cols the
// file claims before it looks at the data (a fuzzed "rows" asked for 48 GB).
cv::Mat ReadMatrix(const cv::FileStorage& fs, const std::string& path, const char* key, int rows, int cols,
                   bool required) {
  const cv::FileNode node = fs[key];
  if (node.empty()) {
    if (required) throw InputError(path, std::string("missing key '") + key + "'");
    return {};
  }
  const std::string what = std::string("key '") + key + "'";
  if (!node.isMap()) throw InputError(path, what + " is not an opencv-matrix");
  const cv::FileNode r = node["rows"], c = node["cols"], data = node["data"];
  if (!r.isInt() || !c.isInt() || !data.isSeq()) throw InputError(path, what + " is not an opencv-matrix");
  const int file_rows = static_cast<int>(r), file_cols = static_cast<int>(c);
  if (file_rows < 1 || file_cols < 1 || file_rows > rows * cols || file_cols > rows * cols ||
      file_rows * file_cols != rows * cols)
    throw InputError(path, what + " must be " + std::to_string(rows) + "x" + std::to_string(cols) + ", is " +
                               std::to_string(file_rows) + "x" + std::to_string(file_cols));
  if (data.size() != static_cast<size_t>(rows * cols))
    throw InputError(path, what + " has " + std::to_string(data.size()) + " values, expected " +
                               std::to_string(rows * cols));
  cv::Mat m(rows, cols, CV_64F);
  for (int i = 0; i < rows * cols; ++i) {
    const cv::FileNode v = data[i];
    if (!v.isReal() && !v.isInt()) throw InputError(path, what + " holds a value that is not a number");
    const double x = static_cast<double>(v);
    if (!std::isfinite(x)) throw InputError(path, what + " holds a non-finite value");
    m.at<double>(i / cols, i % cols) = x;
  }
  return m;
}

int ReadPositiveInt(const cv::FileStorage& fs, const std::string& path, const char* key) {
  cv::FileNode node = fs[key];
  if (node.empty()) throw InputError(path, std::string("missing key '") + key + "'");
  if (!node.isInt()) throw InputError(path, std::string("key '") + key + "' must be an integer");
  const int v = static_cast<int>(node);
  if (v <= 0) throw InputError(path, std::string("key '") + key + "' must be positive");
  return v;
}

cv::FileStorage OpenStorage(const std::string& path) {
  std::ifstream probe(path);
  if (!probe) throw InputError(path, "cannot open file");
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ);
  } catch (const cv::Exception& e) {
    throw InputError(path, std::string("not valid YAML/JSON: ") + e.err);
  } catch (const std::exception& e) {  // OpenCV's parser also fails with std::length_error (found by fuzzing)
    throw InputError(path, std::string("not valid YAML/JSON (") + e.what() + ")");
  }
  if (!fs.isOpened()) throw InputError(path, "not valid YAML/JSON");
  // A root that is no mapping (a list, a scalar) makes every key lookup an
  // OpenCV assertion.
  if (!fs.root().isMap()) throw InputError(path, "not a mapping of keys (YAML/JSON)");
  return fs;
}

std::string ReadString(const cv::FileStorage& fs, const char* key) {
  cv::FileNode n = fs[key];
  if (n.empty() || !n.isString()) return {};
  return static_cast<std::string>(n);
}

std::string JsonEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out;
}

const char* kPoseStatusNames[] = {"ok", "no_candidates", "no_match", "too_few_inliers",
                                  "implausible", "uncertain", "over_budget", "bad_frame"};
const char* kPoseSourceNames[] = {"", "global", "tracked"};

const char* kPoseColumns[] = {"frame_id", "t_s", "status", "source", "E", "N", "U", "qw", "qx", "qy", "qz",
                              "lat", "lon", "yaw_deg", "cov_EE", "cov_EN", "cov_EU", "cov_Eyaw", "cov_NN",
                              "cov_NU", "cov_Nyaw", "cov_UU", "cov_Uyaw", "cov_yawyaw", "inliers", "cutout", "ms"};
// Upper-triangle order of the covariance columns.
const int kCovIndex[10][2] = {{0, 0}, {0, 1}, {0, 2}, {0, 3}, {1, 1}, {1, 2}, {1, 3}, {2, 2}, {2, 3}, {3, 3}};

}  // namespace

void WriteFileAtomic(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw InputError(path, "cannot create file");
    out << contents;
    out.close();
    if (out.fail()) {
      std::remove(tmp.c_str());
      throw InputError(path, "write failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw InputError(path, "cannot rename temporary file into place");
  }
}

// ---- dataset.json ----------------------------------------------------------
DatasetInfo ReadDatasetInfo(const std::string& path) {
  cv::FileStorage fs = OpenStorage(path);
  DatasetInfo info;
  info.name = ReadString(fs, "name");
  info.description = ReadString(fs, "description");
  info.generator = ReadString(fs, "generator");
  cv::FileNode crs = fs["crs"];
  if (!crs.empty()) {
    if (!crs.isString()) throw InputError(path, "key 'crs' must be a string");
    info.crs = static_cast<std::string>(crs);
  }
  if (info.crs != "EPSG:21781" && info.crs != "EPSG:2056")
    throw InputError(path, "crs '" + info.crs + "' is not supported (EPSG:21781 or EPSG:2056)");
  return info;
}

void WriteDatasetInfo(const std::string& path, const DatasetInfo& info) {
  std::string s = "{\n";
  s += "  \"name\": \"" + JsonEscape(info.name) + "\",\n";
  s += "  \"crs\": \"" + JsonEscape(info.crs) + "\",\n";
  s += "  \"description\": \"" + JsonEscape(info.description) + "\",\n";
  s += "  \"generator\": \"" + JsonEscape(info.generator) + "\"\n}\n";
  WriteFileAtomic(path, s);
}

// ---- index.csv -------------------------------------------------------------
bool IsValidPanoId(const std::string& id) {
  if (id.empty()) return false;
  for (char c : id)
    if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-'))
      return false;
  return true;
}

std::vector<PanoramaGeotag> ReadPanoramaIndex(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("pano_id"), c_lat = t.Column("lat"), c_lon = t.Column("lon"),
            c_h = t.Column("height_m"), c_yaw = t.Column("yaw_deg"), c_pitch = t.Column("pitch_deg"),
            c_roll = t.Column("roll_deg"), c_zoom = t.Column("zoom");
  const int c_cap = t.HasColumn("captured") ? t.Column("captured") : -1;
  std::vector<PanoramaGeotag> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    PanoramaGeotag g;
    g.pano_id = t.NonEmpty(r, c_id);
    if (!IsValidPanoId(g.pano_id)) t.Fail(r, c_id, "'" + g.pano_id + "' is not a valid id ([A-Za-z0-9_-]+)");
    for (const auto& prev : out)
      if (prev.pano_id == g.pano_id) t.Fail(r, c_id, "duplicate pano_id '" + g.pano_id + "'");
    g.lat_deg = t.Double(r, c_lat);
    CheckRange(t, r, c_lat, g.lat_deg, -90, 90);
    g.lon_deg = t.Double(r, c_lon);
    CheckRange(t, r, c_lon, g.lon_deg, -180, 180);
    // A dataset's world is LV03 or LV95 (dataset.json): a geotag outside
    // their area would fail stages later, far from its row.
    if (!kSwissGridArea.ContainsLat(g.lat_deg))
      t.Fail(r, c_lat, "lat " + FormatDouble(g.lat_deg) + " is " + kSwissGridArea.OutsideText());
    if (!kSwissGridArea.ContainsLon(g.lon_deg))
      t.Fail(r, c_lon, "lon " + FormatDouble(g.lon_deg) + " is " + kSwissGridArea.OutsideText());
    g.height_m = t.OptionalDouble(r, c_h);
    g.orientation.yaw_deg = t.Double(r, c_yaw);
    CheckRange(t, r, c_yaw, g.orientation.yaw_deg, -360, 360);
    g.orientation.pitch_deg = t.Double(r, c_pitch);
    CheckRange(t, r, c_pitch, g.orientation.pitch_deg, -90, 90);
    g.orientation.roll_deg = t.Double(r, c_roll);
    CheckRange(t, r, c_roll, g.orientation.roll_deg, -180, 180);
    if (auto z = t.OptionalInt(r, c_zoom)) {
      if (*z < 0 || *z > 7) t.Fail(r, c_zoom, "zoom " + std::to_string(*z) + " is outside [0, 7]");
      g.zoom = static_cast<int>(*z);
    }
    if (c_cap >= 0) g.captured = t.Text(r, c_cap);
    out.push_back(std::move(g));
  }
  return out;
}

void WritePanoramaIndex(const std::string& path, const std::vector<PanoramaGeotag>& rows) {
  CsvWriter w(path, {"pano_id", "lat", "lon", "height_m", "yaw_deg", "pitch_deg", "roll_deg", "zoom", "captured"});
  for (const auto& g : rows)
    w.Row({g.pano_id, FormatFixed(g.lat_deg, 9), FormatFixed(g.lon_deg, 9), FormatOptional(g.height_m, 3),
           FormatFixed(g.orientation.yaw_deg, 4), FormatFixed(g.orientation.pitch_deg, 4),
           FormatFixed(g.orientation.roll_deg, 4), g.zoom ? std::to_string(*g.zoom) : std::string(), g.captured});
  w.Close();
}

// ---- camera.yaml -----------------------------------------------------------
namespace {

// Where a number of camera.yaml must lie (docs/dataset.md): the image size
// of any drone camera, a focal length between a 0.6 and a 169 degree field
// of view, the principal point inside the image, and distortion a real lens
// has.
constexpr int kMinImageSide = 16, kMaxImageSide = 8192;
constexpr double kMinFocalPerWidth = 0.05, kMaxFocalPerWidth = 100;
constexpr double kMaxRadialCoefficient = 50, kMaxTangentialCoefficient = 0.5;

void CheckCameraNumber(const std::string& path, const std::string& what, double v, double lo, double hi) {
  if (!(v >= lo && v <= hi))
    throw InputError(path, what + " = " + FormatDouble(v) + " is outside [" + FormatDouble(lo) + ", " +
                               FormatDouble(hi) + "]");
}

// The radial distortion r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6) must keep
// increasing out to the farthest image corner, else the undistortion folds
// the image over itself.
void CheckRadialDistortion(const std::string& path, const PinholeCamera& c) {
  double corner = 0;
  for (const double u : {0.0, static_cast<double>(c.width)})
    for (const double v : {0.0, static_cast<double>(c.height)})
      corner = std::max(corner, std::hypot((u - c.cx) / c.fx, (v - c.cy) / c.fy));
  const double k1 = c.dist[0], k2 = c.dist[1], k3 = c.dist[4];
  constexpr double kStep = 1e-3, kMaxRadius = 20;
  for (double r = 0; r <= kMaxRadius; r += kStep) {
    const double r2 = r * r;
    if (r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) >= corner) return;
    if (1 + r2 * (3 * k1 + r2 * (5 * k2 + r2 * 7 * k3)) <= 0)
      throw InputError(path, "distortion_coefficients fold the image: the radial distortion stops increasing at "
                             "normalised radius " + FormatDouble(std::round(r * 1000) / 1000) +
                             ", inside the image (its corner at " + FormatDouble(std::round(corner * 1000) / 1000) + ")");
  }
  throw InputError(path, "distortion_coefficients never reach the image corner (normalised radius " +
                             FormatDouble(std::round(corner * 1000) / 1000) + ")");
}

int ReadImageSide(const cv::FileStorage& fs, const std::string& path, const char* key) {
  const int v = ReadPositiveInt(fs, path, key);
  CheckCameraNumber(path, key, v, kMinImageSide, kMaxImageSide);
  return v;
}

}  // namespace

CameraInfo ReadCameraYaml(const std::string& path) {
  CheckYamlText(path);
  cv::FileStorage fs = OpenStorage(path);
  CameraInfo info;
  PinholeCamera& c = info.camera;
  c.width = ReadImageSide(fs, path, "image_width");
  c.height = ReadImageSide(fs, path, "image_height");
  const cv::Mat k = ReadMatrix(fs, path, "camera_matrix", 3, 3, true);
  c.fx = k.at<double>(0, 0);
  c.fy = k.at<double>(1, 1);
  c.cx = k.at<double>(0, 2);
  c.cy = k.at<double>(1, 2);
  if (c.fx <= 0 || c.fy <= 0) throw InputError(path, "camera_matrix has a non-positive focal length");
  CheckCameraNumber(path, "camera_matrix fx", c.fx, kMinFocalPerWidth * c.width, kMaxFocalPerWidth * c.width);
  CheckCameraNumber(path, "camera_matrix fy", c.fy, kMinFocalPerWidth * c.width, kMaxFocalPerWidth * c.width);
  CheckCameraNumber(path, "camera_matrix cx", c.cx, 0, c.width);
  CheckCameraNumber(path, "camera_matrix cy", c.cy, 0, c.height);
  if (k.at<double>(0, 1) != 0 || k.at<double>(1, 0) != 0 || k.at<double>(2, 0) != 0 || k.at<double>(2, 1) != 0 ||
      k.at<double>(2, 2) != 1)
    throw InputError(path, "camera_matrix must be [[fx,0,cx],[0,fy,cy],[0,0,1]]");
  const std::string model = ReadString(fs, "distortion_model");
  if (model.empty()) throw InputError(path, "missing key 'distortion_model'");
  if (model != "radtan") throw InputError(path, "distortion_model '" + model + "' is not supported (radtan)");
  const cv::Mat d = ReadMatrix(fs, path, "distortion_coefficients", 1, 5, true);
  static const char* kNames[] = {"k1", "k2", "p1", "p2", "k3"};
  for (int i = 0; i < 5; ++i) {
    c.dist[i] = d.at<double>(0, i);
    const double bound = i == 2 || i == 3 ? kMaxTangentialCoefficient : kMaxRadialCoefficient;
    CheckCameraNumber(path, std::string("distortion_coefficients ") + kNames[i], c.dist[i], -bound, bound);
  }
  CheckRadialDistortion(path, c);
  const cv::Mat r = ReadMatrix(fs, path, "R_body_from_cam", 3, 3, false);
  if (!r.empty()) {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) info.body_from_cam(i, j) = r.at<double>(i, j);
    const double err = (info.body_from_cam.transpose() * info.body_from_cam - Mat3::Identity()).norm();
    if (err > 1e-6 || info.body_from_cam.determinant() < 0)
      throw InputError(path, "R_body_from_cam is not a rotation matrix");
  }
  return info;
}

void WriteCameraYaml(const std::string& path, const CameraInfo& info) {
  const PinholeCamera& c = info.camera;
  char buf[2048];
  const Mat3& r = info.body_from_cam;
  std::snprintf(buf, sizeof buf,
                "%%YAML:1.0\n---\n"
                "image_width: %d\nimage_height: %d\n"
                "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                "   data: [ %.6f, 0., %.6f, 0., %.6f, %.6f, 0., 0., 1. ]\n"
                "distortion_model: radtan\n"
                "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
                "   data: [ %.8g, %.8g, %.8g, %.8g, %.8g ]\n"
                "R_body_from_cam: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                "   data: [ %.9g, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g ]\n",
                c.width, c.height, c.fx, c.cx, c.fy, c.cy, c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4],
                r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2), r(2, 0), r(2, 1), r(2, 2));
  WriteFileAtomic(path, buf);
}

// ---- frames.csv ------------------------------------------------------------
std::vector<FrameRecord> ReadFrames(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("frame_id"), c_t = t.Column("t_s"), c_img = t.Column("image"),
            c_lat = t.Column("gps_lat"), c_lon = t.Column("gps_lon"), c_h = t.Column("gps_height_m"),
            c_mag = t.Column("mag_yaw_deg"), c_agl = t.Column("agl_m");
  std::vector<FrameRecord> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    FrameRecord f;
    f.frame_id = t.Int(r, c_id);
    if (!out.empty() && f.frame_id <= out.back().frame_id)
      t.Fail(r, c_id, "frame_id " + std::to_string(f.frame_id) + " does not increase (previous " +
                          std::to_string(out.back().frame_id) + ")");
    f.t_s = t.Double(r, c_t);
    f.image = t.NonEmpty(r, c_img);
    if (f.image.find("..") != std::string::npos || f.image.front() == '/')
      t.Fail(r, c_img, "'" + f.image + "' must be a file name under images/");
    f.gps_lat_deg = t.OptionalDouble(r, c_lat);
    f.gps_lon_deg = t.OptionalDouble(r, c_lon);
    f.gps_height_m = t.OptionalDouble(r, c_h);
    if (f.gps_lat_deg.has_value() != f.gps_lon_deg.has_value())
      t.Fail(r, f.gps_lat_deg ? c_lon : c_lat, "gps_lat and gps_lon must both be given or both be empty");
    if (f.gps_lat_deg) CheckRange(t, r, c_lat, *f.gps_lat_deg, -90, 90);
    if (f.gps_lon_deg) CheckRange(t, r, c_lon, *f.gps_lon_deg, -180, 180);
    f.mag_yaw_deg = t.OptionalDouble(r, c_mag);
    if (f.mag_yaw_deg) CheckRange(t, r, c_mag, *f.mag_yaw_deg, -360, 360);
    f.agl_m = t.OptionalDouble(r, c_agl);
    out.push_back(std::move(f));
  }
  return out;
}

void WriteFrames(const std::string& path, const std::vector<FrameRecord>& rows) {
  CsvWriter w(path, {"frame_id", "t_s", "image", "gps_lat", "gps_lon", "gps_height_m", "mag_yaw_deg", "agl_m"});
  for (const auto& f : rows)
    w.Row({std::to_string(f.frame_id), FormatFixed(f.t_s, 4), f.image, FormatOptional(f.gps_lat_deg, 9),
           FormatOptional(f.gps_lon_deg, 9), FormatOptional(f.gps_height_m, 3), FormatOptional(f.mag_yaw_deg, 3),
           FormatOptional(f.agl_m, 3)});
  w.Close();
}

// ---- groundtruth/panoramas.csv ---------------------------------------------
std::vector<PanoramaTruth> ReadPanoramaTruth(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("pano_id"), c_e = t.Column("E"), c_n = t.Column("N"), c_u = t.Column("U");
  std::vector<PanoramaTruth> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    PanoramaTruth p;
    p.pano_id = t.NonEmpty(r, c_id);
    if (!IsValidPanoId(p.pano_id)) t.Fail(r, c_id, "'" + p.pano_id + "' is not a valid id ([A-Za-z0-9_-]+)");
    p.world_from_pano.position = Vec3(t.Double(r, c_e), t.Double(r, c_n), t.Double(r, c_u));
    p.world_from_pano.world_from_cam = ReadQuaternion(t, r);
    out.push_back(std::move(p));
  }
  return out;
}

void WritePanoramaTruth(const std::string& path, const std::vector<PanoramaTruth>& rows) {
  CsvWriter w(path, {"pano_id", "E", "N", "U", "qw", "qx", "qy", "qz"});
  for (const auto& p : rows) {
    std::vector<std::string> f = {p.pano_id, FormatFixed(p.world_from_pano.position.x(), 4),
                                  FormatFixed(p.world_from_pano.position.y(), 4),
                                  FormatFixed(p.world_from_pano.position.z(), 4)};
    for (auto& q : QuatFields(p.world_from_pano.world_from_cam)) f.push_back(q);
    w.Row(f);
  }
  w.Close();
}

// ---- groundtruth/flights/<id>.csv ------------------------------------------
std::vector<FrameTruth> ReadFrameTruth(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("frame_id"), c_t = t.Column("t_s"), c_e = t.Column("E"), c_n = t.Column("N"),
            c_u = t.Column("U"), c_yaw = t.Column("yaw_deg"), c_pitch = t.Column("pitch_deg"),
            c_roll = t.Column("roll_deg");
  std::vector<FrameTruth> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    FrameTruth f;
    f.frame_id = t.Int(r, c_id);
    if (!out.empty() && f.frame_id <= out.back().frame_id)
      t.Fail(r, c_id, "frame_id " + std::to_string(f.frame_id) + " does not increase");
    f.t_s = t.Double(r, c_t);
    f.world_from_cam.position = Vec3(t.Double(r, c_e), t.Double(r, c_n), t.Double(r, c_u));
    f.world_from_cam.world_from_cam = ReadQuaternion(t, r);
    f.body = {t.Double(r, c_yaw), t.Double(r, c_pitch), t.Double(r, c_roll)};
    out.push_back(std::move(f));
  }
  return out;
}

void WriteFrameTruth(const std::string& path, const std::vector<FrameTruth>& rows) {
  CsvWriter w(path, {"frame_id", "t_s", "E", "N", "U", "qw", "qx", "qy", "qz", "yaw_deg", "pitch_deg", "roll_deg"});
  for (const auto& f : rows) {
    std::vector<std::string> v = {std::to_string(f.frame_id), FormatFixed(f.t_s, 4),
                                  FormatFixed(f.world_from_cam.position.x(), 4),
                                  FormatFixed(f.world_from_cam.position.y(), 4),
                                  FormatFixed(f.world_from_cam.position.z(), 4)};
    for (auto& q : QuatFields(f.world_from_cam.world_from_cam)) v.push_back(q);
    v.push_back(FormatFixed(f.body.yaw_deg, 5));
    v.push_back(FormatFixed(f.body.pitch_deg, 5));
    v.push_back(FormatFixed(f.body.roll_deg, 5));
    w.Row(v);
  }
  w.Close();
}

// ---- groundtruth/changes.csv, groundtruth/changes/<id>.csv -------------------
std::vector<BuildingChangeTruth> ReadBuildingChanges(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("building_id"), c_change = t.Column("change"), c_scaffold = t.Column("scaffolding");
  std::vector<BuildingChangeTruth> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    BuildingChangeTruth b;
    b.building_id = static_cast<int>(t.Int(r, c_id));
    b.change = t.Text(r, c_change);
    if (b.change != "repainted" && b.change != "renovated" && b.change != "shop_front")
      t.Fail(r, c_change, "change '" + b.change + "' is none of repainted, renovated, shop_front");
    const long long sc = t.Int(r, c_scaffold);
    if (sc != 0 && sc != 1) t.Fail(r, c_scaffold, "scaffolding must be 0 or 1");
    b.scaffolding = sc == 1;
    out.push_back(std::move(b));
  }
  return out;
}

void WriteBuildingChanges(const std::string& path, const std::vector<BuildingChangeTruth>& rows) {
  CsvWriter w(path, {"building_id", "change", "scaffolding"});
  for (const auto& b : rows) w.Row({std::to_string(b.building_id), b.change, b.scaffolding ? "1" : "0"});
  w.Close();
}

std::vector<FrameViewTruth> ReadFrameViews(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("frame_id"), c_facade = t.Column("facade_share"), c_changed = t.Column("changed_share");
  std::vector<FrameViewTruth> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    FrameViewTruth f;
    f.frame_id = t.Int(r, c_id);
    f.facade_share = t.Double(r, c_facade);
    f.changed_share = t.Double(r, c_changed);
    if (!(f.facade_share >= 0 && f.facade_share <= 1)) t.Fail(r, c_facade, "must be in [0, 1]");
    if (!(f.changed_share >= 0 && f.changed_share <= 1)) t.Fail(r, c_changed, "must be in [0, 1]");
    out.push_back(f);
  }
  return out;
}

void WriteFrameViews(const std::string& path, const std::vector<FrameViewTruth>& rows) {
  CsvWriter w(path, {"frame_id", "facade_share", "changed_share"});
  for (const auto& f : rows)
    w.Row({std::to_string(f.frame_id), FormatFixed(f.facade_share, 4), FormatFixed(f.changed_share, 4)});
  w.Close();
}

// ---- poses.csv -------------------------------------------------------------
const char* ToString(PoseStatus s) { return kPoseStatusNames[static_cast<int>(s)]; }
const char* ToString(PoseSource s) { return kPoseSourceNames[static_cast<int>(s)]; }

std::string PosesHeader() {
  std::string h;
  for (const char* c : kPoseColumns) {
    if (!h.empty()) h += ',';
    h += c;
  }
  return h;
}

size_t FormatPoseRow(const PoseRecord& r, char* buf, size_t cap) {
  int n = 0;
  auto put = [&](const char* fmt, auto... args) {
    if (n < 0 || static_cast<size_t>(n) >= cap) {
      n = -1;
      return;
    }
    const int k = std::snprintf(buf + n, cap - n, fmt, args...);
    n = (k < 0 || static_cast<size_t>(n + k) >= cap) ? -1 : n + k;
  };
  put("%lld,%.4f,%s,%s", r.frame_id, r.t_s, ToString(r.status), ToString(r.source));
  if (r.has_pose) {
    Quat q(r.world_from_cam.world_from_cam);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1;
    const Vec3& p = r.world_from_cam.position;
    put(",%.4f,%.4f,%.4f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.4f", p.x(), p.y(), p.z(), q.w(), q.x(), q.y(), q.z(),
        r.lat_deg, r.lon_deg, r.yaw_deg);
    for (const auto& ij : kCovIndex) put(",%.6g", r.covariance(ij[0], ij[1]));
  } else {
    put(",,,,,,,,,,");
    put(",,,,,,,,,,");
  }
  put(",%d,%s,%.3f", r.inliers, r.cutout.c_str(), r.ms);
  return n < 0 ? 0 : static_cast<size_t>(n);
}

std::string FormatPoseRow(const PoseRecord& r) {
  char buf[1024];
  const size_t n = FormatPoseRow(r, buf, sizeof buf);
  return std::string(buf, n);
}

void WritePoses(const std::string& path, const std::vector<PoseRecord>& rows) {
  std::string s = PosesHeader() + "\n";
  for (const auto& r : rows) s += FormatPoseRow(r) + "\n";
  WriteFileAtomic(path, s);
}

std::vector<PoseRecord> ReadPoses(const std::string& path) {
  const CsvTable t = CsvTable::Read(path);
  int col[27];
  for (int i = 0; i < 27; ++i) col[i] = t.Column(kPoseColumns[i]);
  std::vector<PoseRecord> out;
  for (size_t r = 0; r < t.rows(); ++r) {
    PoseRecord p;
    p.frame_id = t.Int(r, col[0]);
    p.t_s = t.Double(r, col[1]);
    const std::string& st = t.NonEmpty(r, col[2]);
    bool found = false;
    for (int i = 0; i < 8; ++i)
      if (st == kPoseStatusNames[i]) {
        p.status = static_cast<PoseStatus>(i);
        found = true;
      }
    if (!found) t.Fail(r, col[2], "unknown status '" + st + "'");
    const std::string& src = t.Text(r, col[3]);
    found = false;
    for (int i = 0; i < 3; ++i)
      if (src == kPoseSourceNames[i]) {
        p.source = static_cast<PoseSource>(i);
        found = true;
      }
    if (!found) t.Fail(r, col[3], "unknown source '" + src + "'");
    p.has_pose = !t.Empty(r, col[4]);
    if (p.status == PoseStatus::kOk && !p.has_pose) t.Fail(r, col[4], "status ok needs a pose");
    if (p.has_pose) {
      p.world_from_cam.position = Vec3(t.Double(r, col[4]), t.Double(r, col[5]), t.Double(r, col[6]));
      p.world_from_cam.world_from_cam = ReadQuaternion(t, r);
      p.lat_deg = t.Double(r, col[11]);
      p.lon_deg = t.Double(r, col[12]);
      p.yaw_deg = t.Double(r, col[13]);
      for (int k = 0; k < 10; ++k) {
        const double v = t.Double(r, col[14 + k]);
        if (kCovIndex[k][0] == kCovIndex[k][1] && v < 0)
          t.Fail(r, col[14 + k], std::string(kPoseColumns[14 + k]) + " " + FormatDouble(v) + " is negative: a variance is >= 0");
        p.covariance(kCovIndex[k][0], kCovIndex[k][1]) = v;
        p.covariance(kCovIndex[k][1], kCovIndex[k][0]) = v;
      }
    }
    p.inliers = static_cast<int>(t.Int(r, col[24]));
    p.cutout = t.Text(r, col[25]);
    p.ms = t.Double(r, col[26]);
    out.push_back(std::move(p));
  }
  return out;
}

}  // namespace mavloc
