// The evaluation pictures of one flight (issue 7), drawn with OpenCV only:
//   <flight>_topview.png   the flight over the building footprints: true path,
//                          fused path (source=tracked), global fixes, GPS log,
//                          extra paths (pure VO, ...); legend, scale bar, north
//                          arrow, grid in the world CRS (the seed thesis's Fig. 5.9)
//   <flight>_enu.png       E, N, U over time for truth, fused (with its 95% band), fixes
//                          (with 95% error bars) and GPS (Fig. 5.11)
//   <flight>_ellipses.png  the fixes' 95% horizontal error ellipses around the
//                          fixes, with the true positions (Fig. 5.4)
//   <flight>_paths.geojson the same paths and fixes in WGS84 for a GIS (RFC 7946)
//
// Robust by design: rows without a pose, NaN or non-positive covariances,
// missing ground truth, GPS or building model, and empty paths give a message
// in PlotReport::messages and the pictures are still written with what there
// is. The output is deterministic (same inputs, same bytes).
// See docs/evaluation_plots.md.
#pragma once

#include <Eigen/Core>

#include <opencv2/core.hpp>

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "common/dataset_io.h"
#include "common/rotation.h"

namespace mavloc {

// chi-square, 2 degrees of freedom, 95%: the horizontal error ellipse.
constexpr double kChi2_2dof_95 = 5.991;

// A named path in world coordinates, e.g. pure visual odometry. t_s is NaN
// where unknown; a NaN U means "no height".
struct NamedPath {
  std::string name;
  std::vector<long long> frame_ids;
  std::vector<double> t_s;
  std::vector<Vec3> world;  // E, N, U
};

// Everything the pictures show. Any vector may be empty.
struct PlotInputs {
  std::string flight_id = "flight";
  std::string crs = "EPSG:21781";       // the dataset's world CRS (dataset.json)
  std::vector<FrameTruth> truth;        // groundtruth/flights/<id>.csv
  std::vector<FrameRecord> frames;      // frames.csv (GPS log, time stamps)
  std::vector<PoseRecord> poses;        // poses.csv
  std::vector<NamedPath> extra_paths;   // --extra-path NAME=FILE.csv
  // Building triangles projected to the ground plane: three (E, N) corners each.
  std::vector<std::array<Vec2, 3>> building_triangles;
  // Roof outlines (eaves) as ground segments: drawn darker over the fill.
  std::vector<std::array<Vec2, 2>> building_outlines;
};

struct PlotOptions {
  int topview_size_px = 1200;   // longer side of the top view
  int enu_width_px = 1200, enu_height_px = 960;
  int ellipses_size_px = 1000;  // longer side of the ellipse view
  double topview_margin_m = 15;  // around the flight
  // Points farther than this from the true path's box do not widen the top
  // view (one gross fix must not shrink the flight to a dot); they are still
  // drawn, clipped at the border, and counted in the messages.
  double topview_outlier_m = 100;
  // The ellipse view is fitted to the fixes, their true positions and every
  // ellipse whose semi-major axis is at most this (larger ones are clipped).
  double ellipse_fit_max_m = 25;
};

// The colours (BGR) of the pictures, for the legend and the tests.
namespace plot_colour {
inline const cv::Scalar kBackground(250, 250, 250);
inline const cv::Scalar kBuilding(200, 200, 200);
inline const cv::Scalar kBuildingOutline(150, 150, 150);
inline const cv::Scalar kGrid(225, 215, 205);
inline const cv::Scalar kText(30, 30, 30);
inline const cv::Scalar kTruth(0, 150, 0);       // green
inline const cv::Scalar kFused(200, 90, 0);      // blue
inline const cv::Scalar kFusedBand(240, 200, 160);  // light blue: the fused path's 95% band (E, N, U panels)
inline const cv::Scalar kFix(0, 0, 215);         // red
inline const cv::Scalar kGps(0, 140, 255);       // orange
inline const cv::Scalar kEllipse(0, 0, 215);     // red, as the fixes
// Extra paths take these in turn.
inline const cv::Scalar kExtra[4] = {cv::Scalar(180, 0, 180), cv::Scalar(150, 150, 0), cv::Scalar(40, 80, 140),
                                     cv::Scalar(90, 90, 90)};
}  // namespace plot_colour

// A north-up, east-right view of the ground with square pixels: world (E, N)
// to pixel (OpenCV convention, the centre of the top-left pixel is (0, 0)).
struct GroundView {
  cv::Size size_px;
  double e_left_m = 0, n_top_m = 0;  // world at pixel (0, 0)
  double px_per_m = 1;

