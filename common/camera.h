// Camera models of docs/dataset.md#frames-and-conventions: the pinhole with
// OpenCV radial-tangential distortion (k1 k2 p1 p2 k3), the equirectangular
// panorama, and the perspective cutout of a panorama.
#pragma once

#include <array>
#include <opencv2/core.hpp>

#include "common/rotation.h"

namespace mavloc {

// Pinhole camera with OpenCV "radtan" distortion. Pixels follow OpenCV: the
// centre of the top-left pixel is (0, 0).
struct PinholeCamera {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  // OpenCV order: k1, k2, p1, p2, k3. All zero: no distortion.
  std::array<double, 5> dist{0, 0, 0, 0, 0};

  // A centred, undistorted pinhole of the given size and horizontal FOV.
  static PinholeCamera Centred(int width, int height, double hfov_deg);

  bool HasDistortion() const;
  Eigen::Matrix3d K() const;

  // Normalised undistorted image point (x/z, y/z) -> distorted normalised.
  Vec2 Distort(const Vec2& undistorted) const;
  // Inverse of Distort by Gauss-Newton on the 2x2 Jacobian; converges to
  // 1e-12 inside the image for the strong AR.Drone lens (see tests).
  Vec2 Undistort(const Vec2& distorted) const;

  // Camera-frame point -> pixel. Returns false if the point is behind the
  // camera (z <= 0); pixel is still written for z != 0.
  bool Project(const Vec3& point_cam, Vec2* pixel) const;
  // Pixel -> unit ray in the camera frame (z > 0).
  Vec3 Unproject(const Vec2& pixel) const;

  // Maps for cv::remap that turn a raw (distorted) image of this camera into
  // the image of `target` (an undistorted pinhole, often Undistorted()).
  void UndistortionMaps(const PinholeCamera& target, cv::Mat* map_x, cv::Mat* map_y) const;
  // The same intrinsics without distortion.
  PinholeCamera Undistorted() const;
};

// Equirectangular panorama of width x height (width = 2 height).
// Pixel (u, v) looks along longitude phi = ((u+0.5)/W - 0.5) * 360 deg and
// latitude theta = (0.5 - (v+0.5)/H) * 180 deg; its body-frame ray is
// (cos theta sin phi, cos theta cos phi, sin theta).
struct Equirectangular {
  int width = 0;
  int height = 0;

  Vec3 BodyRay(const Vec2& pixel) const;
  // Any non-zero body-frame direction -> pixel; u in [-0.5, W-0.5).
  Vec2 Pixel(const Vec3& body_ray) const;
};

// A perspective view cut out of a panorama: relative yaw a, pitch b, hfov,
// size. f = W / (2 tan(hfov/2)), centred principal point, and
// R_world_from_cam = R_world_from_pano * Rz(-a) * Rx(b) * R_body_from_cam.
struct CutoutSpec {
  double yaw_deg = 0;    // relative to the panorama's forward
  double pitch_deg = 0;  // > 0 looks up
  double hfov_deg = 90;
  int width = 640;
  int height = 360;

  PinholeCamera Camera() const { return PinholeCamera::Centred(width, height, hfov_deg); }
  // Rotation from cutout camera to panorama body.
  Mat3 PanoFromCam() const;
  Mat3 WorldFromCam(const Mat3& world_from_pano) const { return world_from_pano * PanoFromCam(); }
};

}  // namespace mavloc
