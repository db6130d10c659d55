// Camera paths of mavloc-synth in the city's local (a, b) frame: a polyline
// through street intersections with rounded corners, parametrised by arc
// length, and the routes the panorama car and the drone take.
#pragma once

#include <vector>

#include "tools/synth/city.h"

namespace mavloc::synth {

class SmoothPath {
 public:
  SmoothPath() = default;
  // waypoints: local (a, b); corners are rounded with fillet_m (quadratic Bezier).
  SmoothPath(const std::vector<Vec2>& waypoints, double fillet_m);
  double Length() const { return s_.empty() ? 0 : s_.back(); }
  Vec2 Position(double s) const;  // clamped to [0, Length()]
  Vec2 Tangent(double s) const;   // unit
  // Unit normal to the right of the travel direction.
  Vec2 Right(double s) const {
    const Vec2 t = Tangent(s);
    return Vec2(t.y(), -t.x());
  }

 private:
  std::vector<Vec2> p_;
  std::vector<double> s_;
};

// Intersection nodes (column i, row j) of a serpentine over the inner row
// streets, joined along the outer column streets: (0,1) -> (Na,1) -> (Na,2)
// -> (0,2) -> ... ; for one block row it is just the middle street.
std::vector<Vec2> SerpentineRoute(const City& city, int max_rows);

// Bearing (deg clockwise from grid North) of a world direction.
double BearingDeg(const Vec2& world_dir);

}  // namespace mavloc::synth
