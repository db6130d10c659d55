// Tests of builder/air_views.h: where the air views are placed, and that an
// air view shows each model point with the panorama colour of that point.
//
// The ground truth is a street canyon at Swiss coordinates with a panorama
// whose every pixel is coloured by a smooth function of the 3D point it
// sees (ray cast from the panorama centre). An air view rendered from
// anywhere must then show, at every pixel it keeps a 3D point for, the
// colour of that point: any error in the re-projection (conventions,
// occlusion, pose) shows up as a colour mismatch.
#include <cmath>

#include <gtest/gtest.h>

#include "builder/air_views.h"
#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "common/random.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

const Vec3 kBase(683800.0, 247900.0, 460.0);  // street level, LV03

// A north-south street 12 m wide (walls at x = -6 and x = +6 m), 60 m long,
// with a 20 m building across its north end, and a box standing in the
// street on the east side (an occluder for some air views).
Mesh StreetCanyon() {
  Mesh m;
  auto quad = [&](Vec3 a, Vec3 b, Vec3 c, Vec3 d) { m.AddPolygon({kBase + a, kBase + b, kBase + c, kBase + d}, 0, 0); };
  quad({-6, -30, 0}, {-6, 30, 0}, {-6, 30, 20}, {-6, -30, 20});  // west facade
  quad({6, 30, 0}, {6, -30, 0}, {6, -30, 18}, {6, 30, 18});      // east facade
  quad({-6, 30, 0}, {6, 30, 0}, {6, 30, 22}, {-6, 30, 22});      // north end
  // Kiosk 3 x 2 x 3 m against the east facade, 8 m south of the panorama.
  quad({3, -9, 0}, {3, -7, 0}, {3, -7, 3}, {3, -9, 3});
  quad({3, -9, 3}, {3, -7, 3}, {6, -7, 3}, {6, -9, 3});
  return m;
}

// Smooth colour of a world point (period of metres: bilinear sampling of
// the panorama stays within a few levels of it).
cv::Vec3b ColourOf(const Vec3& world) {
  const Vec3 p = world - kBase;
  auto channel = [](double v) { return static_cast<uchar>(std::lround(128 + 100 * std::sin(v))); };
  return cv::Vec3b(channel(0.9 * p.x() + 0.4 * p.y()), channel(0.7 * p.y() - 0.3 * p.z()), channel(0.8 * p.z() + 0.2 * p.x()));
}

// Panorama (equirectangular, world_from_pano) seeing the canyon; sky is black.
cv::Mat RenderPanorama(const RayCaster& caster, const Pose& world_from_pano, int width) {
  const Equirectangular eq{width, width / 2};
  cv::Mat pano(eq.height, eq.width, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int v = 0; v < eq.height; ++v)
    for (int u = 0; u < eq.width; ++u) {
      const Vec3 dir = world_from_pano.world_from_cam * eq.BodyRay(Vec2(u, v));
      const RayHit h = caster.Cast(world_from_pano.position, dir.normalized(), 0.0, 500.0);
      if (h.hit) pano.at<cv::Vec3b>(v, u) = ColourOf(h.Point(world_from_pano.position, dir.normalized()));
    }
  return pano;
}

Pose PanoramaFacingNorth(double yaw_error_deg) {
  Pose p;
  p.position = kBase + Vec3(0.5, 0, 2.5);
  // Body: x right, y forward, z up; forward = north, with a small heading
  // error and a tilt (the views must come out level regardless).
  p.world_from_cam = RotZ(-DegToRad(yaw_error_deg)) * RotX(DegToRad(1.5));
  return p;
}

