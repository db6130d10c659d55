#include "runtime/mavlink/local_ned.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mavloc::mavlink {

double GridConvergenceRad(const WorldConversion& conversion, double lat_deg, double lon_deg, double height_m) {
  constexpr double kStepDeg = 1e-4;  // ~11 m: far above PROJ's noise, small against the convergence's change
  const Vec3 a = conversion.WorldFromWgs84(lat_deg, lon_deg, height_m);
  const Vec3 b = conversion.WorldFromWgs84(lat_deg + kStepDeg, lon_deg, height_m);
  if (!a.allFinite() || !b.allFinite()) return std::numeric_limits<double>::quiet_NaN();
  return std::atan2(b.x() - a.x(), b.y() - a.y());
}

Mat3 NedFromWorldRotation(double convergence_rad) {
  const double s = std::sin(convergence_rad), c = std::cos(convergence_rad);
  Mat3 r;
  r << s, c, 0,   // true north in (E, N, U)
      c, -s, 0,   // true east
      0, 0, -1;   // down
  return r;
}

Mat3 BodyFromFrd() {
  Mat3 r;
  r << 0, 1, 0,  // body x (right) = FRD y
      1, 0, 0,   // body y (forward) = FRD x
      0, 0, -1;  // body z (up) = -FRD z
  return r;
}

LocalNed::LocalNed(const Vec3& origin, double lat_deg, double lon_deg, double alt_m, double convergence)
    : origin_world(origin), origin_lat_deg(lat_deg), origin_lon_deg(lon_deg), origin_alt_m(alt_m),
      convergence_rad(convergence), ned_from_world(NedFromWorldRotation(convergence)) {}

Vec3 RollPitchYawFromNedFrd(const Mat3& r) {
  const double pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  const double roll = std::atan2(r(2, 1), r(2, 2));
  const double yaw = std::atan2(r(1, 0), r(0, 0));
  return {roll, pitch, yaw};
}

Mat6 NedPoseCovariance(const Mat4& c, double convergence_rad, double tilt_variance_rad2) {
  // (E, N, U, yaw_deg) -> (x, y, z, yaw_rad): the position rotates, the
  // yaw keeps its sense (both clockwise) and changes unit.
  Eigen::Matrix4d j = Eigen::Matrix4d::Zero();
  j.topLeftCorner<3, 3>() = NedFromWorldRotation(convergence_rad);
  j(3, 3) = DegToRad(1.0);
  const Eigen::Matrix4d p = j * c * j.transpose();
  Mat6 out = Mat6::Zero();
  const int index[4] = {0, 1, 2, 5};
  for (int a = 0; a < 4; ++a)
    for (int b = 0; b < 4; ++b) out(index[a], index[b]) = p(a, b);
  out(3, 3) = tilt_variance_rad2;
  out(4, 4) = tilt_variance_rad2;
  return out;
}

void UpperTriangle(const Mat6& m, float out[21]) {
  int k = 0;
  for (int i = 0; i < 6; ++i)
    for (int j = i; j < 6; ++j) out[k++] = static_cast<float>(m(i, j));
}

}  // namespace mavloc::mavlink
