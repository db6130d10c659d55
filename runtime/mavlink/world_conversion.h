// The WGS84 -> world conversion of the link (runtime/mavlink/local_ned.h
// WorldConversion): the tile's own transform (common/geo_transform.h), so
// the runtime links no geodesy library. Outside the tile's extent the
// result is NaN in all components (callers check allFinite()).
#pragma once

#include <limits>

#include "common/geo_transform.h"
#include "runtime/mavlink/local_ned.h"

namespace mavloc::mavlink {

class TileWorldConversion : public WorldConversion {
 public:
  explicit TileWorldConversion(const TileGeoTransform& transform) : transform_(transform) {}
  Vec3 WorldFromWgs84(double lat_deg, double lon_deg, double height_m) const override {
    Vec3 world;
    if (!transform_.WorldFromWgs84(lat_deg, lon_deg, height_m, &world))
      return Vec3::Constant(std::numeric_limits<double>::quiet_NaN());
    return world;
  }

 private:
  const TileGeoTransform& transform_;
};

}  // namespace mavloc::mavlink
