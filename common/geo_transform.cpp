#include "common/geo_transform.h"

#include <cmath>

namespace mavloc {

bool GeoBox::Contains(const Vec3& p) const {
  for (int i = 0; i < 3; ++i)
    if (!(p[i] >= min[i] && p[i] <= max[i])) return false;  // also false for NaN
  return true;
}

std::array<double, kGeoPolynomialTerms> GeoPolynomial::Terms(const Vec3& t) {
  std::array<double, kGeoPolynomialTerms> terms{};
  for (int k = 0; k < kGeoPolynomialTerms; ++k) {
    double v = 1.0;
    for (int axis = 0; axis < 3; ++axis)
      for (int e = 0; e < kGeoPolynomialExponents[static_cast<size_t>(k)][static_cast<size_t>(axis)]; ++e) v *= t[axis];
    terms[static_cast<size_t>(k)] = v;
  }
  return terms;
}

Vec3 GeoPolynomial::Evaluate(const Vec3& input) const {
  const Vec3 t = (input - input_centre).cwiseQuotient(input_scale);
  const std::array<double, kGeoPolynomialTerms> terms = Terms(t);
  Vec3 sum = Vec3::Zero();
  for (int k = 0; k < kGeoPolynomialTerms; ++k)
    sum += terms[static_cast<size_t>(k)] * coefficients[static_cast<size_t>(k)];
  return output_offset + sum;
}

bool TileGeoTransform::WorldFromWgs84(double lat_deg, double lon_deg, double height_m, Vec3* world) const {
  const Vec3 llh(lat_deg, lon_deg, height_m);
  if (!wgs84_extent.Contains(llh)) return false;
  *world = world_from_wgs84.Evaluate(llh);
  return true;
}

bool TileGeoTransform::Wgs84FromWorld(const Vec3& world, Vec3* lat_lon_h) const {
  if (!world_extent.Contains(world)) return false;
  *lat_lon_h = wgs84_from_world.Evaluate(world);
  return true;
}

namespace {

std::string CheckPolynomial(const GeoPolynomial& p, const char* name) {
  if (!p.input_centre.allFinite() || !p.output_offset.allFinite()) return std::string(name) + ": non-finite centre or offset";
  for (int i = 0; i < 3; ++i)
    if (!(p.input_scale[i] > 0) || !std::isfinite(p.input_scale[i])) return std::string(name) + ": scales must be > 0";
  for (const Vec3& c : p.coefficients)
    if (!c.allFinite()) return std::string(name) + ": non-finite coefficient";
  return {};
}

std::string CheckBox(const GeoBox& b, const char* name) {
  if (!b.min.allFinite() || !b.max.allFinite()) return std::string(name) + ": non-finite bounds";
  for (int i = 0; i < 3; ++i)
    if (!(b.min[i] < b.max[i])) return std::string(name) + ": empty (min >= max)";
  return {};
}

}  // namespace

std::string CheckGeoTransform(const TileGeoTransform& t) {
  for (const std::string& why : {CheckPolynomial(t.world_from_wgs84, "world_from_wgs84"),
                                 CheckPolynomial(t.wgs84_from_world, "wgs84_from_world"),
                                 CheckBox(t.wgs84_extent, "wgs84_extent"), CheckBox(t.world_extent, "world_extent")})
    if (!why.empty()) return why;
  if (t.wgs84_extent.min.x() < -90 || t.wgs84_extent.max.x() > 90) return "wgs84_extent: latitude beyond +-90 deg";
  if (!(t.max_residual_m >= 0 && t.max_residual_m < 1.0)) return "max_residual_m must be in [0, 1) m";
  if (!std::isfinite(t.default_height_m)) return "default_height_m is not finite";
  return {};
}

}  // namespace mavloc
