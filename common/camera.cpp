#include "common/camera.h"

#include <cmath>

namespace mavloc {

PinholeCamera PinholeCamera::Centred(int width, int height, double hfov_deg) {
  PinholeCamera c;
  c.width = width;
  c.height = height;
  c.fx = c.fy = width / (2.0 * std::tan(DegToRad(hfov_deg) / 2.0));
  c.cx = width / 2.0 - 0.5;
  c.cy = height / 2.0 - 0.5;
  return c;
}

bool PinholeCamera::HasDistortion() const {
  for (double d : dist)
    if (d != 0.0) return true;
  return false;
}

Eigen::Matrix3d PinholeCamera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Vec2 PinholeCamera::Distort(const Vec2& p) const {
  const double x = p.x(), y = p.y();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (dist[0] + r2 * (dist[1] + r2 * dist[4]));
  const double p1 = dist[2], p2 = dist[3];
  return {x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
          y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y};
}

Vec2 PinholeCamera::Undistort(const Vec2& d) const {
  if (!HasDistortion()) return d;
  const double k1 = dist[0], k2 = dist[1], p1 = dist[2], p2 = dist[3], k3 = dist[4];
  Vec2 p = d;
  for (int iter = 0; iter < 50; ++iter) {
    const double x = p.x(), y = p.y();
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dradial_dr2 = k1 + r2 * (2 * k2 + 3 * k3 * r2);
    const Vec2 residual = Distort(p) - d;
    if (residual.squaredNorm() < 1e-30) break;
    Eigen::Matrix2d j;
    j(0, 0) = radial + 2 * x * x * dradial_dr2 + 2 * p1 * y + 6 * p2 * x;
    j(0, 1) = 2 * x * y * dradial_dr2 + 2 * p1 * x + 2 * p2 * y;
    j(1, 0) = 2 * x * y * dradial_dr2 + 2 * p1 * x + 2 * p2 * y;
    j(1, 1) = radial + 2 * y * y * dradial_dr2 + 6 * p1 * y + 2 * p2 * x;
    const Vec2 step = j.partialPivLu().solve(residual);
    p -= step;
    if (step.squaredNorm() < 1e-30) break;
  }
  return p;
}

bool PinholeCamera::Project(const Vec3& pc, Vec2* pixel) const {
  if (pc.z() == 0.0) return false;
  const Vec2 d = Distort(Vec2(pc.x() / pc.z(), pc.y() / pc.z()));
  *pixel = Vec2(fx * d.x() + cx, fy * d.y() + cy);
  return pc.z() > 0.0;
}

Vec3 PinholeCamera::Unproject(const Vec2& pixel) const {
  const Vec2 u = Undistort(Vec2((pixel.x() - cx) / fx, (pixel.y() - cy) / fy));
  return Vec3(u.x(), u.y(), 1.0).normalized();
}

PinholeCamera PinholeCamera::Undistorted() const {
  PinholeCamera c = *this;
  c.dist = {0, 0, 0, 0, 0};
  return c;
}

void PinholeCamera::UndistortionMaps(const PinholeCamera& target, cv::Mat* map_x, cv::Mat* map_y) const {
  map_x->create(target.height, target.width, CV_32F);
  map_y->create(target.height, target.width, CV_32F);
  for (int v = 0; v < target.height; ++v) {
    float* mx = map_x->ptr<float>(v);
    float* my = map_y->ptr<float>(v);
    for (int u = 0; u < target.width; ++u) {
      Vec2 src;
      Project(target.Unproject(Vec2(u, v)), &src);
      mx[u] = static_cast<float>(src.x());
      my[u] = static_cast<float>(src.y());
    }
  }
}

Vec3 Equirectangular::BodyRay(const Vec2& px) const {
  const double phi = ((px.x() + 0.5) / width - 0.5) * 2.0 * kPi;
  const double theta = (0.5 - (px.y() + 0.5) / height) * kPi;
  return Vec3(std::cos(theta) * std::sin(phi), std::cos(theta) * std::cos(phi), std::sin(theta));
}

Vec2 Equirectangular::Pixel(const Vec3& ray) const {
  const Vec3 r = ray.normalized();
  const double phi = std::atan2(r.x(), r.y());
  const double theta = std::asin(std::clamp(r.z(), -1.0, 1.0));
  double u = (phi / (2.0 * kPi) + 0.5) * width - 0.5;
  if (u >= width - 0.5) u -= width;
  const double v = (0.5 - theta / kPi) * height - 0.5;
  return {u, v};
}

Mat3 CutoutSpec::PanoFromCam() const {
  return RotZ(-DegToRad(yaw_deg)) * RotX(DegToRad(pitch_deg)) * BodyFromCamDefault();
}

}  // namespace mavloc
