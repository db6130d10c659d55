// EPnP: the camera pose from n >= 4 2D-3D correspondences, non-iterative.
//
// Method: V. Lepetit, F. Moreno-Noguer, P. Fua, "EPnP: An Accurate O(n)
// Solution to the PnP Problem", IJCV 81(2), 2009.
//
// Every world point is an affine combination X_i = sum_j alpha_ij C_j of
// control points C_j (the centroid and the principal axes of the points).
// The camera-frame control points c_j then satisfy, per normalised image
// point (u_i, v_i), the two linear equations
//   sum_j alpha_ij (c_j.x - u_i c_j.z) = 0,  sum_j alpha_ij (c_j.y - v_i c_j.z) = 0,
// i.e. M c = 0 with M of size 2n x 3J. c lies in the span of the few
// smallest eigenvectors of M^T M (3J x 3J, accumulated directly: O(n), no
// 2n-row matrix); the coefficients come from the preserved control-point
// distances (the paper's N = 1, 2, 3 linearisations), refined by
// Gauss-Newton on those distances. The pose is the rigid alignment of the
// world and camera control points; the candidate with the smallest
// reprojection error wins.
//
// Exactly 4 points: non-planar ones leave a 4-dimensional null space,
// beyond the N <= 3 linearisations implemented; the P3P solutions of the
// four triplets (p3p.h) join the candidates there.
//
// Planar scenes (facades): when the points are (nearly) coplanar, J = 3
// control points in the plane are used (9 unknowns), as the paper suggests;
// for nearly coplanar points both variants run and the better one is kept.
//
// Preconditions: n >= 4, z > 0 for the true camera-frame points, world points
// not all collinear. No heap allocation (fixed-size Eigen only); the input
// arrays are read twice, nothing is copied.
#pragma once

#include "common/p3p.h"

namespace mavloc {

// points_normalized[i] = (x/z, y/z) of the undistorted image point,
// points_world[i] its world point. If indices is not null, the solver uses
// correspondences indices[0..n) only; else 0..n-1. Returns false (and leaves
// *cam_from_world untouched) for n < 4, non-finite input or a degenerate
// configuration.
bool SolveEPnP(const Vec2* points_normalized, const Vec3* points_world, const int* indices, int n,
               CamFromWorld* cam_from_world);

}  // namespace mavloc
