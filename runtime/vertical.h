// The camera's tilt (pitch and roll) from the vertical vanishing point of a
// frame: the drone has no IMU attitude in frames.csv, so between global
// fixes its pitch and roll come from chained VO rotations, and those drift
// (small's flight_00 frames 40-57: the five-point rotation took the drone's
// slow climb, 8 cm a step in front of one facade, for a pitch of 0.5-0.8
// deg a step, 7.7 deg after 10 steps, while the yaw stayed within 1 deg).
// Building edges are vertical; every image line of a vertical 3D line
// passes through the vertical vanishing point, whose direction in the
// camera is the world's up. One frame's edges measure that direction
// absolutely, without drift (the "Manhattan world" cue of urban vision:
// J. Kosecka, W. Zhang, "Video compass", ECCV 2002; J.-C. Bazin et al.,
// "Rotation estimation and vanishing point extraction by omnidirectional
// vision in urban environment", IJRR 2012).
//
// Two halves, for the two pipeline threads:
//  - VerticalEdgeSampler (front end, beside the features, while the
//    undistorted image exists): Scharr gradients (Sobel's 3x3 angular bias
//    gave 1 deg at 15 deg tilt); in every 8 x 8 cell of the
//    valid (mask) area, the edge pixels whose image line is within
//    max_line_tilt_deg of the image's vertical (a forward or sideways
//    looking camera; a nadir camera gets no samples and no measurement)
//    make one sample: their structure tensor's main axis (the edge normal,
//    averaged along the edge: one pixel's gradient direction is off by
//    degrees) at their centroid, if coherent (one edge direction).
//  - VerticalEstimator (tracking stage, which knows the predicted tilt):
//    each sample's edge line l (through the pixel, normal to its gradient)
//    in normalised coordinates is the normal of the plane through the
//    camera centre and the 3D edge; a vertical edge has l . up = 0. Samples
//    within the gate of the predicted up are fitted by iteratively
//    reweighted least squares (Cauchy weights): up is the eigenvector of
//    the smallest eigenvalue of sum w l l^T. Its covariance is the residual
//    variance times the inverse of that sum on up's tangent plane, inflated
//    by the cells an edge spans (one edge fills several cells, so they are
//    not independent samples).
//
// Fixed capacity: the sampler's gradient images and the sample buffer are
// allocated once; Estimate allocates nothing.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "common/camera.h"
#include "common/rotation.h"

namespace mavloc {

struct VerticalOptions {
  int cell_px = 8;                    // one sample per cell
  double min_gradient = 240;          // Scharr 3x3 magnitude (gain 32: about a 15-level step over 2 px)
  double max_line_tilt_deg = 35;      // image lines farther from the image vertical are not sampled
  int min_cell_pixels = 4;            // edge pixels a cell needs for a sample
  double min_coherence = 0.8;         // (l1 - l2) / (l1 + l2) of the cell's structure tensor
  int min_support = 40;               // samples within 3 sigma of the fit: fewer, no measurement
  double residual_sigma_deg = 0.5;    // Cauchy scale of the line residuals
  double cells_per_edge = 4;          // covariance inflation (dependent samples along one edge)
  double min_sigma_deg = 0.2;         // the measurement's sigma is never claimed below this
};

// One cell's edge: position (undistorted pixels) and unit normal (the
// intensity gradient's direction).
struct EdgeSample {
  float x = 0, y = 0, gx = 0, gy = 0;
};

// A frame's samples; capacity reserved for the camera's cell count.
struct EdgeSamples {
  std::vector<EdgeSample> samples;
  int count = 0;
  void Reserve(int width, int height, int cell_px);
  void Clear() { count = 0; }
};

class VerticalEdgeSampler {
 public:
  VerticalEdgeSampler(int width, int height, const VerticalOptions& options = {});
  // gray: 8-bit undistorted image (width x height); mask: 8-bit, nonzero
  // where the image is valid, or empty (all valid). Writes *out (its
  // capacity must come from EdgeSamples::Reserve with the same size).
  void Sample(const cv::Mat& gray, const cv::Mat& mask, EdgeSamples* out);
  const VerticalOptions& options() const { return options_; }
  // The sample count EdgeSamples::Reserve gives for this image size.
  size_t capacity() const;

 private:
  VerticalOptions options_;
  cv::Mat gx_, gy_;  // CV_16S, allocated once
};

struct VerticalEstimate {
  bool valid = false;
  Vec3 up_in_cam = Vec3::UnitZ();  // unit: the world's up in camera axes
  Mat3 covariance = Mat3::Zero();  // of up_in_cam (rad^2, rank 2, on its tangent plane)
  double sigma_rad = 0;            // sqrt of the covariance's largest eigenvalue
  int support = 0;                 // samples within 3 residual sigma of the fit
};

class VerticalEstimator {
 public:
  explicit VerticalEstimator(const VerticalOptions& options = {}) : options_(options) {}
  // camera: the undistorted pinhole of the samples; predicted_up_in_cam:
  // the tracker's; gate_rad: largest tilt error to look for (samples with
  // a residual beyond it against the prediction are not used).
  VerticalEstimate Estimate(const EdgeSamples& samples, const PinholeCamera& camera, const Vec3& predicted_up_in_cam,
                            double gate_rad) const;

 private:
  VerticalOptions options_;
};

}  // namespace mavloc