TEST(AirViews, SideViewsStandAtTheStandoffFromTheFacadeAndStayInTheStreet) {
  const Mesh mesh = StreetCanyon();
  const RayCaster caster(mesh);
  AirViewOptions o;
  o.yaws_deg = {90, 270, 0};
  o.heights_m = {6.0};
  o.standoff_m = 11;
  o.max_shift_m = 6;
  o.min_clearance_m = 1.5;
  o.facade_search_m = 40;
  const Pose pano = PanoramaFacingNorth(0);  // at x = +0.5 m in the 12 m street
  const std::vector<AirView> views = PlanAirViews("p", pano, caster, o);
  ASSERT_EQ(views.size(), 3u);
  // Looking east (yaw 90) at the facade 5.5 m away: the camera backs off
  // towards the west wall, but keeps 1.5 m from it (x = -4.5 m).
  const AirView& east = views[0];
  EXPECT_EQ(east.id, "p_a090_h06.0");
  EXPECT_NEAR((east.world_from_cam.position - kBase).x(), -4.5, 1e-6);
  EXPECT_NEAR(east.world_from_cam.position.z(), pano.position.z() + 6.0, 1e-9);
  // Level, looking east, pitched by o.pitch_deg.
  const Vec3 axis = east.world_from_cam.world_from_cam.col(2);
  EXPECT_NEAR(axis.x(), std::cos(DegToRad(o.pitch_deg)), 1e-9);
  EXPECT_NEAR(axis.y(), 0, 1e-9);
  EXPECT_NEAR(axis.z(), std::sin(DegToRad(o.pitch_deg)), 1e-9);
  EXPECT_NEAR(east.world_from_cam.world_from_cam.col(0).z(), 0, 1e-9);  // no roll
  // Looking west at the wall 6.5 m away: clearance-limited too (x = +4.5 m).
  EXPECT_NEAR((views[1].world_from_cam.position - kBase).x(), 4.5, 1e-6);
  // Looking north along the street, the end wall is 30 m away: moves
  // forward by at most max_shift_m.
  EXPECT_NEAR((views[2].world_from_cam.position - kBase).y(), 6.0, 1e-6);
  // Room enough: exactly the standoff (8 m from the east wall at x = 6).
  o.standoff_m = 8;
  o.yaws_deg = {90};
  EXPECT_NEAR((PlanAirViews("p", pano, caster, o)[0].world_from_cam.position - kBase).x(), -2.0, 1e-6);
  EXPECT_EQ(views[0].camera.width, o.width);
  EXPECT_NEAR(views[0].camera.fx, o.width / 2.0 / std::tan(DegToRad(o.hfov_deg / 2)), 1e-9);
}

TEST(AirViews, EveryKeptPixelShowsThePanoramaColourOfItsOwn3DPoint) {
  const Mesh mesh = StreetCanyon();
  const RayCaster caster(mesh);
  const uint64_t seed = testing::TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed));
  uint64_t state = seed;
  auto uniform = [&state](double lo, double hi) { return RandomUniform(state, lo, hi); };
  const Pose pano_pose = PanoramaFacingNorth(uniform(-3, 3));
  const cv::Mat pano = RenderPanorama(caster, pano_pose, 2048);
  AirViewOptions o;
  o.width = 320;
  o.height = 180;
  o.yaws_deg = {uniform(60, 120), uniform(240, 300), uniform(-20, 20), 180};
  o.heights_m = {uniform(2, 10)};
  o.pitch_deg = uniform(-15, 0);
  const std::vector<AirView> views = PlanAirViews("p", pano_pose, caster, o);
  const Vec3 origin = kBase + Vec3(0, 0, 10);
  int checked = 0;
  for (const AirView& view : views) {
    SCOPED_TRACE(view.id);
    cv::Mat image;
    CoordinateMap map;
    const double kept = RenderAirView({&pano, pano_pose}, {}, caster, &mesh, view, origin, o, &image, &map);
    ASSERT_EQ(image.size(), cv::Size(o.width, o.height));
    EXPECT_GT(kept, 0.05);
    int bad = 0, n = 0;
    for (int y = 0; y < o.height; ++y)
      for (int x = 0; x < o.width; ++x) {
        if (!map.Valid(x, y)) continue;
        const cv::Vec3b expected = ColourOf(map.WorldPoint(x, y));
        const cv::Vec3b got = image.at<cv::Vec3b>(y, x);
        ++n;
        for (int c = 0; c < 3; ++c)
          if (std::abs(int(expected[c]) - int(got[c])) > 12) {
            ++bad;
            break;
          }
      }
    ASSERT_GT(n, 0);
    // Bilinear sampling of a smooth pattern: all but a handful agree.
    EXPECT_LT(bad, n / 200 + 3) << bad << " of " << n << " kept pixels show another point's colour";
    checked += n;
  }
  EXPECT_GT(checked, 10000);
}

