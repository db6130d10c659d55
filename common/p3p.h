// P3P: the camera pose from three 2D-3D correspondences (minimal solver).
//
// Method: Lambda Twist, M. Persson and K. Nordberg, "Lambda Twist: An
// Accurate Fast Robust Perspective Three Point (P3P) Solver", ECCV 2018.
//
// Unknowns: the depths lambda_i > 0 of the three points along their unit
// bearings y_i, so that the camera-frame points are lambda_i y_i. Rigidity
// gives three quadrics
//   lambda_i^2 + lambda_j^2 - 2 b_ij lambda_i lambda_j = a_ij,
//   b_ij = y_i . y_j,  a_ij = |X_i - X_j|^2,   (ij) in {12, 13, 23}.
// Eliminating the a_ij pairwise gives two homogeneous conics D1, D2 in
// lambda; a real root gamma of the cubic det(D1 + gamma D2) = 0 makes the
// pencil member degenerate (a pair of planes through the origin), each plane
// cuts a conic in two rays, the a_ij fix the scale: up to 4 solutions. The
// depths are polished by Gauss-Newton on the three quadrics, and the pose
// follows from the two congruent triangles.
//
// Preconditions: bearings of unit length (any direction, also behind the
// image plane is allowed by the maths but only lambda > 0 is returned), the
// three world points distinct and not collinear (else 0 solutions).
#pragma once

#include <array>

#include "common/rotation.h"

namespace mavloc {

// The rigid transform x_cam = rotation * x_world + translation, the form the
// solvers produce. Pose (rotation.h) is its inverse view: world_from_cam and
// the camera centre.
struct CamFromWorld {
  Mat3 rotation = Mat3::Identity();
  Vec3 translation = Vec3::Zero();

  Vec3 Apply(const Vec3& x_world) const { return rotation * x_world + translation; }
  Pose ToPose() const { return Pose{rotation.transpose(), -rotation.transpose() * translation}; }
  static CamFromWorld FromPose(const Pose& p) {
    return CamFromWorld{p.world_from_cam.transpose(), -p.world_from_cam.transpose() * p.position};
  }
};

constexpr int kP3PMaxSolutions = 4;
using P3PSolutions = std::array<CamFromWorld, kP3PMaxSolutions>;

// bearings: unit vectors in the camera frame; points_world: the matching
// world points. Writes the solutions (all with positive depths) to
// solutions[0..count) and returns count in [0, 4].
int SolveP3P(const std::array<Vec3, 3>& bearings, const std::array<Vec3, 3>& points_world,
             P3PSolutions* solutions);

}  // namespace mavloc
