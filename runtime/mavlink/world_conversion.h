// The WGS84 -> world conversion of the link (runtime/mavlink/local_ned.h
// WorldConversion), taken from the runtime's geodesy. The one place to
// change when the runtime's conversion changes.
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
