// The tile's WGS84 <-> world transform (common/geo_transform.h): written by
// the tile writer, read back from the tile, it agrees with PROJ within 1 mm
// everywhere inside its extent (random tiles and points, seeded), refuses
// points outside it, and a fit that cannot reach 1 mm is refused.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "builder/tile_writer.h"
#include "common/error.h"
#include "common/geo_transform.h"
#include "common/geo_transform_fit.h"
#include "common/geodesy.h"
#include "common/random.h"
#include "common/tile_reader.h"
#include "runtime/mavlink/world_conversion.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

using mavloc::testing::ScratchDir;
using mavloc::testing::TestSeed;

// A tile of a few panoramas (no features) somewhere in Switzerland.
TileContent RandomTile(const std::string& crs, uint64_t& rng) {
  TileContent c;
  c.crs = crs;
  const Vec3 shift = crs == kCrsLv95 ? Vec3(2000000, 1000000, 0) : Vec3::Zero();
  c.origin = shift + Vec3(RandomUniform(rng, 560000, 800000), RandomUniform(rng, 120000, 280000),
                          RandomUniform(rng, 300, 2000));
  c.geo_margin_m = RandomUniform(rng, 200, 1500);
  const double half_extent = RandomUniform(rng, 50, 1500);
  for (int i = 0; i < 4; ++i) {
    TileContentPanorama p;
    p.id = "p" + std::to_string(i);
    p.world_from_pano.position = c.origin + Vec3(RandomUniform(rng, -half_extent, half_extent),
                                                 RandomUniform(rng, -half_extent, half_extent), RandomUniform(rng, 0, 30));
    p.geotag_world_from_pano = p.world_from_pano;
    c.panoramas.push_back(p);
  }
  return c;
}

Vec3 RandomIn(const GeoBox& box, uint64_t& rng) {
  return Vec3(RandomUniform(rng, box.min.x(), box.max.x()), RandomUniform(rng, box.min.y(), box.max.y()),
              RandomUniform(rng, box.min.z(), box.max.z()));
}

TEST(TileGeoTransform, AgreesWithProjWithinOneMillimetreInsideTheTile) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed;
  ScratchDir dir("geo_transform");
  for (const char* crs : {kCrsLv03, kCrsLv95}) {
    const Geodesy geodesy(crs);
    for (int tile_index = 0; tile_index < 3; ++tile_index) {
      const TileContent content = RandomTile(crs, rng);
      const std::string path = dir.File("t.mavdb");
      WriteTile(path, content);
      const auto tile = TileReader::Open(path);
      const TileGeoTransform& t = tile->geo_transform();
      SCOPED_TRACE(std::string(crs) + " tile at " + std::to_string(content.origin.x()) + ", " +
                   std::to_string(content.origin.y()));
      EXPECT_GE(t.max_residual_m, 0.0);
      EXPECT_LE(t.max_residual_m, 1e-3);
      EXPECT_DOUBLE_EQ(t.default_height_m, content.origin.z());
      // The extent covers the panoramas with the margin, and 500 m below / 1500 m above.
      for (const auto& p : content.panoramas) {
        EXPECT_TRUE(t.world_extent.Contains(p.world_from_pano.position + Vec3(content.geo_margin_m - 1, 0, -499)));
        EXPECT_TRUE(t.world_extent.Contains(p.world_from_pano.position - Vec3(0, content.geo_margin_m - 1, -1499)));
      }
      double worst_forward = 0, worst_inverse = 0;
      for (int i = 0; i < 1000; ++i) {
        const Vec3 llh = RandomIn(t.wgs84_extent, rng);
        Vec3 world;
        ASSERT_TRUE(t.WorldFromWgs84(llh.x(), llh.y(), llh.z(), &world));
        worst_forward = std::max(worst_forward, (world - geodesy.WorldFromWgs84(llh.x(), llh.y(), llh.z())).norm());
        const Vec3 w = RandomIn(t.world_extent, rng);
        Vec3 back;
        ASSERT_TRUE(t.Wgs84FromWorld(w, &back));
        worst_inverse = std::max(worst_inverse, Wgs84DistanceM(geodesy.Wgs84FromWorld(w), back));
      }
      std::printf("%s tile, half extent %.0f m + margin %.0f m: fit residual %.2g mm; random points: forward %.2g mm, "
                  "inverse %.2g mm\n",
                  crs, t.world_extent.max.x() - content.origin.x() - content.geo_margin_m, content.geo_margin_m,
                  t.max_residual_m * 1e3, worst_forward * 1e3, worst_inverse * 1e3);
      EXPECT_LT(worst_forward, 1e-3) << "world_from_wgs84 vs PROJ, metres";
      EXPECT_LT(worst_inverse, 1e-3) << "wgs84_from_world vs PROJ, metres";
    }
  }
}

