// Fits the WGS84 <-> world polynomials of a tile (common/geo_transform.h)
// with PROJ through common/geodesy.h, and checks them against PROJ. Used by
// the tile writer at build time; part of mavloc_geodesy, never of the
// runtime.
#pragma once

#include <cstdint>

#include "common/geo_transform.h"
#include "common/geodesy.h"

namespace mavloc {

struct GeoFitOptions {
  int grid_per_axis = 13;      // fit points per horizontal axis of each box
  int height_levels = 5;       // fit points along the height
  int check_points = 2000;     // random points (seeded) the residual is measured on, besides the fit points
  uint64_t seed = 1;
  double max_residual_m = 1e-3;  // a larger disagreement with PROJ anywhere in the extent refuses the fit
};

// Fits both directions over world_extent (absolute E, N, U; the height
// range is the ellipsoidal heights the map is valid for) and over the
// lat/lon box that covers it, measures the largest disagreement with PROJ
// on the fit points and on random points of both boxes, and stores it.
// Throws InputError(geodesy's CRS, ...) if it exceeds max_residual_m or the
// extent is empty or not finite.
TileGeoTransform FitTileGeoTransform(const Geodesy& geodesy, const GeoBox& world_extent, double default_height_m,
                                     const GeoFitOptions& options = {});

// Horizontal distance in metres between two nearby WGS84 points (lat_deg,
// lon_deg, h), from the ellipsoid's radii of curvature at the first one; the
// height difference is added in quadrature.
double Wgs84DistanceM(const Vec3& a, const Vec3& b);

}  // namespace mavloc
