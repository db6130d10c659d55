#include "builder/coordinate_map.h"

#include <cmath>
#include <filesystem>
#include <limits>
#include <vector>

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfDoubleAttribute.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfMatrixAttribute.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfStringAttribute.h>
#include <OpenEXR/ImfVecAttribute.h>
#include <unistd.h>

#include "common/error.h"

namespace mavloc {

Vec3 CoordinateMap::WorldPoint(int x, int y) const {
  const cv::Vec3f& p = enu.at<cv::Vec3f>(y, x);
  return origin + Vec3(p[0], p[1], p[2]);
}

cv::Mat CoordinateMap::ValidMask() const {
  cv::Mat mask(depth.size(), CV_8U);
  for (int y = 0; y < depth.rows; ++y) {
    const float* d = depth.ptr<float>(y);
    uint8_t* m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < depth.cols; ++x) m[x] = std::isfinite(d[x]) ? 255 : 0;
  }
  return mask;
}

double CoordinateMap::ValidFraction() const {
  if (depth.empty()) return 0;
  return cv::countNonZero(ValidMask()) / static_cast<double>(depth.total());
}

double PlaneDistance(const Mesh& mesh, int triangle, const Vec3& origin, const Vec3& unit_dir, double fallback_m) {
  if (triangle < 0 || static_cast<size_t>(triangle) >= mesh.triangles.size()) return fallback_m;
  const auto& t = mesh.triangles[static_cast<size_t>(triangle)];
  const Vec3& a = mesh.vertices[static_cast<size_t>(t[0])];
  const Vec3 n = (mesh.vertices[static_cast<size_t>(t[1])] - a).cross(mesh.vertices[static_cast<size_t>(t[2])] - a);
  const double denom = n.dot(unit_dir);
  if (std::abs(denom) < 1e-12 * n.norm()) return fallback_m;
  const double d = n.dot(a - origin) / denom;
  // A grazing ray can put the plane far from Embree's hit: keep Embree's then.
  return std::abs(d - fallback_m) < 0.01 + 1e-3 * fallback_m ? d : fallback_m;
}

CoordinateMap ComputeCoordinateMap(const RayCaster& caster, const Pose& world_from_cam, const PinholeCamera& camera,
                                   const Vec3& origin, const CoordinateMapOptions& options, const Mesh* mesh) {
  CoordinateMap map;
  map.origin = origin;
  map.world_from_cam = world_from_cam;
  map.camera = camera;
  map.enu.create(camera.height, camera.width, CV_32FC3);
  map.depth.create(camera.height, camera.width, CV_32F);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Mat3& r = world_from_cam.world_from_cam;
  const Vec3 optical_axis = r.col(2);
  std::vector<Ray> rays(static_cast<size_t>(camera.width));
  std::vector<RayHit> hits(rays.size());
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      Ray& ray = rays[static_cast<size_t>(u)];
      ray.origin = world_from_cam.position;
      ray.direction = (r * Vec3((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0)).normalized();
      ray.t_near_m = 0;
      ray.t_far_m = options.max_range_m;
    }
    caster.CastMany(rays.data(), rays.size(), hits.data());
    cv::Vec3f* e = map.enu.ptr<cv::Vec3f>(v);
    float* d = map.depth.ptr<float>(v);
    for (int u = 0; u < camera.width; ++u) {
      const RayHit& h = hits[static_cast<size_t>(u)];
      if (!h.hit) {
        e[u] = cv::Vec3f(nan, nan, nan);
        d[u] = nan;
        continue;
      }
      const Ray& ray = rays[static_cast<size_t>(u)];
      const double t = mesh ? PlaneDistance(*mesh, h.triangle, ray.origin, ray.direction, h.distance_m) : h.distance_m;
      const Vec3 rel = ray.origin - origin + t * ray.direction;
      e[u] = cv::Vec3f(static_cast<float>(rel.x()), static_cast<float>(rel.y()), static_cast<float>(rel.z()));
      d[u] = static_cast<float>(t * ray.direction.dot(optical_axis));
    }
  }
  return map;
}

bool CastPixel(const RayCaster& caster, const Pose& world_from_cam, const PinholeCamera& camera, const Vec2& pixel,
               double max_range_m, Vec3* world_point, double* depth_m, const Mesh* mesh) {
  const Mat3& r = world_from_cam.world_from_cam;
  const Vec3 dir =
      (r * Vec3((pixel.x() - camera.cx) / camera.fx, (pixel.y() - camera.cy) / camera.fy, 1.0)).normalized();
  const RayHit h = caster.Cast(world_from_cam.position, dir, 0, max_range_m);
  if (!h.hit) return false;
  const double t = mesh ? PlaneDistance(*mesh, h.triangle, world_from_cam.position, dir, h.distance_m) : h.distance_m;
  *world_point = world_from_cam.position + t * dir;
  *depth_m = t * dir.dot(r.col(2));
  return true;
}

namespace {
const char* kChannels[4] = {"E", "N", "U", "depth"};
}

