// Relative pose of a calibrated camera between two frames (monocular visual
// odometry): the five-point minimal solver inside the project's LO-RANSAC
// (common/ransac.h), cheirality to pick (R, t) from each essential matrix, a
// Levenberg-Marquardt refinement of the Sampson error on the inliers, and
// the covariance of the motion from the refinement's Jacobian.
//
// Convention: cam2_from_cam1 = (R, t), a point X1 in camera 1 is
// X2 = R X1 + t in camera 2; E = [t]x R and x2^T E x1 = 0 for normalised
// image points x = (x/z, y/z, 1). The translation has unit norm (monocular:
// its scale is unobservable here; runtime/tracker.h estimates it). The
// centre of camera 2 in camera 1 is -R^T t.
//
// Methods:
//  - Five-point solver: H. Stewenius, C. Engels, D. Nister, "Recent
//    developments on direct relative orientation", ISPRS J. 2006 (after
//    D. Nister, "An efficient solution to the five-point relative pose
//    problem", PAMI 2004): E = x X + y Y + z Z + W from the 4-dimensional
//    null space of the 5x9 epipolar constraints, the ten cubic constraints
//    det(E) = 0 and 2 E E^T E - tr(E E^T) E = 0 in the 20 monomials of
//    degree <= 3, Gauss-Jordan elimination of the ten cubic monomials, the
//    10x10 action matrix of multiplication by x on the quotient basis
//    {x^2, xy, xz, y^2, yz, z^2, x, y, z, 1}, and its real eigenvectors.
//  - Decomposition E -> (R, t): R. Hartley, A. Zisserman, "Multiple View
//    Geometry", 2nd ed., sec. 9.6.2; the one of four with the sample points
//    in front of both cameras (cheirality).
//  - Sampson error: Hartley & Zisserman sec. 11.4.3 (first-order geometric
//    error), in pixels through the focal length.
//  - Covariance: sigma^2 (J^T J)^-1 of the refinement's signed Sampson
//    residuals over the 5 parameters (rotation increment omega, two tangent
//    directions of t). tests/tracking_test.cpp checks its consistency by
//    repeated noisy trials; see docs/tracking.md.
//
// Degenerate input: with (almost) no parallax, e.g. a pure rotation, every
// essential matrix [t]x R with the right R fits the data and the translation
// is meaningless. After the RANSAC the estimator fits a rotation-only model
// (x2 ~ R x1, W. Kabsch / G. Wahba closed form) to the inliers; if it
// explains nearly as many of them (rotation_only_inlier_ratio) the result is
// kNoParallax: the rotation is valid, the translation is not. The rotation
// model is refitted on its own inliers (outliers that happen to fit some
// [t]x R must not pull it). Coplanar points with translation are valid
// input for the five-point solver, but a plane has two motions that explain
// every point (Hartley & Zisserman sec. 13.4; a facade filling the view is
// such a scene): after the RANSAC, minimal solutions from random inlier
// samples are scored, and a motion that differs from the best (more than
// 2 deg in rotation or 10 deg in translation) with at least
// ambiguity_support_ratio of its support marks the result ambiguous. A
// prior motion (the previous frame's VO) picks the closer of the two; without
// one the result stays ambiguous and its caller should not trust it.
//
// Zero heap allocation after construction: RelativePoseEstimator holds every
// buffer for up to max_correspondences matches; the minimal solver and the
// refinement use fixed-size Eigen matrices only.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "common/ransac.h"
#include "common/rotation.h"

namespace mavloc {

using Mat5 = Eigen::Matrix<double, 5, 5>;
using Vec5 = Eigen::Matrix<double, 5, 1>;
using RowVec5 = Eigen::Matrix<double, 1, 5>;

// A relative motion cam2_from_cam1 with |t| = 1 and its essential matrix.
struct RelativeMotion {
  Mat3 rotation = Mat3::Identity();  // cam2_from_cam1
  Vec3 translation = Vec3::UnitZ();  // unit norm
  Mat3 essential = Mat3::Zero();     // [t]x R
};

constexpr int kFivePointMaxSolutions = 10;

// Essential matrices from five correspondences x1[i] <-> x2[i] (normalised
// image points, or bearings: only their directions matter). Writes up to 10
// into *out (each scaled to unit Frobenius norm); returns the count (0 if
// the constraints are degenerate). No allocation.
int SolveFivePointEssential(const Vec3* x1, const Vec3* x2, std::array<Mat3, kFivePointMaxSolutions>* out);

// Decomposes E into the (R, t) that puts the most of the given points in
// front of both cameras; returns that count (0: none works).
int DecomposeEssential(const Mat3& essential, const Vec3* x1, const Vec3* x2, int n, RelativeMotion* out);

// Depths (d1, d2) of a point seen along x1 and x2 (any scale) with
// d2 x2 = d1 R x1 + t, least squares (mid-point); false if the rays are parallel.
bool TriangulateDepths(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double* d1, double* d2);

// Squared Sampson error of x1 <-> x2 (homogeneous normalised points, z = 1)
// in normalised units^2.
double SampsonErrorSquared(const Mat3& essential, const Vec3& x1, const Vec3& x2);

// Parametrisation of the refinement around (R, t): R' = R exp([omega]x),
// t' = normalise(t + b1 d1 + b2 d2) with (b1, b2) an orthonormal basis of the
// plane orthogonal to t (TangentBasis). params = (omega, d1, d2).
void TangentBasis(const Vec3& t, Vec3* b1, Vec3* b2);
RelativeMotion ApplyRelativeIncrement(const RelativeMotion& m, const Vec5& params);
// The signed Sampson residual r = x2^T E x1 / sqrt(|(E x1)_12|^2 + |(E^T x2)_12|^2)
// (normalised units) and its analytic derivative with respect to params at 0.
double SampsonResidual(const Mat3& essential, const Vec3& x1, const Vec3& x2);
double SampsonResidualWithJacobian(const RelativeMotion& m, const Vec3& x1, const Vec3& x2, RowVec5* jacobian);

enum class RelativePoseStatus : uint8_t {
  kOk = 0,
  kNoParallax,     // a rotation-only model explains the data: rotation valid, translation not
  kTooFewPoints,   // fewer than 5 correspondences, or too few inliers
  kInvalidInput,   // non-finite points, bad options, null buffers
  kCapacity,       // more correspondences than the preallocated buffers
  kFailed,         // RANSAC found no supported model (or the deadline hit first)
};
const char* ToString(RelativePoseStatus status);

struct RelativePoseOptions {
  double max_error_px = 2.0;      // Sampson inlier threshold (about 3 sigma: tighter truncates inliers)
  double focal_px = 558.0;        // converts normalised errors to pixels
  RansacOptions ransac;           // ransac.max_error is overwritten by max_error_px
  int min_inliers = 15;           // fewer: kTooFewPoints
  int lo_refine_iterations = 3;   // LM iterations inside the local optimisation
  int final_refine_iterations = 10;
  double sigma_px = 0.7;          // image noise of the covariance; <= 0: from the residuals
  // kNoParallax when the rotation-only model (threshold max_error_px in
  // reprojection) keeps at least this share of the essential inliers.
  double rotation_only_inlier_ratio = 0.9;
  int ambiguity_samples = 16;            // inlier samples searched for a second motion; 0: off
  double ambiguity_support_ratio = 0.9;  // a second motion with this share of the support: ambiguous
  // A VerticalPair farther from the RANSAC's motion than this (2 dof, on
  // the pair's own covariance) is not used: a wrong vanishing point.
  double vertical_gate_chi2 = 25.0;