TEST(AirViews, PointsThePanoramaCannotSeeKeepNo3DPoint) {
  // Behind the kiosk (seen from the panorama) the east facade is hidden; an
  // air view from high above sees it, but must not keep a 3D point there.
  const Mesh mesh = StreetCanyon();
  const RayCaster caster(mesh);
  const Pose pano_pose = PanoramaFacingNorth(0);
  const cv::Mat pano = RenderPanorama(caster, pano_pose, 1024);
  AirView view;
  view.id = "above";
  view.camera = PinholeCamera::Centred(320, 240, 60);
  view.world_from_cam.position = kBase + Vec3(-3, -8, 8);
  // Looking east and down at the facade behind the kiosk.
  const Vec3 z = Vec3(1, 0, -0.35).normalized(), x = Vec3(0, -1, 0), y = z.cross(x);
  view.world_from_cam.world_from_cam.col(0) = x;
  view.world_from_cam.world_from_cam.col(1) = y;
  view.world_from_cam.world_from_cam.col(2) = z;
  AirViewOptions o;
  o.feature_margin_px = 0;
  cv::Mat image;
  CoordinateMap map;
  RenderAirView({&pano, pano_pose}, {}, caster, &mesh, view, kBase, o, &image, &map);
  int hidden_kept = 0, hidden = 0, visible_kept = 0;
  for (int v = 0; v < 240; ++v)
    for (int u = 0; u < 320; ++u) {
      const Vec3 dir = view.world_from_cam.world_from_cam * view.camera.Unproject(Vec2(u, v));
      const RayHit h = caster.Cast(view.world_from_cam.position, dir.normalized(), 0.0, 200.0);
      if (!h.hit) continue;
      const Vec3 p = h.Point(view.world_from_cam.position, dir.normalized());
      const Vec3 to = p - pano_pose.position;
      const bool seen = !caster.Occluded(pano_pose.position, to.normalized(), 0.0, to.norm() - 0.05);
      if (!seen) {
        ++hidden;
        hidden_kept += map.Valid(u, v);
      } else {
        visible_kept += map.Valid(u, v);
      }
    }
  ASSERT_GT(hidden, 500) << "the test scene must hide part of the facade";
  EXPECT_EQ(hidden_kept, 0);
  EXPECT_GT(visible_kept, 10000);
}

// A checker texture of 0.1 m cells with random grey levels per cell: what
// a neighbour panorama must agree with (a smooth colour field would agree
// with anything under normalised cross-correlation).
cv::Vec3b CheckerOf(const Vec3& world) {
  const Vec3 p = (world - kBase) * 10.0;
  uint64_t h = static_cast<uint64_t>(std::floor(p.x()) * 73856093.0) ^ static_cast<uint64_t>(std::floor(p.y()) * 19349663.0) ^
               static_cast<uint64_t>(std::floor(p.z()) * 83492791.0);
  const uchar g = static_cast<uchar>(40 + RandomU64(h) % 180);
  return cv::Vec3b(g, g, g);
}

cv::Mat RenderCheckerPanorama(const RayCaster& world, const Pose& world_from_pano, int width) {
  const Equirectangular eq{width, width / 2};
  cv::Mat pano(eq.height, eq.width, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int v = 0; v < eq.height; ++v)
    for (int u = 0; u < eq.width; ++u) {
      const Vec3 dir = (world_from_pano.world_from_cam * eq.BodyRay(Vec2(u, v))).normalized();
      const RayHit h = world.Cast(world_from_pano.position, dir, 0.0, 500.0);
      if (h.hit) pano.at<cv::Vec3b>(v, u) = CheckerOf(h.Point(world_from_pano.position, dir));
    }
  return pano;
}

