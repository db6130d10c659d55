// Where the Swiss grids LV03 (EPSG:21781) and LV95 (EPSG:2056) are defined:
// EPSG's area of use of both (Switzerland and Liechtenstein) as a WGS84
// box. Outside it the projections still give numbers, but they mean
// nothing: geotags (common/dataset_io.h) and mavloc-geo refuse such points.
#pragma once

#include <cstdio>
#include <string>

namespace mavloc {

struct Wgs84Box {
  double min_lat_deg, max_lat_deg, min_lon_deg, max_lon_deg;

  bool ContainsLat(double lat_deg) const { return lat_deg >= min_lat_deg && lat_deg <= max_lat_deg; }
  bool ContainsLon(double lon_deg) const { return lon_deg >= min_lon_deg && lon_deg <= max_lon_deg; }
  // "outside the LV03/LV95 area (lat 45.82..47.81, lon 5.96..10.49 degrees)"
  std::string OutsideText() const {
    char text[128];
    std::snprintf(text, sizeof text, "outside the LV03/LV95 area (lat %.2f..%.2f, lon %.2f..%.2f degrees)",
                  min_lat_deg, max_lat_deg, min_lon_deg, max_lon_deg);
    return text;
  }
};

inline constexpr Wgs84Box kSwissGridArea{45.82, 47.81, 5.96, 10.49};

}  // namespace mavloc
