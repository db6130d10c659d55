// Geotag refinement of one panorama against the cadastral city model, after
// A. Taneja, L. Ballan, M. Pollefeys, "Registration of spherical panoramic
// images with cadastral 3D models", 3DIMPVT 2012 (the seed's method): the
// model's building/sky outline is rendered from the current pose, the sky is
// segmented in the panorama, and the 6-DoF pose (E, N, U, yaw, pitch, roll)
// is optimised until the two outlines agree.
//
// Here the outline is the skyline: for every panorama column (azimuth in the
// panorama body frame) the elevation of the topmost model point. It is a 1D
// signal per pose, compared column by column with the skyline segmented in the
// image under a robust loss (trees, awnings, signs, balconies that the model
// lacks are the outliers). The model skyline is computed exactly from the
// mesh edges (SkylineModel, sub-pixel, about a millisecond per pose); the
// Embree caster renders the model's sky mask per pixel for the overlays and
// is the reference the exact skyline is tested against.
//
// Usage (builder pipeline, per tile): build one SkylineModel from the
// cadastral mesh and its RayCaster, then call RefinePanoramaPose for each
// panorama; all of it is const and may run on several threads at once.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "common/rotation.h"

namespace mavloc {

struct Mesh;
class RayCaster;

struct RefineOptions {
  // Width (pixels) at which the panorama is analysed for the fine level;
  // larger input is area-downsampled to it. 0: use the input width.
  int analysis_width = 1664;
  // Number of skyline columns at the coarse and the fine level.
  int coarse_columns = 416;
  int fine_columns = 1664;
  // Elevation band (panorama body frame, degrees) in which skylines are
  // searched: the outline lies above the horizon.
  double band_min_elevation_deg = 2;
  double band_max_elevation_deg = 85;
  // Robust scale of the skyline residual (degrees of elevation) at the coarse
  // and the fine level (Cauchy loss).
  double robust_scale_coarse_deg = 2.0;
  double robust_scale_fine_deg = 0.35;
  // The search: how far from the geotag the optimum may lie.
  double max_position_offset_m = 12;
  double max_rotation_offset_deg = 8;
  // Budget of cost evaluations over all levels and restarts.
  int max_evaluations = 6000;
  // Acceptance: a column "agrees" if |model - image skyline| is below this.
  double agree_tolerance_deg = 0.5;
  // Flag the result unrefined if fewer columns than this share agree, or if
  // the median |model - image| skyline residual stays above the limit (on the
  // synthetic worlds good registrations end below 0.12 deg; the two worst of
  // zurich, 0.26 m / 0.46 deg and 0.62 m / 1.65 deg, ended at 0.24 and 0.19).
  double min_score_after = 0.5;
  double max_median_residual_deg = 0.15;
  // Flag unrefined if the pose is weakly observed: the 1-sigma position
  // uncertainty along its weakest direction (from the cost curvature) above this.
  double max_position_sigma_m = 0.5;
  double max_rotation_sigma_deg = 0.5;
  // Flag unrefined if fewer columns than this share have a segmented skyline.
  double min_sky_fraction = 0.25;
  // Neighbouring skyline columns are not independent: the curvature-based
  // covariance is inflated by this many columns per independent measurement.
  double correlated_columns = 32;

  // Empty if the options are usable, else the reason.
  std::string Check() const;
};

struct RefineReport {
  bool refined = false;   // false: keep the geotag (`reason` says why)
  std::string reason;     // "ok", or why the result was not accepted
  // Share of skyline columns (fine level, [0, 1]) where model and image
  // skylines agree within agree_tolerance_deg, at the initial and final pose.
  double score_before = 0;
  double score_after = 0;
  // Median |model - image| skyline elevation over valid columns, degrees.
  double median_residual_before_deg = 0;
  double median_residual_after_deg = 0;
  int iterations = 0;     // cost evaluations, all levels
  // world_from_pano poses; as in PanoramaTruth, Pose::world_from_cam holds the
  // rotation from the panorama BODY frame to the world. `final` is the pose to
  // use: the optimum if refined, else `initial`. `optimised` is the optimum
  // found in any case (for diagnostics).
  Pose initial;
  Pose final;
  Pose optimised;
  // 1-sigma uncertainty from the curvature of the cost at the optimum:
  // weakest position direction (metres) and weakest rotation (degrees).
  double position_sigma_m = 0;
  double rotation_sigma_deg = 0;
  Vec3 weakest_direction = Vec3::Zero();  // unit (E, N, U) of position_sigma_m
  double seconds = 0;
};

// The model side: mesh edges re-centred on a double origin (for the exact
// skyline) and the Embree caster (for per-pixel masks). Keeps a reference to
// the caster, which must outlive it.
class SkylineModel {
 public:
  SkylineModel(const Mesh& mesh, const RayCaster& caster);

  const RayCaster& caster() const { return *caster_; }
  const Vec3& local_origin() const { return origin_; }

  // Skyline of the model seen from world_from_pano: for each of `columns`
  // columns (column j looks along body azimuth ((j+0.5)/columns - 0.5)*360
  // deg, the equirectangular convention), the elevation (degrees, panorama
  // body frame) of the topmost model point, or NaN where nothing of the
  // model lies above band_min_elevation_deg. Writes `columns` values.
  void Skyline(const Pose& world_from_pano, int columns, double band_min_elevation_deg,
               double* elevation_deg) const;

 private:
  struct Edge {
    Vec3 a, b;  // relative to origin_
  };
  std::vector<Edge> edges_;
  Vec3 origin_ = Vec3::Zero();
  const RayCaster* caster_;
};

// The model's sky mask rendered with Embree, per pixel of an equirectangular
// image width x (width/2), for rows whose latitude lies in
// [band_min_elevation_deg, 90]: 255 where the pixel ray hits the model, 0
// where it sees sky; rows below the band are 128 (not rendered). Uses all
// hardware threads.
cv::Mat RenderModelMask(const RayCaster& caster, const Pose& world_from_pano, int width,
                        double band_min_elevation_deg);

// Refines one panorama's pose. equirect_bgr: the stitched panorama (8-bit
// BGR, width = 2 height). Bad input (empty, wrong aspect) gives
// refined=false with the reason; it does not throw. If overlay pointers are
// given they receive the panorama (at analysis_width) with the model outline
// drawn at the initial and the final pose (and the segmented sky line).
RefineReport RefinePanoramaPose(const cv::Mat& equirect_bgr, const Pose& world_from_pano_initial,
                                const SkylineModel& model, const RefineOptions& options,
                                cv::Mat* overlay_before = nullptr, cv::Mat* overlay_after = nullptr);

// One row per panorama: pano_id, refined, reason, score_before, score_after,
// residual_before_deg, residual_after_deg, iterations, the optimised pose
// (E, N, U, qw, qx, qy, qz, yaw_deg, pitch_deg, roll_deg), the change from
// the initial pose (dpos_m, drot_deg), position_sigma_m, rotation_sigma_deg,
// seconds. Atomic.
void WriteRefineReport(const std::string& csv_path,
                       const std::vector<std::pair<std::string, RefineReport>>& reports);

}  // namespace mavloc
