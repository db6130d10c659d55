// Geotags -> world poses of the panoramas (issue 4, item 2).
//
// The provider's geotag (WGS84 lat/lon, optional height, yaw/pitch/roll) is
// converted with the common geodesy into the dataset's world CRS (LV03 or
// LV95, as dataset.json says). Where height_m is empty the camera height is
// the ground under the camera plus camera_height_m (2.5 m by default: the
// roof-mounted camera of a street-level capture car, as in the seed data):
//   1. terrain.obj given: the terrain surface straight below (ray cast down);
//   2. else the cadastral model's ground: the base heights (lowest vertices)
//      of the nearest buildings, inverse-distance weighted. LOD2 buildings
//      stand on the ground, so their bases sample the terrain; a ray cast
//      down into the cadastral model would hit roofs where a geotag is off
//      by a few metres into a building.
// The geotag is inexact (seed: 3.7 m, 1.9 deg): builder/refine.h improves it.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "common/dataset_io.h"
#include "common/geodesy.h"

namespace mavloc {

// Ground height (U, world) under a horizontal position.
class GroundHeight {
 public:
  // terrain: null if the dataset has none. Both must outlive this object.
  GroundHeight(const RayCaster* terrain, const Mesh& cadastral);

  // Ground U at (e, n) and what it came from ("terrain" or "buildings"); empty
  // when neither covers the place (no terrain below, no building base within
  // max_building_distance_m).
  struct Sample {
    double height_m = 0;
    const char* source = "";
  };
  std::optional<Sample> At(double e, double n) const;

  double max_building_distance_m = 150;
  int buildings_used = 4;

 private:
  const RayCaster* terrain_;
  double terrain_top_m_ = 0;
  struct Base {
    std::vector<Vec2> points;  // base vertices (E, N)
    double height_m = 0;
  };
  std::vector<Base> bases_;
};

struct GeotagOptions {
  double camera_height_m = 2.5;  // above the ground, where height_m is empty
};

struct GeotagPose {
  Pose world_from_pano;          // Pose::world_from_cam holds world_from_pano (body frame)
  bool height_from_geotag = false;
  std::string height_source;     // "geotag", "terrain" or "buildings"
  double ground_m = 0;           // ground height used (when not from the geotag)
};

// Throws InputError(index_path, "panorama <id>: ...") if the position cannot be
// converted or no ground is known where the height is empty.
GeotagPose WorldPoseFromGeotag(const PanoramaGeotag& geotag, const Geodesy& geodesy, const GroundHeight& ground,
                               const GeotagOptions& options, const std::string& index_path);

}  // namespace mavloc
