// Database-side view simulation: the air-ground viewpoint gap is bridged
// offline by detecting features on simulated views of each cutout and
// mapping them back to the cutout's pixel coordinates (so each keeps its
// cutout pixel, hence its 3D point).
//
// Affine views follow ASIFT (Morel & Yu, "ASIFT: A new framework for fully
// affine invariant image comparison", SIAM J. Imaging Sciences 2009): a
// rotation by longitude phi, then a tilt t (anti-aliasing blur of
// sigma = 0.8 sqrt(t^2 - 1) px along x, then x subsampled by 1/t), with
// phi stepping by longitude_step_deg / t. Any other warp (e.g. the homography
// of a facade seen from where a drone flies, from the cutout's geometry) is a
// SimulatedView with an explicit sim_from_cutout matrix.
//
// The extractor is the one the runtime uses (common/features/features.h), so
// database and query descriptors are of one kind.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "common/features/features.h"

namespace mavloc {

struct SimulatedView {
  int view_id = 0;              // stored with every keypoint (0: the cutout itself)
  double tilt = 1;              // ASIFT tilt t (1: no tilt); 0 for a generic warp
  double longitude_deg = 0;     // ASIFT longitude phi
  Eigen::Matrix3d sim_from_cutout = Eigen::Matrix3d::Identity();  // pixel map cutout -> view
  int width = 0, height = 0;    // size of the simulated view
  double blur_sigma_px = 0;     // generic warps: isotropic pre-blur of the cutout (anti-aliasing)
};

struct ViewSimulationOptions {
  bool include_original = true;          // view 0: the cutout unwarped
  std::vector<double> tilts = {1.41421356237, 2.0};
  double longitude_step_deg = 72;        // ASIFT's b: phi steps by b / t over [0, 180)
  int max_keypoints_per_view = 600;      // replaces FeatureOptions::max_keypoints per view
  std::string Check() const;             // empty if valid, else the reason
};

// The ASIFT view set for an image of the given size (view ids 0, 1, ...).
std::vector<SimulatedView> PlanAffineViews(int width, int height, const ViewSimulationOptions& options);

// Renders a view of the cutout (anti-aliased) and the mask of the view's
// pixels that come from inside the cutout (and inside valid_mask, if given).
void RenderView(const cv::Mat& cutout, const cv::Mat& valid_mask, const SimulatedView& view,
                cv::Mat* image, cv::Mat* mask);

// Detects and describes on every view, maps keypoints back to cutout pixels
// (keypoints that fall outside the cutout or outside valid_mask are
// dropped), and appends them to out with their view_id. Keypoint size_px is
// scaled by the local area change of the back-mapping; angle_deg is the
// angle in the simulated view. valid_mask: empty, or 8-bit of the cutout's
// size, non-zero where features may lie (e.g. pixels with a 3D point).
// Returns the number of features appended (stops when out is full).
int SimulateAndExtract(const cv::Mat& cutout, const cv::Mat& valid_mask,
                       const std::vector<SimulatedView>& views, int max_keypoints_per_view,
                       const FeatureOptions& feature_options, FeatureSet* out);

}  // namespace mavloc