TEST(TileGeoTransform, PointsOutsideTheExtentAreRefused) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  uint64_t rng = seed + 1;
  ScratchDir dir("geo_transform_out");
  WriteTile(dir.File("t.mavdb"), RandomTile(kCrsLv03, rng));
  const auto tile = TileReader::Open(dir.File("t.mavdb"));
  const TileGeoTransform& t = tile->geo_transform();
  const Vec3 inside = 0.5 * (t.wgs84_extent.min + t.wgs84_extent.max);
  const Vec3 world_inside = 0.5 * (t.world_extent.min + t.world_extent.max);
  const Vec3 sentinel(-1, -2, -3);
  for (int axis = 0; axis < 3; ++axis) {
    for (const bool above : {false, true}) {
      const double step = axis == 2 ? 1.0 : 1e-6;  // 1 m, ~0.1 m
      Vec3 llh = inside, world = world_inside;
      llh[axis] = above ? t.wgs84_extent.max[axis] + step : t.wgs84_extent.min[axis] - step;
      world[axis] = above ? t.world_extent.max[axis] + 0.1 : t.world_extent.min[axis] - 0.1;
      Vec3 out = sentinel;
      EXPECT_FALSE(t.WorldFromWgs84(llh.x(), llh.y(), llh.z(), &out)) << "axis " << axis;
      EXPECT_EQ(out, sentinel);
      EXPECT_FALSE(t.Wgs84FromWorld(world, &out)) << "axis " << axis;
      EXPECT_EQ(out, sentinel);
    }
  }
  Vec3 out;
  EXPECT_FALSE(t.WorldFromWgs84(std::nan(""), inside.y(), inside.z(), &out));
  EXPECT_TRUE(t.WorldFromWgs84(inside.x(), inside.y(), inside.z(), &out));
  // The MAVLink link's conversion: the same inside, NaN outside.
  const mavlink::TileWorldConversion conversion(t);
  EXPECT_EQ(conversion.WorldFromWgs84(inside.x(), inside.y(), inside.z()), out);
  EXPECT_FALSE(conversion.WorldFromWgs84(t.wgs84_extent.max.x() + 1e-6, inside.y(), inside.z()).allFinite());
}

TEST(TileGeoTransform, AFitThatCannotReachOneMillimetreIsRefused) {
  const Geodesy geodesy(kCrsLv03);
  // All of Switzerland in one tile: degree 4 is metres off at the corners.
  const GeoBox huge{Vec3(480000, 70000, 0), Vec3(840000, 300000, 5000)};
  try {
    FitTileGeoTransform(geodesy, huge, 500);
    ADD_FAILURE() << "a 360 km tile was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("mm off PROJ"), std::string::npos) << e.what();
  }
  // The same check passes for a tile of a few kilometres, and stores what it measured.
  const GeoBox city{Vec3(681000, 246000, 0), Vec3(686000, 250000, 2000)};
  const TileGeoTransform t = FitTileGeoTransform(geodesy, city, 400);
  EXPECT_GT(t.max_residual_m, 0.0);
  EXPECT_LT(t.max_residual_m, 1e-4);
  EXPECT_EQ(CheckGeoTransform(t), "");
}

TEST(TileGeoTransform, MalformedTransformsAreNamed) {
  TileGeoTransform t;
  t.wgs84_extent = GeoBox{Vec3(47, 8, 0), Vec3(47.1, 8.1, 100)};
  t.world_extent = GeoBox{Vec3(0, 0, 0), Vec3(1, 1, 1)};
  EXPECT_EQ(CheckGeoTransform(t), "");
  TileGeoTransform bad = t;
  bad.world_from_wgs84.input_scale.y() = 0;
  EXPECT_NE(CheckGeoTransform(bad).find("world_from_wgs84"), std::string::npos);
  bad = t;
  bad.wgs84_from_world.coefficients[3].x() = std::nan("");
  EXPECT_NE(CheckGeoTransform(bad).find("wgs84_from_world"), std::string::npos);
  bad = t;
  bad.world_extent.max.z() = -1;
  EXPECT_NE(CheckGeoTransform(bad).find("world_extent"), std::string::npos);
  bad = t;
  bad.max_residual_m = 2;
  EXPECT_NE(CheckGeoTransform(bad).find("max_residual_m"), std::string::npos);
}

}  // namespace
}  // namespace mavloc
