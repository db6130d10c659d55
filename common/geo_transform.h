// The WGS84 <-> world map of one tile, without PROJ: two polynomials that
// the builder fits to PROJ over the tile's extent plus a margin
// (common/geo_transform_fit.h), checks against PROJ and stores in the tile
// (schemas/tile.fbs, GeoTransform). The runtime converts GPS fixes and
// reports lat/lon with them, so it links neither PROJ nor GeographicLib.
//
// Each polynomial maps normalised input t = (x - centre) / scale (every
// component of t in [-1, 1] over the fitted box) to
//   output = offset + sum_k coefficient_k * t0^a_k t1^b_k t2^c_k
// with the exponents (a_k, b_k, c_k) of kGeoPolynomialExponents: every
// horizontal monomial up to degree 4 and, for the height, which enters the
// datum shift only weakly (~1 cm per 650 m), h, h t0, h t1 and h^2. Over a
// few kilometres the map's curvature beyond degree 4 is far below a
// micrometre; the builder refuses a fit whose residual exceeds 1 mm.
//
// Outside its extent a polynomial is not a map: both directions refuse a
// point outside the box they were fitted on (false, output untouched).
// No call allocates; everything is plain values.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "common/rotation.h"

namespace mavloc {

inline constexpr int kGeoPolynomialTerms = 19;
inline constexpr std::array<std::array<uint8_t, 3>, kGeoPolynomialTerms> kGeoPolynomialExponents = {{
    {0, 0, 0},                                      // constant
    {1, 0, 0}, {0, 1, 0},                           // degree 1
    {2, 0, 0}, {1, 1, 0}, {0, 2, 0},                // degree 2
    {3, 0, 0}, {2, 1, 0}, {1, 2, 0}, {0, 3, 0},     // degree 3
    {4, 0, 0}, {3, 1, 0}, {2, 2, 0}, {1, 3, 0}, {0, 4, 0},  // degree 4
    {0, 0, 1}, {1, 0, 1}, {0, 1, 1}, {0, 0, 2},     // height
}};

// An axis-aligned box in the input space of a polynomial.
struct GeoBox {
  Vec3 min = Vec3::Zero();
  Vec3 max = Vec3::Zero();
  bool Contains(const Vec3& p) const;  // inclusive; false for non-finite p
};

struct GeoPolynomial {
  GeoPolynomial() { coefficients.fill(Vec3::Zero()); }  // Eigen leaves a default Vec3 uninitialised

  Vec3 input_centre = Vec3::Zero();
  Vec3 input_scale = Vec3::Ones();  // > 0
  Vec3 output_offset = Vec3::Zero();
  std::array<Vec3, kGeoPolynomialTerms> coefficients;

  Vec3 Evaluate(const Vec3& input) const;
  // The value of every term at a normalised input (the fit's design row).
  static std::array<double, kGeoPolynomialTerms> Terms(const Vec3& normalised);
};

struct TileGeoTransform {
  // (lat_deg, lon_deg, height_m) -> (E, N, U), absolute world coordinates.
  GeoPolynomial world_from_wgs84;
  // (E, N, U) -> (lat_deg, lon_deg, height_m).
  GeoPolynomial wgs84_from_world;
  GeoBox wgs84_extent;   // (lat_deg, lon_deg, height_m) where world_from_wgs84 holds
  GeoBox world_extent;   // (E, N, U) where wgs84_from_world holds
  double max_residual_m = 0;     // largest disagreement with PROJ the builder measured, either direction
  double default_height_m = 0;   // ellipsoidal height taken for a GPS fix without one

  // False (and *world untouched) if the point lies outside wgs84_extent.
  bool WorldFromWgs84(double lat_deg, double lon_deg, double height_m, Vec3* world) const;
  // False (and *lat_lon_h untouched) if the point lies outside world_extent.
  bool Wgs84FromWorld(const Vec3& world, Vec3* lat_lon_h) const;
};

// Empty if the transform is well formed (finite values, positive scales,
// non-empty boxes, a residual in [0, 1 m)), else the reason. The writer
// and the reader both check it.
std::string CheckGeoTransform(const TileGeoTransform& transform);

}  // namespace mavloc
