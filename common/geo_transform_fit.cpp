#include "common/geo_transform_fit.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/QR>

#include "common/error.h"
#include "common/random.h"

namespace mavloc {
namespace {

// A point of a box at fractions f (each in [0, 1]) of its axes.
Vec3 AtFractions(const GeoBox& box, const Vec3& f) { return box.min + (box.max - box.min).cwiseProduct(f); }

// Grid of fit points over a box: grid x grid horizontally, levels heights.
std::vector<Vec3> FitGrid(const GeoBox& box, int grid, int levels) {
  std::vector<Vec3> points;
  points.reserve(static_cast<size_t>(grid * grid * levels));
  for (int k = 0; k < levels; ++k)
    for (int j = 0; j < grid; ++j)
      for (int i = 0; i < grid; ++i)
        points.push_back(AtFractions(box, Vec3(i / (grid - 1.0), j / (grid - 1.0), k / (levels - 1.0))));
  return points;
}

// Least squares over the fit points: targets[i] = f(inputs[i]).
GeoPolynomial Fit(const GeoBox& box, const std::vector<Vec3>& inputs, const std::vector<Vec3>& targets,
                  const Vec3& centre_value) {
  GeoPolynomial p;
  p.input_centre = 0.5 * (box.min + box.max);
  p.input_scale = 0.5 * (box.max - box.min);
  p.output_offset = centre_value;
  Eigen::MatrixXd a(static_cast<Eigen::Index>(inputs.size()), kGeoPolynomialTerms);
  Eigen::MatrixXd b(static_cast<Eigen::Index>(inputs.size()), 3);
  for (size_t r = 0; r < inputs.size(); ++r) {
    const auto terms = GeoPolynomial::Terms((inputs[r] - p.input_centre).cwiseQuotient(p.input_scale));
    for (int k = 0; k < kGeoPolynomialTerms; ++k) a(static_cast<Eigen::Index>(r), k) = terms[static_cast<size_t>(k)];
    b.row(static_cast<Eigen::Index>(r)) = (targets[r] - centre_value).transpose();
  }
  const Eigen::MatrixXd x = a.colPivHouseholderQr().solve(b);
  for (int k = 0; k < kGeoPolynomialTerms; ++k) p.coefficients[static_cast<size_t>(k)] = x.row(k).transpose();
  return p;
}

// The lat/lon/h box covering a world box: its boundary mapped to WGS84.
GeoBox Wgs84BoxOf(const Geodesy& geodesy, const GeoBox& world) {
  constexpr int kPerEdge = 33;
  GeoBox box{Vec3::Constant(1e300), Vec3::Constant(-1e300)};
  for (int level = 0; level < 2; ++level) {
    for (int i = 0; i < kPerEdge; ++i) {
      const double f = i / (kPerEdge - 1.0);
      for (const Vec3& frac : {Vec3(f, 0, level), Vec3(f, 1, level), Vec3(0, f, level), Vec3(1, f, level)}) {
        const Vec3 llh = geodesy.Wgs84FromWorld(AtFractions(world, frac));
        box.min = box.min.cwiseMin(llh);
        box.max = box.max.cwiseMax(llh);
      }
    }
  }
  // Heights pass through the projection: the same range on both sides.
  box.min.z() = world.min.z();
  box.max.z() = world.max.z();
  return box;
}

}  // namespace

double Wgs84DistanceM(const Vec3& a, const Vec3& b) {
  constexpr double kA = 6378137.0, kF = 1.0 / 298.257223563;
  constexpr double kE2 = kF * (2 - kF);
  const double lat = DegToRad(a.x());
  const double w = std::sqrt(1 - kE2 * std::sin(lat) * std::sin(lat));
  const double meridian = kA * (1 - kE2) / (w * w * w), normal = kA / w;
  const double dn = meridian * DegToRad(b.x() - a.x());
  const double de = normal * std::cos(lat) * DegToRad(b.y() - a.y());
  const double du = b.z() - a.z();
  return std::sqrt(dn * dn + de * de + du * du);
}

TileGeoTransform FitTileGeoTransform(const Geodesy& geodesy, const GeoBox& world_extent, double default_height_m,
                                     const GeoFitOptions& o) {
  const std::string& crs = geodesy.world_crs();
  const std::string box_why = [&] {
    TileGeoTransform probe;
    probe.world_extent = world_extent;
    probe.wgs84_extent = GeoBox{Vec3(0, 0, 0), Vec3(1, 1, 1)};
    return CheckGeoTransform(probe);
  }();
  if (!box_why.empty()) throw InputError(crs, "WGS84 transform of the tile: " + box_why);
  if (o.grid_per_axis < 5 || o.height_levels < 3 || o.check_points < 0)
    throw InputError(crs, "WGS84 transform of the tile: at least 5 x 5 x 3 fit points are needed");

  TileGeoTransform t;
  t.world_extent = world_extent;
  t.wgs84_extent = Wgs84BoxOf(geodesy, world_extent);
  t.default_height_m = default_height_m;

  // Forward: WGS84 grid -> world by PROJ.
  const std::vector<Vec3> llh_grid = FitGrid(t.wgs84_extent, o.grid_per_axis, o.height_levels);
  std::vector<Vec3> world_of_grid(llh_grid.size());
  for (size_t i = 0; i < llh_grid.size(); ++i)
    world_of_grid[i] = geodesy.WorldFromWgs84(llh_grid[i].x(), llh_grid[i].y(), llh_grid[i].z());
  const Vec3 llh_centre = 0.5 * (t.wgs84_extent.min + t.wgs84_extent.max);
  t.world_from_wgs84 = Fit(t.wgs84_extent, llh_grid, world_of_grid,
                           geodesy.WorldFromWgs84(llh_centre.x(), llh_centre.y(), llh_centre.z()));

  // Inverse: world grid -> WGS84 by PROJ (Geodesy's exact inverse).
  const std::vector<Vec3> world_grid = FitGrid(world_extent, o.grid_per_axis, o.height_levels);
  std::vector<Vec3> llh_of_grid(world_grid.size());
  for (size_t i = 0; i < world_grid.size(); ++i) llh_of_grid[i] = geodesy.Wgs84FromWorld(world_grid[i]);
  t.wgs84_from_world =
      Fit(world_extent, world_grid, llh_of_grid, geodesy.Wgs84FromWorld(0.5 * (world_extent.min + world_extent.max)));

  // Residuals on the fit points and on random points of both boxes.
  double worst = 0;
  auto check_forward = [&](const Vec3& llh, const Vec3& world) {
    const double e = (t.world_from_wgs84.Evaluate(llh) - world).norm();
    worst = std::isfinite(e) ? std::max(worst, e) : 1e300;
  };
  auto check_inverse = [&](const Vec3& world, const Vec3& llh) {
    const double e = Wgs84DistanceM(llh, t.wgs84_from_world.Evaluate(world));
    worst = std::isfinite(e) ? std::max(worst, e) : 1e300;
  };
  for (size_t i = 0; i < llh_grid.size(); ++i) check_forward(llh_grid[i], world_of_grid[i]);
  for (size_t i = 0; i < world_grid.size(); ++i) check_inverse(world_grid[i], llh_of_grid[i]);
  uint64_t rng = o.seed;
  for (int i = 0; i < o.check_points; ++i) {
    const Vec3 f(RandomUniform01(rng), RandomUniform01(rng), RandomUniform01(rng));
    const Vec3 llh = AtFractions(t.wgs84_extent, f);
    check_forward(llh, geodesy.WorldFromWgs84(llh.x(), llh.y(), llh.z()));
    const Vec3 world = AtFractions(world_extent, f);
    check_inverse(world, geodesy.Wgs84FromWorld(world));
  }
  t.max_residual_m = worst;
  if (!(worst <= o.max_residual_m))
    throw InputError(crs, "WGS84 transform of the tile: the polynomial fit is " + std::to_string(worst * 1e3) +
                              " mm off PROJ somewhere in the extent (limit " + std::to_string(o.max_residual_m * 1e3) +
                              " mm): the tile is too large for one transform");
  const std::string why = CheckGeoTransform(t);
  if (!why.empty()) throw InputError(crs, "WGS84 transform of the tile: " + why);
  return t;
}

}  // namespace mavloc
