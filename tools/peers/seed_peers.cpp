#include "tools/peers/seed_peers.h"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <cmath>
#include <fstream>
#include <numeric>
#include <sstream>

#include "common/csv.h"
#include "common/error.h"
#include "common/pose_covariance.h"

namespace mavloc::seed {

bool IsRegularCutoutId(std::string_view cutout_id, std::string_view pano_id) {
  // "<pano>_y045_p20": the pano id, then "_y" and a digit.
  if (cutout_id.size() < pano_id.size() + 3 || cutout_id.substr(0, pano_id.size()) != pano_id) return false;
  const std::string_view rest = cutout_id.substr(pano_id.size());
  return rest[0] == '_' && rest[1] == 'y' && rest[2] >= '0' && rest[2] <= '9' &&
         rest.find("_p") != std::string_view::npos;
}

std::vector<size_t> RegularCutouts(const TileReader& tile) {
  std::vector<size_t> out;
  for (size_t i = 0; i < tile.num_cutouts(); ++i) {
    const TileCutoutView c = tile.cutout(i);
    if (IsRegularCutoutId(c.id, tile.panorama(c.panorama).id)) out.push_back(i);
  }
  return out;
}

std::vector<size_t> NearestRegularCutouts(const TileReader& tile, double e, double n, size_t k) {
  std::vector<size_t> regular = RegularCutouts(tile);
  const Vec3 origin = tile.origin();
  std::vector<double> dist(tile.num_cutouts(), 0.0);
  for (size_t i : regular) {
    const Vec3 p = tile.cutout_position_rel(i) + origin;
    dist[i] = std::hypot(p.x() - e, p.y() - n);
  }
  std::stable_sort(regular.begin(), regular.end(), [&](size_t a, size_t b) { return dist[a] < dist[b]; });
  if (regular.size() > k) regular.resize(k);
  return regular;
}

bool WorldPointAtPixel(const CoordinateMap& map, const cv::Point2f& pixel, Vec3* world_point) {
  if (!(std::isfinite(pixel.x) && std::isfinite(pixel.y))) return false;
  const int x = static_cast<int>(std::lround(pixel.x));
  const int y = static_cast<int>(std::lround(pixel.y));
  if (x < 0 || y < 0 || x >= map.depth.cols || y >= map.depth.rows) return false;
  if (!map.Valid(x, y)) return false;
  *world_point = map.WorldPoint(x, y);
  return true;
}

void SetPose(const Pose& world_from_cam, const Geodesy& geodesy, const Mat3& body_from_cam, PoseRecord* record) {
  record->has_pose = true;
  record->world_from_cam = world_from_cam;
  const Vec3 llh = geodesy.Wgs84FromWorld(world_from_cam.position);
  record->lat_deg = llh.x();
  record->lon_deg = llh.y();
  record->yaw_deg = BodyYawDeg(world_from_cam.world_from_cam, body_from_cam);
}

ColmapCamera ColmapCameraFromPinhole(int camera_id, const PinholeCamera& camera) {
  ColmapCamera c;
  c.camera_id = camera_id;
  c.width = camera.width;
  c.height = camera.height;
  c.fx = camera.fx;
  c.fy = camera.fy;
  c.cx = camera.cx + 0.5;  // COLMAP: centre of the top-left pixel at (0.5, 0.5)
  c.cy = camera.cy + 0.5;
  return c;
}

namespace {
std::string Num(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}
}  // namespace

std::string ColmapCameraParams(const ColmapCamera& c) {
  return Num(c.fx) + "," + Num(c.fy) + "," + Num(c.cx) + "," + Num(c.cy);
}

ColmapImage ColmapImageFromPose(int image_id, int camera_id, const std::string& name, const Pose& world_from_cam,
                                const Vec3& origin) {
  ColmapImage im;
  im.image_id = image_id;
  im.camera_id = camera_id;
  im.name = name;
  const Mat3 cam_from_world = world_from_cam.world_from_cam.transpose();
  im.cam_from_world = Quat(cam_from_world).normalized();
  if (im.cam_from_world.w() < 0) im.cam_from_world.coeffs() *= -1;
  im.t_cam_from_world = -cam_from_world * (world_from_cam.position - origin);
  return im;
}

Pose PoseFromColmapImage(const ColmapImage& image, const Vec3& origin) {
  Pose p;
  const Mat3 cam_from_world = image.cam_from_world.normalized().toRotationMatrix();
  p.world_from_cam = cam_from_world.transpose();
  p.position = origin - cam_from_world.transpose() * image.t_cam_from_world;
  return p;
}

void WriteColmapCameras(const std::string& path, const std::vector<ColmapCamera>& cameras) {
  std::string text =
      "# Camera list with one line of data per camera:\n"
      "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      "# Number of cameras: " + std::to_string(cameras.size()) + "\n";
  for (const ColmapCamera& c : cameras)
    text += std::to_string(c.camera_id) + " PINHOLE " + std::to_string(c.width) + " " + std::to_string(c.height) +
            " " + Num(c.fx) + " " + Num(c.fy) + " " + Num(c.cx) + " " + Num(c.cy) + "\n";
  WriteFileAtomic(path, text);
}

void WriteColmapImages(const std::string& path, const std::vector<ColmapImage>& images) {
  std::string text =
      "# Image list with two lines of data per image:\n"
      "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
      "# Number of images: " + std::to_string(images.size()) + "\n";
  for (const ColmapImage& im : images) {
    const Quat& q = im.cam_from_world;
    const Vec3& t = im.t_cam_from_world;
    text += std::to_string(im.image_id) + " " + Num(q.w()) + " " + Num(q.x()) + " " + Num(q.y()) + " " + Num(q.z()) +
            " " + Num(t.x()) + " " + Num(t.y()) + " " + Num(t.z()) + " " + std::to_string(im.camera_id) + " " +
            im.name + "\n\n";  // no 2D points: COLMAP fills them from its database
  }
  WriteFileAtomic(path, text);
}

void WriteEmptyColmapPoints(const std::string& path) {
  WriteFileAtomic(path,
                  "# 3D point list with one line of data per point:\n"
                  "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
                  "# Number of points: 0, mean track length: 0\n");
}

std::vector<float> FloatsFromHexBlob(const std::string& hex, const std::string& path, int line) {
  if (hex.size() % 8 != 0) throw InputError(path, line, 0, "blob is not a whole number of float32 values");
  auto nibble = [&](char c) -> uint32_t {
    if (c >= '0' && c <= '9') return static_cast<uint32_t>(c - '0');
    if (c >= 'A' && c <= 'F') return static_cast<uint32_t>(c - 'A' + 10);
    if (c >= 'a' && c <= 'f') return static_cast<uint32_t>(c - 'a' + 10);
    throw InputError(path, line, 0, "not a hex digit in the blob");
  };
  std::vector<float> out(hex.size() / 8);
  for (size_t i = 0; i < out.size(); ++i) {
    uint32_t bits = 0;
    for (int b = 0; b < 4; ++b)  // bytes in memory order, least significant first
      bits |= (nibble(hex[i * 8 + 2 * b]) << 4 | nibble(hex[i * 8 + 2 * b + 1])) << (8 * b);
    std::memcpy(&out[i], &bits, sizeof bits);
  }
  return out;
}

std::vector<ColmapImage> ReadColmapImages(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "cannot open the COLMAP images.txt");
  std::vector<ColmapImage> out;
  std::string line;
  int line_no = 0;
  bool expect_points = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!expect_points && (line.empty() || line[0] == '#')) continue;
    if (expect_points) {
      // X Y POINT3D_ID triples; count those with a 3D point.
      std::istringstream s(line);
      double x = 0, y = 0;
      long long id = 0;
      int with_point = 0;
      while (s >> x >> y >> id)
        if (id != -1) ++with_point;
      out.back().num_points3d = with_point;
      expect_points = false;
      continue;
    }
    std::istringstream s(line);
    ColmapImage im;
    double qw, qx, qy, qz, tx, ty, tz;
    if (!(s >> im.image_id >> qw >> qx >> qy >> qz >> tx >> ty >> tz >> im.camera_id >> im.name))
      throw InputError(path, line_no, 0, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME");
    if (!(std::isfinite(qw) && std::isfinite(qx) && std::isfinite(qy) && std::isfinite(qz) && std::isfinite(tx) &&
          std::isfinite(ty) && std::isfinite(tz)) ||
        qw * qw + qx * qx + qy * qy + qz * qz < 1e-12)
      throw InputError(path, line_no, 0, "non-finite or zero pose");
    im.cam_from_world = Quat(qw, qx, qy, qz).normalized();
    im.t_cam_from_world = Vec3(tx, ty, tz);
    out.push_back(im);
    expect_points = true;
  }
  return out;
}

}  // namespace mavloc::seed
