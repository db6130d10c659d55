// The autopilot's local frame: north, east, down of a WGS84 origin (MAVLink
// MAV_FRAME_LOCAL_FRD as ArduPilot and PX4 take it for external vision),
// and the conversions from mavloc's world (LV03/LV95 E, N, U, docs/dataset.md)
// and body conventions (x right, y forward, z up) to NED and the FRD body
// (x forward, y right, z down).
//
// Grid north (the world's N axis) is not true north: the projection's
// meridian convergence turns them apart (about 0.8 deg in Zurich, growing
// with the distance east or west of Bern). The local frame's north is true
// north at the origin, so NED = Rz(convergence) (N, E, -U) of the world
// offset from the origin; with zero convergence NED = (N, E, -U). Over a
// city the convergence is constant to 0.01 deg per km.
#pragma once

#include <Eigen/Core>

#include "common/rotation.h"

namespace mavloc::mavlink {

using Mat4 = Eigen::Matrix4d;
using Mat6 = Eigen::Matrix<double, 6, 6>;

// WGS84 -> world, the one conversion the link needs; the runtime's
// geodesy decides how (runtime/mavlink/world_conversion.h).
class WorldConversion {
 public:
  virtual ~WorldConversion() = default;
  // (lat_deg, lon_deg, height_m) -> world (E, N, U); NaN if it fails.
  virtual Vec3 WorldFromWgs84(double lat_deg, double lon_deg, double height_m) const = 0;
};

// The grid bearing of true north at a point, radians clockwise from grid
// north: the world direction of a small step north. NaN if it fails.
double GridConvergenceRad(const WorldConversion& conversion, double lat_deg, double lon_deg, double height_m);

// Rows: true north, true east, down in world (E, N, U) axes.
Mat3 NedFromWorldRotation(double convergence_rad);
// Columns: the FRD axes in mavloc's body axes (x right, y forward, z up).
Mat3 BodyFromFrd();

struct LocalNed {
  Vec3 origin_world = Vec3::Zero();
  double origin_lat_deg = 0, origin_lon_deg = 0, origin_alt_m = 0;
  double convergence_rad = 0;
  Mat3 ned_from_world = NedFromWorldRotation(0);

  LocalNed() = default;
  LocalNed(const Vec3& origin_world, double lat_deg, double lon_deg, double alt_m, double convergence_rad);

  Vec3 NedFromWorld(const Vec3& world) const { return ned_from_world * (world - origin_world); }
  // The FRD body's attitude in NED from mavloc's world_from_body.
  Mat3 NedFromFrd(const Mat3& world_from_body) const { return ned_from_world * world_from_body * BodyFromFrd(); }
  // A true-north heading (rad, clockwise) from a grid one (deg), and back.
  double TrueFromGridYawRad(double grid_yaw_deg) const { return DegToRad(grid_yaw_deg) - convergence_rad; }
  double GridFromTrueYawDeg(double true_yaw_rad) const { return RadToDeg(true_yaw_rad + convergence_rad); }
};

// (roll, pitch, yaw) in radians of a NED-from-FRD rotation, the aerospace
// Z-Y-X sequence R = Rz(yaw) Ry(pitch) Rx(roll).
Vec3 RollPitchYawFromNedFrd(const Mat3& ned_from_frd);

// The 6x6 pose covariance (x, y, z in m^2; roll, pitch, yaw in rad^2) in
// NED from poses.csv's (E, N, U, yaw) covariance in m^2, m*deg, deg^2;
// roll and pitch get tilt_variance_rad2 each, uncorrelated.
Mat6 NedPoseCovariance(const Mat4& enu_yaw_covariance, double convergence_rad, double tilt_variance_rad2);

// Row-major upper triangle of a symmetric 6x6 (21 values), as MAVLink sends it.
void UpperTriangle(const Mat6& m, float out[21]);

}  // namespace mavloc::mavlink
