// Appearance of the synthetic city: procedural materials (plaster, stone,
// brick, window grids with frames, analytic recesses and reflections, shop
// fronts and signs, doors, roof tiles, asphalt with markings, sidewalks),
// Lambert + ambient lighting with hard shadows by a shadow ray, a sky with a
// gradient, sun glow and procedural clouds, and distance haze.
//
// Two conditions (docs/dataset.md: panoramas and flights are taken at different
// times): A = summer morning, sun from the east, clear sky with some clouds,
// trees in leaf, shop signs set A; B = late-autumn afternoon, low sun from the
// south-west through haze and heavy clouds, bare trees, shop signs set B,
// other parked cars.
#pragma once

#include <cstdint>
#include <vector>

#include "builder/raycaster.h"
#include "tools/synth/city.h"

namespace mavloc::synth {

struct Appearance {
  int condition = 0;                 // 0 = A (panoramas), 1 = B (flights)
  Vec3 sun_dir = Vec3(0, 0, 1);      // unit, world frame, towards the sun
  Vec3 sun_rgb{1, 1, 1};             // direct light (linear)
  Vec3 ambient_rgb{0.3, 0.3, 0.3};   // sky light on an upward surface
  Vec3 zenith_rgb{0.2, 0.4, 0.8}, horizon_rgb{0.8, 0.85, 0.9};
  double cloud_cover = 0.3;          // 0..1
  double haze_m = 2500;              // extinction distance of the aerial perspective
  double exposure = 1.0;
  uint32_t cloud_seed = 1;

  // sun azimuth clockwise from grid North, elevation above the horizon.
  static Vec3 SunDirection(double azimuth_deg, double elevation_deg);
  static Appearance ConditionA(uint64_t seed);
  static Appearance ConditionB(uint64_t seed);
};

// Radiance along a ray through the world of one condition. Thread-safe.
class Shader {
 public:
  // world: a caster built over city.world(appearance.condition).
  Shader(const City& city, const RayCaster& world, const Appearance& appearance);
  // Linear RGB (roughly 0..1.5) seen along origin + t * unit_dir.
  // pixel_angle_rad: angular size of a pixel; fine texture (bricks, joints,
  // tiles) fades to its mean where a pixel covers more than it (no moire).
  Vec3 Trace(const Vec3& origin, const Vec3& unit_dir, double pixel_angle_rad = 0.0) const {
    return Trace(origin, unit_dir, 0, pixel_angle_rad);
  }
  Vec3 Sky(const Vec3& unit_dir) const;
  // Linear RGB -> 8-bit sRGB-like value with the condition's exposure.
  double ToneMap(double linear) const;
  const Appearance& appearance() const { return app_; }

 private:
  Vec3 Trace(const Vec3& origin, const Vec3& unit_dir, int depth, double pixel_angle_rad) const;
  Vec3 ShadeWall(const Surface& s, const Vec3& p, const Vec3& d, const Vec3& n, int depth, double footprint_m) const;
  Vec3 ShadeRoof(const Surface& s, const Vec3& p, const Vec3& n, double footprint_m) const;
  Vec3 ShadeGround(const Vec3& p, const Vec3& n, double* ao) const;
  Vec3 Glass(const Vec3& p, const Vec3& d, const Vec3& n, uint64_t window_hash, int depth) const;
  Vec3 Lit(const Vec3& albedo, const Vec3& p, const Vec3& n, double ao, bool shadow_ray, double extra_shadow = 1) const;
  bool SunVisible(const Vec3& p, const Vec3& n) const;

  const City& city_;
  const RayCaster& caster_;
  const Mesh& mesh_;
  Appearance app_;
  std::vector<double> tone_lut_;
};

}  // namespace mavloc::synth
