// Rotations and poses in the conventions of docs/dataset.md#frames-and-conventions.
//
// World frame: E, N, U. Body frame: x right, y forward, z up.
// Orientation: yaw clockwise from grid North, pitch > 0 nose up, roll > 0
// right side down, R_world_from_body = Rz(-yaw) * Rx(pitch) * Ry(roll).
// Camera frame: OpenCV (x right, y down, z optical axis = body forward).
// Quaternions: (w, x, y, z), Hamilton, q_world_from_cam.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mavloc {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Quat = Eigen::Quaterniond;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegPerRad = 180.0 / kPi;
inline double DegToRad(double deg) { return deg / kDegPerRad; }
inline double RadToDeg(double rad) { return rad * kDegPerRad; }

// Right-handed elementary rotations by angle_rad about x, y, z.
Mat3 RotX(double angle_rad);
Mat3 RotY(double angle_rad);
Mat3 RotZ(double angle_rad);

// Yaw/pitch/roll of a body, in degrees.
struct YawPitchRoll {
  double yaw_deg = 0;
  double pitch_deg = 0;
  double roll_deg = 0;
};

Mat3 WorldFromBody(const YawPitchRoll& ypr);
// Inverse of WorldFromBody. Yaw in (-180, 180]; at pitch = +-90 deg (gimbal
// lock) roll is set to 0 and yaw absorbs the rotation.
YawPitchRoll YawPitchRollFromWorldFromBody(const Mat3& world_from_body);

// Camera looking along body forward: [[1,0,0],[0,0,1],[0,-1,0]].
Mat3 BodyFromCamDefault();

// Camera <-> body with the default mounting.
Mat3 WorldFromCamFromBody(const Mat3& world_from_body);
Mat3 WorldFromBodyFromCam(const Mat3& world_from_cam);

// Wraps an angle in degrees into (-180, 180].
double WrapDeg180(double deg);
// Angle of the rotation a^-1 b, in degrees (the rotation error of docs/dataset.md#metrics).
double RotationAngleDeg(const Mat3& a, const Mat3& b);

// A camera (or body) pose: rotation world_from_cam and the camera centre in
// world coordinates. Absolute world coordinates are doubles, always.
struct Pose {
  Mat3 world_from_cam = Mat3::Identity();
  Vec3 position = Vec3::Zero();  // camera centre in the world frame, metres

  // World point -> camera frame (OpenCV axes).
  Vec3 CamFromWorld(const Vec3& world_point) const {
    return world_from_cam.transpose() * (world_point - position);
  }
  Vec3 WorldFromCam(const Vec3& cam_point) const { return world_from_cam * cam_point + position; }
  Quat Quaternion() const { return Quat(world_from_cam).normalized(); }
};

// Normalises q and returns its rotation matrix.
Mat3 RotationFromQuaternion(double qw, double qx, double qy, double qz);

}  // namespace mavloc
