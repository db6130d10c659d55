// Ray casting against a triangle mesh with Embree 3: the one ray caster of the
// project (the builder's outline rendering and per-pixel coordinate maps, the
// synthetic world's renderer).
//
// Precision: Embree stores float32 vertices, and float32 cannot hold E ~ 683000
// to better than 6 cm (docs/design.md#world-coordinates), so the mesh is
// re-centred on a double local origin; rays are given and hits returned in
// world coordinates (doubles), the subtraction happens here in double.
//
// Thread safety: after construction every const method may be called from any
// number of threads at once (Embree's committed scenes are read-only).
#pragma once

#include <cstddef>
#include <limits>
#include <memory>

#include "builder/mesh.h"
#include "common/rotation.h"

namespace mavloc {

struct RayHit {
  bool hit = false;
  double distance_m = 0;  // along the (normalised) direction
  int triangle = -1;      // index into the mesh's triangles
  float u = 0, v = 0;     // barycentrics of vertices 1 and 2 of the triangle
  Vec3 normal = Vec3::Zero();  // unit geometric normal, (v1-v0) x (v2-v0) direction, world frame
  Vec3 Point(const Vec3& origin, const Vec3& unit_dir) const { return origin + distance_m * unit_dir; }
};

struct Ray {
  Vec3 origin = Vec3::Zero();     // world
  Vec3 direction = Vec3::UnitY();  // need not be unit: it is normalised
  double t_near_m = 0;
  double t_far_m = std::numeric_limits<double>::infinity();
};

class RayCaster {
 public:
  // Builds the BVH. local_origin: the double origin the float32 vertices are
  // relative to; by default the centre of the mesh bounds. The mesh is
  // copied; it need not outlive the caster.
  explicit RayCaster(const Mesh& mesh);
  RayCaster(const Mesh& mesh, const Vec3& local_origin);
  ~RayCaster();
  RayCaster(const RayCaster&) = delete;
  RayCaster& operator=(const RayCaster&) = delete;

  const Vec3& local_origin() const { return origin_; }
  size_t NumTriangles() const { return num_triangles_; }

  // Nearest hit along origin + t * dir, t in [t_near, t_far] (metres, dir normalised).
  RayHit Cast(const Vec3& origin, const Vec3& direction, double t_near_m = 0,
              double t_far_m = std::numeric_limits<double>::infinity()) const;
  RayHit Cast(const Ray& ray) const { return Cast(ray.origin, ray.direction, ray.t_near_m, ray.t_far_m); }
  // True if anything lies on the segment (shadow / visibility rays; cheaper than Cast).
  bool Occluded(const Vec3& origin, const Vec3& direction, double t_near_m = 0,
                double t_far_m = std::numeric_limits<double>::infinity()) const;

  // Many rays at once (packets of 16 inside): hits[i] for rays[i].
  void CastMany(const Ray* rays, size_t count, RayHit* hits) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  Vec3 origin_;
  size_t num_triangles_ = 0;
  void Build(const Mesh& mesh);
};

}  // namespace mavloc