TEST(AirViews, ObjectsTheModelLacksArePaintedOntoTheWallAndNeighboursRejectThem) {
  // The city has a balcony-like slab in front of the east facade that the
  // model lacks. Panorama A paints it onto the wall behind it; panorama B,
  // 12 m further north, paints it elsewhere. Without a neighbour the air
  // view keeps 3D points on the painted part; with B it must drop them and
  // keep most of the rest of the wall.
  const Mesh model = StreetCanyon();
  Mesh city = model;
  auto quad = [&](Vec3 a, Vec3 b, Vec3 c, Vec3 d) { city.AddPolygon({kBase + a, kBase + b, kBase + c, kBase + d}, 0, 0); };
  quad({4.5, -4, 5}, {4.5, 4, 5}, {4.5, 4, 7}, {4.5, -4, 7});  // its front, 1.5 m before the wall
  quad({4.5, -4, 5}, {6, -4, 5}, {6, 4, 5}, {4.5, 4, 5});      // its underside
  const RayCaster model_caster(model), city_caster(city);
  Pose a = PanoramaFacingNorth(0), b = PanoramaFacingNorth(0);
  b.position += Vec3(0, 12, 0);
  const cv::Mat pano_a = RenderCheckerPanorama(city_caster, a, 2048);
  const cv::Mat pano_b = RenderCheckerPanorama(city_caster, b, 2048);
  AirViewOptions o;
  o.width = 320;
  o.height = 180;
  o.yaws_deg = {90};
  o.heights_m = {8};
  o.pitch_deg = -20;
  o.standoff_m = 9;
  const AirView view = PlanAirViews("a", a, model_caster, o)[0];
  // Ground truth per pixel: its wall point is "painted" if panorama A's ray
  // to it meets the slab first.
  auto count = [&](const CoordinateMap& map, int* painted_kept, int* painted, int* clean_kept, int* clean) {
    *painted_kept = *painted = *clean_kept = *clean = 0;
    const CoordinateMap all = ComputeCoordinateMap(model_caster, view.world_from_cam, view.camera, kBase, {}, &model);
    for (int y = 0; y < o.height; ++y)
      for (int x = 0; x < o.width; ++x) {
        if (!all.Valid(x, y)) continue;
        const Vec3 p = all.WorldPoint(x, y);
        if ((p - kBase).x() < 5.99) continue;  // the east facade only
        const Vec3 d = p - a.position;
        const bool hidden = city_caster.Occluded(a.position, d.normalized(), 0.0, d.norm() - 0.05);
        (hidden ? *painted : *clean) += 1;
        if (map.Valid(x, y)) (hidden ? *painted_kept : *clean_kept) += 1;
      }
  };
  cv::Mat image;
  CoordinateMap alone, confirmed;
  RenderAirView({&pano_a, a}, {}, model_caster, &model, view, kBase, o, &image, &alone);
  RenderAirView({&pano_a, a}, {{&pano_b, b}}, model_caster, &model, view, kBase, o, &image, &confirmed);
  int pk = 0, p = 0, ck = 0, c = 0;
  count(alone, &pk, &p, &ck, &c);
  ASSERT_GT(p, 1000) << "the slab must hide part of the facade from panorama A";
  EXPECT_GT(pk, p / 2) << "without a neighbour the painted wall keeps its (wrong) points";
  const int alone_painted_kept = pk, alone_clean_kept = ck;
  count(confirmed, &pk, &p, &ck, &c);
  std::cerr << "painted wall pixels keeping a point: " << alone_painted_kept << " -> " << pk << " of " << p
            << "; clean: " << alone_clean_kept << " -> " << ck << " of " << c << "\n";
  EXPECT_LT(pk, p / 20) << pk << " of " << p << " painted pixels kept a 3D point";
  EXPECT_GT(ck, c / 3) << ck << " of " << c << " clean pixels kept";
}

TEST(AirViews, OptionsAreChecked) {
  AirViewOptions o;
  EXPECT_EQ(o.Check(), "");
  o.heights_m.clear();
  EXPECT_NE(o.Check(), "");
  o = AirViewOptions{};
  o.hfov_deg = 170;
  EXPECT_NE(o.Check(), "");
  o = AirViewOptions{};
  o.min_panorama_incidence_cos = 1.0;
  EXPECT_NE(o.Check(), "");
}

}  // namespace
}  // namespace mavloc