  // Empty if valid, else the reason (names the field).
  std::string Check() const;
};

struct RelativePoseResult {
  RelativePoseStatus status = RelativePoseStatus::kFailed;
  RansacTermination termination = RansacTermination::kDegenerate;
  int iterations = 0;
  int num_inliers = 0;
  int rotation_only_inliers = 0;  // inliers of the rotation-only model
  bool ambiguous = false;         // a second motion explains the data about as well (planar scene)
  bool resolved_by_prior = false; // ... and the prior picked one of the two
  bool vertical_used = false;     // the VerticalPair constrained the refinement
  RelativeMotion motion;          // translation valid only for kOk
  double rms_px = 0;              // RMS Sampson error of the inliers, pixels
  bool covariance_valid = false;
  // Covariance of (omega rad, d1, d2) around motion (ApplyRelativeIncrement);
  // the 3x3 rotation block applies to kNoParallax too (rotation-only fit).
  Mat5 covariance = Mat5::Zero();
  Mat3 translation_covariance = Mat3::Zero();  // of the unit t, = B C_d B^T
};

// How the camera-centre motion c = -R^T t (unit baseline, camera-1 axes) of
// an estimate co-varies with its rotation: dc/d omega along the estimate's
// own correlations, [c]x - R^T B C_d,omega C_omega,omega^-1 from the (omega,
// d1, d2) covariance (B the tangent basis of t). In a narrow view of a
// near-planar scene a pitch and a climb move the image alike, and this is
// the direction in which the five-point trades one for the other; when
// another sensor corrects the rotation by omega, c moves by about this times
// omega (Tracker::UpdateVertical). False (and *out zero) without a valid
// covariance or for a non-kOk result.
bool CentreMotionPerRotation(const RelativePoseResult& result, Mat3* out);

// The world's up seen in both frames (runtime/vertical.h: the vertical
// vanishing point), unit vectors in camera axes with their covariances
// (rad^2, rank 2). A motion must carry up1 onto up2: R up1 = up2. The
// final refinement adds that as two residuals (the tangent components of
// R up1 - up2 at up2, weighted by the two covariances), so the
// rotation/translation ambiguity of a narrow view of a near-planar scene
// (a climb taken for a pitch, small's flight_00 frames 40-57) is resolved
// by the vertical instead of by the noise; the covariance includes them.
struct VerticalPair {
  Vec3 up1 = Vec3::UnitZ(), up2 = Vec3::UnitZ();
  Mat3 cov1 = Mat3::Zero(), cov2 = Mat3::Zero();
};

class RelativePoseEstimator {
 public:
  explicit RelativePoseEstimator(int max_correspondences);

  int capacity() const { return capacity_; }

  // x1[i] <-> x2[i] normalised undistorted image points of frames 1 and 2.
  // inlier_mask (n entries, caller-owned) receives 1 for inliers. prior
  // (nullable): the expected motion, to resolve a planar ambiguity (a zero
  // prior translation: compare the rotations only). Never
  // throws, never allocates; deterministic for a given rng state.
  // vertical (nullable): both frames' up, used by the final refinement
  // unless the RANSAC's motion disagrees with it beyond the gate
  // (vertical_gate_chi2 against the two covariances);
  // RelativePoseResult::vertical_used says whether it was.
  RelativePoseResult Estimate(const Vec2* x1, const Vec2* x2, int n, const RelativePoseOptions& options,
                              SteadyTime deadline, uint64_t& rng, uint8_t* inlier_mask,
                              const RelativeMotion* prior = nullptr, const VerticalPair* vertical = nullptr);

 private:
  int capacity_;
  std::vector<Vec3> h1_, h2_;  // homogeneous (x, y, 1)
  std::vector<int> index_buffer_;
  std::vector<int> inliers_;
  std::vector<uint8_t> mask_;
};

}  // namespace mavloc
