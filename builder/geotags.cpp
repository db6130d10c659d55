#include "builder/geotags.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "common/error.h"

namespace mavloc {

GroundHeight::GroundHeight(const RayCaster* terrain, const Mesh& cadastral) : terrain_(terrain) {
  if (terrain_) terrain_top_m_ = terrain_->local_origin().z() + 2000.0;  // above any city terrain
  // Per building (object id): its lowest height and the vertices there.
  int max_object = -1;
  for (int o : cadastral.object) max_object = std::max(max_object, o);
  std::vector<double> lowest(static_cast<size_t>(max_object + 1), std::numeric_limits<double>::infinity());
  for (size_t t = 0; t < cadastral.triangles.size(); ++t) {
    const int o = cadastral.object.empty() ? 0 : cadastral.object[t];
    for (int i : cadastral.triangles[t]) lowest[static_cast<size_t>(std::max(o, 0))] =
        std::min(lowest[static_cast<size_t>(std::max(o, 0))], cadastral.vertices[static_cast<size_t>(i)].z());
  }
  bases_.resize(lowest.size());
  for (size_t t = 0; t < cadastral.triangles.size(); ++t) {
    const size_t o = static_cast<size_t>(std::max(cadastral.object.empty() ? 0 : cadastral.object[t], 0));
    for (int i : cadastral.triangles[t]) {
      const Vec3& p = cadastral.vertices[static_cast<size_t>(i)];
      // Within 0.3 m of the lowest point: a base vertex (a building on a slope
      // has its base at several heights; its lowest part is what touches the
      // ground on the downhill side, a fair estimate for the street there).
      if (p.z() <= lowest[o] + 0.3) bases_[o].points.emplace_back(p.x(), p.y());
    }
    bases_[o].height_m = lowest[o];
  }
  bases_.erase(std::remove_if(bases_.begin(), bases_.end(), [](const Base& b) { return b.points.empty(); }),
               bases_.end());
  for (Base& b : bases_) {
    std::sort(b.points.begin(), b.points.end(), [](const Vec2& a, const Vec2& c) {
      return a.x() < c.x() || (a.x() == c.x() && a.y() < c.y());
    });
    b.points.erase(std::unique(b.points.begin(), b.points.end()), b.points.end());
  }
}

std::optional<GroundHeight::Sample> GroundHeight::At(double e, double n) const {
  if (terrain_) {
    const RayHit hit = terrain_->Cast(Vec3(e, n, terrain_top_m_), Vec3(0, 0, -1));
    if (hit.hit) return Sample{terrain_top_m_ - hit.distance_m, "terrain"};
  }
  // Nearest buildings by the distance to their nearest base vertex.
  std::vector<std::pair<double, double>> near;  // (distance, base height)
  const Vec2 q(e, n);
  for (const Base& b : bases_) {
    double best = std::numeric_limits<double>::infinity();
    for (const Vec2& p : b.points) best = std::min(best, (p - q).squaredNorm());
    best = std::sqrt(best);
    if (best <= max_building_distance_m) near.emplace_back(best, b.height_m);
  }
  if (near.empty()) return std::nullopt;
  std::sort(near.begin(), near.end());
  if (near.size() > static_cast<size_t>(buildings_used)) near.resize(static_cast<size_t>(buildings_used));
  double sum_w = 0, sum = 0;
  for (const auto& [d, h] : near) {
    const double w = 1.0 / std::max(d, 1.0);
    sum_w += w;
    sum += w * h;
  }
  return Sample{sum / sum_w, "buildings"};
}

GeotagPose WorldPoseFromGeotag(const PanoramaGeotag& geotag, const Geodesy& geodesy, const GroundHeight& ground,
                               const GeotagOptions& options, const std::string& index_path) {
  const std::string who = "panorama " + geotag.pano_id + ": ";
  GeotagPose out;
  out.world_from_pano.world_from_cam = WorldFromBody(geotag.orientation);
  if (geotag.height_m) {
    out.world_from_pano.position = geodesy.WorldFromWgs84(geotag.lat_deg, geotag.lon_deg, *geotag.height_m);
    out.height_from_geotag = true;
    out.height_source = "geotag";
  } else {
    // Horizontal position first (the height changes E, N by ~1 cm per 650 m),
    // then again with the height found.
    Vec3 p = geodesy.WorldFromWgs84(geotag.lat_deg, geotag.lon_deg, 0.0);
    if (!p.allFinite()) throw InputError(index_path, who + "geotag cannot be converted to " + geodesy.world_crs());
    const auto g = ground.At(p.x(), p.y());
    if (!g)
      throw InputError(index_path, who + "height_m is empty and no terrain or building lies under the camera");
    const double height_m = g->height_m + options.camera_height_m;
    p = geodesy.WorldFromWgs84(geotag.lat_deg, geotag.lon_deg, height_m);
    p.z() = height_m;
    out.world_from_pano.position = p;
    out.ground_m = g->height_m;
    out.height_source = g->source;
  }
  if (!out.world_from_pano.position.allFinite())
    throw InputError(index_path, who + "geotag cannot be converted to " + geodesy.world_crs());
  return out;
}

}  // namespace mavloc
