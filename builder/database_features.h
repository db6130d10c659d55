// Database features of one cutout (issue 4, item 6): detect and describe on
// simulated air views of the cutout (builder/view_simulation.h, the
// extractor the runtime uses, so database and query descriptors are of one
// kind), keep only keypoints whose 3D point is valid and not on a depth
// discontinuity, attach the exact 3D point and cap the count.
//
// Depth discontinuity test: for a plane, inverse depth is an affine function
// of the pixel coordinates, so its second differences vanish on any planar
// surface however slanted (a plain depth-gradient threshold would reject
// facades seen at grazing angles, exactly the drone's view). A keypoint is
// kept when every pixel within discontinuity_radius_px has a 3D point and the
// second differences of 1/depth along the rows, columns and both diagonals
// stay below max_inverse_depth_curvature times 1/depth at the keypoint. This
// drops building outlines against the sky or a farther facade (where
// features are plentiful but their 3D point is ambiguous by metres) and keeps
// facade texture, windows and creases of little curvature.
//
// The 3D point is not read from the per-pixel map (nearest pixel: up to half
// a pixel off) but cast anew through the sub-pixel keypoint position.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "builder/coordinate_map.h"
#include "builder/raycaster.h"
#include "builder/view_simulation.h"
#include "common/tile_format.h"
#include "common/features/features.h"

namespace mavloc {

struct DatabaseFeatureOptions {
  FeatureOptions features = DefaultTileFeatureOptions();  // the runtime's extractor settings, recorded in the tile
  ViewSimulationOptions views;           // ASIFT tilts and longitudes
  int max_features_per_cutout = 2000;    // strongest kept (by detector response)
  int discontinuity_radius_px = 2;
  double max_inverse_depth_curvature = 0.05;
  double max_range_m = 2000;             // as the coordinate maps
  std::string Check() const;             // empty if valid, else the reason
};

struct CutoutFeatures {
  std::vector<TileKeypoint> keypoints;   // cutout pixels; view_id = simulated view
  std::vector<uint8_t> descriptors;      // keypoints.size() * kDescriptorStrideBytes, zero padded
  std::vector<Vec3> points_world;        // absolute, double
  // What happened to the detections (counts):
  int detected = 0;
  int rejected_invalid = 0;              // no 3D point (sky, beyond range)
  int rejected_discontinuity = 0;        // on or next to a depth discontinuity
  int dropped_by_cap = 0;
  size_t size() const { return keypoints.size(); }
};

// True if the pixel (rounded) and its neighbourhood pass the test above.
bool OnSmoothSurface(const cv::Mat& depth, int x, int y, int radius_px, double max_inverse_depth_curvature);

// views: e.g. PlanAffineViews(cutout size, options.views). The output is
// deterministic: sorted by response (descending), ties by position.
// mesh: the caster's mesh for double-precision points (coordinate_map.h), or null.
CutoutFeatures ExtractDatabaseFeatures(const cv::Mat& cutout_image, const CoordinateMap& map, const RayCaster& caster,
                                       const std::vector<SimulatedView>& views,
                                       const DatabaseFeatureOptions& options, const Mesh* mesh = nullptr);

// Work-directory cache of the features of a list of cutouts (binary,
// little endian, versioned). Atomic write; Read throws InputError.
void WriteCutoutFeatures(const std::string& path, const std::vector<CutoutFeatures>& cutouts);
std::vector<CutoutFeatures> ReadCutoutFeatures(const std::string& path);

}  // namespace mavloc