  cv::Point2d PixelFromWorld(double e_m, double n_m) const {
    return {(e_m - e_left_m) * px_per_m, (n_top_m - n_m) * px_per_m};
  }
  Vec2 WorldFromPixel(const cv::Point2d& p) const { return {e_left_m + p.x / px_per_m, n_top_m - p.y / px_per_m}; }
};

// Fits a view of at most longer_side_px pixels on its longer side around the
// box [lo, hi] (E, N) plus margin_m on each side. A box smaller than 10 m is
// widened to 10 m, so a single point gets a sensible view.
GroundView FitGroundView(Vec2 lo, Vec2 hi, double margin_m, int longer_side_px);

// The view of <flight>_topview.png and of <flight>_ellipses.png for these
// inputs: the pictures are drawn through exactly these mappings.
GroundView TopViewMapping(const PlotInputs& in, const PlotOptions& options = {});
GroundView EllipseViewMapping(const PlotInputs& in, const PlotOptions& options = {});

// The 95% horizontal ellipse of a 2x2 (E, N) covariance: semi-axes (m) and
// the direction of the major axis (degrees clockwise from grid north).
// Returns false (and leaves the outputs alone) if the covariance is not
// finite or not positive definite.
bool HorizontalEllipse95(const Eigen::Matrix2d& cov_en, double* major_m, double* minor_m, double* major_azimuth_deg);

struct PlotReport {
  std::vector<std::string> files;     // written, in order
  std::vector<std::string> messages;  // what was missing or skipped, for the user
};

// True if p (E, N) lies inside (or on the edge of) one of the ground-projected
// building triangles.
bool InsideAnyTriangle(const Vec2& p, const std::vector<std::array<Vec2, 3>>& triangles);
// Issue 7's "no fused position inside a building": the poses (status ok)
// inside a building footprint where the drone, at the same frame's ground
// truth, is not. Frames without ground truth are not counted.
int PosesInsideBuildings(const PlotInputs& in);

// Writes the four files into out_dir (created if needed). Throws InputError
// only if a file cannot be written.
PlotReport WriteEvaluationPlots(const PlotInputs& in, const std::string& out_dir, const PlotOptions& options = {});

// ---- loading ------------------------------------------------------------------

// poses.csv read leniently for the pictures: a row whose pose cannot be read is
// skipped with a message (file:line); empty or NaN covariance cells become NaN.
// Throws InputError (naming the file) if the file is missing, unreadable, or
// lacks the columns frame_id, status, source, E, N, U.
std::vector<PoseRecord> ReadPosesForPlots(const std::string& path, std::vector<std::string>* messages);

// An extra path: CSV with columns frame_id, E, N and optionally U and t_s.
// Throws InputError naming the file.
NamedPath ReadExtraPath(const std::string& name, const std::string& path);

// The building triangles of a cadastral OBJ, projected to the ground plane.
// outlines (optional): the roof edges that belong to a single upward-facing
// triangle, i.e. the eaves (ridges and roof diagonals are shared), matched by
// their ground coordinates to the millimetre.
std::vector<std::array<Vec2, 3>> ReadBuildingFootprints(const std::string& obj_path,
                                                        std::vector<std::array<Vec2, 2>>* outlines = nullptr);

// Loads a dataset's flight for the pictures: dataset.json (crs), the ground
// truth, frames.csv, model/cadastral.obj and poses.csv. A missing optional
// file (truth, frames, model) is a message; a missing or unreadable poses
// file throws InputError naming it. extra_paths: (name, file) pairs.
PlotInputs LoadPlotInputs(const std::string& dataset_dir, const std::string& flight_id, const std::string& poses_path,
                          const std::vector<std::pair<std::string, std::string>>& extra_paths,
                          std::vector<std::string>* messages);

}  // namespace mavloc
