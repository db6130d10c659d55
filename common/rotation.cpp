#include "common/rotation.h"

#include <algorithm>
#include <cmath>

namespace mavloc {

Mat3 RotX(double a) {
  const double c = std::cos(a), s = std::sin(a);
  Mat3 r;
  r << 1, 0, 0, 0, c, -s, 0, s, c;
  return r;
}

Mat3 RotY(double a) {
  const double c = std::cos(a), s = std::sin(a);
  Mat3 r;
  r << c, 0, s, 0, 1, 0, -s, 0, c;
  return r;
}

Mat3 RotZ(double a) {
  const double c = std::cos(a), s = std::sin(a);
  Mat3 r;
  r << c, -s, 0, s, c, 0, 0, 0, 1;
  return r;
}

Mat3 WorldFromBody(const YawPitchRoll& ypr) {
  return RotZ(-DegToRad(ypr.yaw_deg)) * RotX(DegToRad(ypr.pitch_deg)) * RotY(DegToRad(ypr.roll_deg));
}

YawPitchRoll YawPitchRollFromWorldFromBody(const Mat3& r) {
  // forward = R * (0,1,0) = (sin y cos p, cos y cos p, sin p);
  // bottom row of R = (-cos p sin r, sin p, cos p cos r).
  YawPitchRoll out;
  const double sp = std::clamp(r(2, 1), -1.0, 1.0);
  out.pitch_deg = RadToDeg(std::asin(sp));
  const double cp = std::sqrt(std::max(0.0, 1.0 - sp * sp));
  if (cp > 1e-9) {
    out.yaw_deg = RadToDeg(std::atan2(r(0, 1), r(1, 1)));
    out.roll_deg = RadToDeg(std::atan2(-r(2, 0), r(2, 2)));
  } else {
    // Gimbal lock: forward is vertical. Set roll = 0 and read yaw from the
    // body's x axis, R*(1,0,0) = Rz(-y)*(1,0,0) = (cos y, -sin y, 0).
    out.roll_deg = 0;
    out.yaw_deg = RadToDeg(std::atan2(-r(1, 0), r(0, 0)));
  }
  out.yaw_deg = WrapDeg180(out.yaw_deg);
  return out;
}

Mat3 BodyFromCamDefault() {
  Mat3 r;
  r << 1, 0, 0, 0, 0, 1, 0, -1, 0;
  return r;
}

Mat3 WorldFromCamFromBody(const Mat3& world_from_body) { return world_from_body * BodyFromCamDefault(); }
Mat3 WorldFromBodyFromCam(const Mat3& world_from_cam) {
  return world_from_cam * BodyFromCamDefault().transpose();
}

double WrapDeg180(double deg) {
  double d = std::fmod(deg, 360.0);
  if (d <= -180.0) d += 360.0;
  if (d > 180.0) d -= 360.0;
  return d;
}

double RotationAngleDeg(const Mat3& a, const Mat3& b) {
  const Mat3 d = a.transpose() * b;
  const double c = std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0);
  // acos is ill-conditioned near 0; use the sine from the skew part too.
  const double s = 0.5 * Vec3(d(2, 1) - d(1, 2), d(0, 2) - d(2, 0), d(1, 0) - d(0, 1)).norm();
  return RadToDeg(std::atan2(s, c));
}

Mat3 RotationFromQuaternion(double qw, double qx, double qy, double qz) {
  return Quat(qw, qx, qy, qz).normalized().toRotationMatrix();
}

}  // namespace mavloc
