// Coordinate maps (issue 4, item 5): for every pixel of a cutout, the 3D
// point of the cadastral model it sees, by ray casting the model (Embree,
// builder/raycaster.h, re-centred on a double origin).
//
// Channels: E, N, U of the hit point as float32 RELATIVE to the tile origin
// (docs/design.md#world-coordinates: no float32 holds an absolute coordinate; float32 spacing at
// 1 km from the origin is 0.06 mm), and depth = the z of the point in the
// cutout's camera frame (metres along the optical axis, not the range). A
// pixel whose ray hits nothing within max_range_m (sky, or past the model's
// edge) is NaN in all four channels.
//
// Written as OpenEXR in the work directory for inspection (any EXR viewer
// shows the channels E, N, U, depth), lossless ZIP compression; the origin
// and the camera are header attributes: mavloc_origin (v3d, absolute E, N, U),
// mavloc_camera_position (v3d, absolute), mavloc_world_from_cam (m33d,
// row-major as Imath stores it, OpenCV camera axes), mavloc_fx/fy/cx/cy
// (double), mavloc_cutout (string).
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "builder/raycaster.h"
#include "common/camera.h"
#include "common/rotation.h"

namespace mavloc {

struct CoordinateMap {
  std::string cutout_id;
  Vec3 origin = Vec3::Zero();  // absolute E, N, U the channels are relative to
  Pose world_from_cam;         // the pose the map was cast with (absolute)
  PinholeCamera camera;        // undistorted pinhole of the cutout
  cv::Mat enu;                 // CV_32FC3: E, N, U relative to origin; NaN where invalid
  cv::Mat depth;               // CV_32F, metres along the optical axis; NaN where invalid

  bool Valid(int x, int y) const { return depth.at<float>(y, x) == depth.at<float>(y, x); }
  // Absolute world point of a valid pixel (double: origin + relative).
  Vec3 WorldPoint(int x, int y) const;
  // 8-bit mask, 255 where the pixel has a 3D point.
  cv::Mat ValidMask() const;
  // Share of valid pixels, 0..1.
  double ValidFraction() const;
};

struct CoordinateMapOptions {
  double max_range_m = 2000;  // farther hits count as invalid (model edge, far hills)
};

// Casts one ray per pixel centre (u, v) through K^-1 (u, v, 1); thread-safe
// (uses only the caster's const methods).
//
// mesh: the mesh the caster was built from, or null. Given, every hit is
// re-intersected in double with the plane of the hit triangle (double
// vertices): Embree intersects in float32, and where a ray meets the shared
// edge of two coplanar triangles, which of them Embree reports depends on
// its (multi-threaded, not reproducible) BVH build and the two float results
// differ in the last bits. In double both give the same point to ~1e-12 m,
// so the maps and everything built on them are reproducible bit for bit.
CoordinateMap ComputeCoordinateMap(const RayCaster& caster, const Pose& world_from_cam, const PinholeCamera& camera,
                                   const Vec3& origin, const CoordinateMapOptions& options = {},
                                   const Mesh* mesh = nullptr);

// The exact model point at a sub-pixel position (a keypoint), by its own ray;
// false if the ray hits nothing within max_range_m. depth_m: camera-frame z.
// mesh: as above.
bool CastPixel(const RayCaster& caster, const Pose& world_from_cam, const PinholeCamera& camera, const Vec2& pixel,
               double max_range_m, Vec3* world_point, double* depth_m, const Mesh* mesh = nullptr);

// Distance along origin + t * unit_dir to the plane of triangle `triangle`
// of mesh, in double; returns fallback_m if the ray is parallel to it.
double PlaneDistance(const Mesh& mesh, int triangle, const Vec3& origin, const Vec3& unit_dir, double fallback_m);

// Atomic (temp file + rename). Throws InputError on I/O failure.
void WriteCoordinateMapExr(const std::string& path, const CoordinateMap& map);
// Throws InputError if the file is not a mavloc coordinate map.
CoordinateMap ReadCoordinateMapExr(const std::string& path);

}  // namespace mavloc
