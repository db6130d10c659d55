// WGS84 -> world through PROJ (common/geodesy.h) for the MAVLink link's
// WorldConversion, anywhere in the CRS: for tests and benchmarks that need
// places farther apart than one tile. The runtime uses the tile's transform
// (runtime/mavlink/world_conversion.h).
#pragma once

#include "common/geodesy.h"
#include "runtime/mavlink/local_ned.h"

namespace mavloc::mavlink {

class GeodesyWorldConversion : public WorldConversion {
 public:
  explicit GeodesyWorldConversion(const Geodesy& geodesy) : geodesy_(geodesy) {}
  Vec3 WorldFromWgs84(double lat_deg, double lon_deg, double height_m) const override {
    return geodesy_.WorldFromWgs84(lat_deg, lon_deg, height_m);
  }

 private:
  const Geodesy& geodesy_;
};

}  // namespace mavloc::mavlink
