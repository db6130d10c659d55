#include "builder/raycaster.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace mavloc {

struct RayCaster::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<Vec3> normals;  // per triangle, world (double) geometry
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

RayCaster::RayCaster(const Mesh& mesh) : impl_(std::make_unique<Impl>()) {
  Vec3 lo, hi;
  mesh.Bounds(&lo, &hi);
  // Round the origin to whole metres so that it prints and compares cleanly.
  origin_ = ((lo + hi) * 0.5).array().round().matrix();
  Build(mesh);
}

RayCaster::RayCaster(const Mesh& mesh, const Vec3& local_origin) : impl_(std::make_unique<Impl>()), origin_(local_origin) {
  Build(mesh);
}

RayCaster::~RayCaster() = default;

void RayCaster::Build(const Mesh& mesh) {
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) throw std::runtime_error("RayCaster: cannot create an Embree device");
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_HIGH);
  num_triangles_ = mesh.triangles.size();
  impl_->normals.resize(num_triangles_);
  for (size_t t = 0; t < num_triangles_; ++t) impl_->normals[t] = mesh.TriangleNormal(t);
  if (num_triangles_ > 0) {
    RTCGeometry geom = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                          3 * sizeof(float), mesh.vertices.size()));
    for (size_t i = 0; i < mesh.vertices.size(); ++i) {
      const Vec3 p = mesh.vertices[i] - origin_;
      v[3 * i + 0] = static_cast<float>(p.x());
      v[3 * i + 1] = static_cast<float>(p.y());
      v[3 * i + 2] = static_cast<float>(p.z());
    }
    auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                               3 * sizeof(unsigned), num_triangles_));
    for (size_t t = 0; t < num_triangles_; ++t)
      for (int k = 0; k < 3; ++k) idx[3 * t + k] = static_cast<unsigned>(mesh.triangles[t][k]);
    rtcCommitGeometry(geom);
    rtcAttachGeometry(impl_->scene, geom);
    rtcReleaseGeometry(geom);
  }
  rtcCommitScene(impl_->scene);
  const RTCError err = rtcGetDeviceError(impl_->device);
  if (err != RTC_ERROR_NONE) throw std::runtime_error("RayCaster: Embree error " + std::to_string(err));
}

namespace {

void FillRay(const Vec3& local_origin, const Vec3& dir, double t_near, double t_far, RTCRay* r) {
  r->org_x = static_cast<float>(local_origin.x());
  r->org_y = static_cast<float>(local_origin.y());
  r->org_z = static_cast<float>(local_origin.z());
  r->dir_x = static_cast<float>(dir.x());
  r->dir_y = static_cast<float>(dir.y());
  r->dir_z = static_cast<float>(dir.z());
  r->tnear = static_cast<float>(std::max(0.0, t_near));
  r->tfar = std::isfinite(t_far) ? static_cast<float>(t_far) : std::numeric_limits<float>::infinity();
  r->time = 0;
  r->mask = 0xFFFFFFFFu;
  r->id = 0;
  r->flags = 0;
}

}  // namespace

RayHit RayCaster::Cast(const Vec3& origin, const Vec3& direction, double t_near_m, double t_far_m) const {
  RayHit out;
  const double len = direction.norm();
  if (!(len > 0) || num_triangles_ == 0) return out;
  const Vec3 dir = direction / len;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  FillRay(origin - origin_, dir, t_near_m, t_far_m, &rh.ray);
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return out;
  out.hit = true;
  out.distance_m = rh.ray.tfar;
  out.triangle = static_cast<int>(rh.hit.primID);
  out.u = rh.hit.u;
  out.v = rh.hit.v;
  out.normal = impl_->normals[out.triangle];
  return out;
}

bool RayCaster::Occluded(const Vec3& origin, const Vec3& direction, double t_near_m, double t_far_m) const {
  const double len = direction.norm();
  if (!(len > 0) || num_triangles_ == 0) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay r;
  FillRay(origin - origin_, direction / len, t_near_m, t_far_m, &r);
  rtcOccluded1(impl_->scene, &ctx, &r);
  return r.tfar < 0;  // Embree sets tfar = -inf on occlusion
}

void RayCaster::CastMany(const Ray* rays, size_t count, RayHit* hits) const {
  if (num_triangles_ == 0) {
    for (size_t i = 0; i < count; ++i) hits[i] = RayHit();
    return;
  }
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(64) RTCRayHit16 packet;
  alignas(64) int valid[16];
  for (size_t start = 0; start < count; start += 16) {
    const size_t n = std::min<size_t>(16, count - start);
    for (size_t k = 0; k < 16; ++k) {
      valid[k] = 0;
      if (k >= n) continue;
      const Ray& ray = rays[start + k];
      const double len = ray.direction.norm();
      if (!(len > 0)) continue;
      const Vec3 o = ray.origin - origin_;
      const Vec3 d = ray.direction / len;
      packet.ray.org_x[k] = static_cast<float>(o.x());
      packet.ray.org_y[k] = static_cast<float>(o.y());
      packet.ray.org_z[k] = static_cast<float>(o.z());
      packet.ray.dir_x[k] = static_cast<float>(d.x());
      packet.ray.dir_y[k] = static_cast<float>(d.y());
      packet.ray.dir_z[k] = static_cast<float>(d.z());
      packet.ray.tnear[k] = static_cast<float>(std::max(0.0, ray.t_near_m));
      packet.ray.tfar[k] =
          std::isfinite(ray.t_far_m) ? static_cast<float>(ray.t_far_m) : std::numeric_limits<float>::infinity();
      packet.ray.time[k] = 0;
      packet.ray.mask[k] = 0xFFFFFFFFu;
      packet.ray.id[k] = static_cast<unsigned>(k);
      packet.ray.flags[k] = 0;
      packet.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      packet.hit.primID[k] = RTC_INVALID_GEOMETRY_ID;
      valid[k] = -1;
    }
    rtcIntersect16(valid, impl_->scene, &ctx, &packet);
    for (size_t k = 0; k < n; ++k) {
      RayHit& h = hits[start + k];
      h = RayHit();
      if (!valid[k] || packet.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID) continue;
      h.hit = true;
      h.distance_m = packet.ray.tfar[k];
      h.triangle = static_cast<int>(packet.hit.primID[k]);
      h.u = packet.hit.u[k];
      h.v = packet.hit.v[k];
      h.normal = impl_->normals[h.triangle];
    }
  }
}

}  // namespace mavloc