void WriteCoordinateMapExr(const std::string& path, const CoordinateMap& map) {
  const int w = map.depth.cols, h = map.depth.rows;
  // Planar copies: EXR slices want a stride, and planar keeps the file's
  // channels independent of OpenCV's interleaving.
  std::vector<cv::Mat> planes;
  cv::split(map.enu, planes);
  planes.push_back(map.depth);
  for (cv::Mat& p : planes)
    if (!p.isContinuous()) p = p.clone();
  const std::string tmp = path + ".tmp-" + std::to_string(::getpid());
  try {
    Imf::Header header(w, h);
    header.compression() = Imf::ZIP_COMPRESSION;
    for (const char* c : kChannels) header.channels().insert(c, Imf::Channel(Imf::FLOAT));
    header.insert("mavloc_origin", Imf::V3dAttribute(Imath::V3d(map.origin.x(), map.origin.y(), map.origin.z())));
    const Vec3& c = map.world_from_cam.position;
    header.insert("mavloc_camera_position", Imf::V3dAttribute(Imath::V3d(c.x(), c.y(), c.z())));
    const Mat3& r = map.world_from_cam.world_from_cam;
    header.insert("mavloc_world_from_cam",
                  Imf::M33dAttribute(Imath::M33d(r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2), r(2, 0),
                                                 r(2, 1), r(2, 2))));
    header.insert("mavloc_fx", Imf::DoubleAttribute(map.camera.fx));
    header.insert("mavloc_fy", Imf::DoubleAttribute(map.camera.fy));
    header.insert("mavloc_cx", Imf::DoubleAttribute(map.camera.cx));
    header.insert("mavloc_cy", Imf::DoubleAttribute(map.camera.cy));
    header.insert("mavloc_cutout", Imf::StringAttribute(map.cutout_id));
    Imf::FrameBuffer fb;
    for (int i = 0; i < 4; ++i)
      fb.insert(kChannels[i], Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(planes[static_cast<size_t>(i)].ptr<float>()),
                                         sizeof(float), sizeof(float) * static_cast<size_t>(w)));
    {
      Imf::OutputFile file(tmp.c_str(), header);
      file.setFrameBuffer(fb);
      file.writePixels(h);
    }
    std::filesystem::rename(tmp, path);
  } catch (const std::exception& e) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw InputError(path, std::string("cannot write the coordinate map: ") + e.what());
  }
}

CoordinateMap ReadCoordinateMapExr(const std::string& path) {
  CoordinateMap map;
  try {
    Imf::InputFile file(path.c_str());
    const Imf::Header& header = file.header();
    const Imath::Box2i dw = header.dataWindow();
    const int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
    for (const char* c : kChannels)
      if (!header.channels().findChannel(c))
        throw InputError(path, std::string("not a mavloc coordinate map: no channel ") + c);
    const auto* origin = header.findTypedAttribute<Imf::V3dAttribute>("mavloc_origin");
    const auto* position = header.findTypedAttribute<Imf::V3dAttribute>("mavloc_camera_position");
    const auto* rotation = header.findTypedAttribute<Imf::M33dAttribute>("mavloc_world_from_cam");
    const auto* fx = header.findTypedAttribute<Imf::DoubleAttribute>("mavloc_fx");
    const auto* fy = header.findTypedAttribute<Imf::DoubleAttribute>("mavloc_fy");
    const auto* cx = header.findTypedAttribute<Imf::DoubleAttribute>("mavloc_cx");
    const auto* cy = header.findTypedAttribute<Imf::DoubleAttribute>("mavloc_cy");
    const auto* id = header.findTypedAttribute<Imf::StringAttribute>("mavloc_cutout");
    if (!origin || !position || !rotation || !fx || !fy || !cx || !cy || !id)
      throw InputError(path, "not a mavloc coordinate map: mavloc_* header attributes missing");
    map.origin = Vec3(origin->value().x, origin->value().y, origin->value().z);
    map.world_from_cam.position = Vec3(position->value().x, position->value().y, position->value().z);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) map.world_from_cam.world_from_cam(i, j) = rotation->value()[i][j];
    map.camera.width = w;
    map.camera.height = h;
    map.camera.fx = fx->value();
    map.camera.fy = fy->value();
    map.camera.cx = cx->value();
    map.camera.cy = cy->value();
    map.cutout_id = id->value();
    std::vector<cv::Mat> planes(4);
    Imf::FrameBuffer fb;
    for (int i = 0; i < 4; ++i) {
      planes[static_cast<size_t>(i)].create(h, w, CV_32F);
      char* base = reinterpret_cast<char*>(planes[static_cast<size_t>(i)].ptr<float>()) -
                   (static_cast<ptrdiff_t>(dw.min.x) + static_cast<ptrdiff_t>(dw.min.y) * w) *
                       static_cast<ptrdiff_t>(sizeof(float));
      fb.insert(kChannels[i], Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * static_cast<size_t>(w)));
    }
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    map.depth = planes[3];
    planes.pop_back();
    cv::merge(planes, map.enu);
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(path, std::string("cannot read the coordinate map: ") + e.what());
  }
  return map;
}

}  // namespace mavloc
