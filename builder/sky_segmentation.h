// Sky segmentation of an equirectangular street panorama, for the geotag
// refinement (builder/refine.h): which pixels of the upper band see sky, and
// per column the image skyline, the elevation of the lowest sky pixel that is
// still connected to the zenith.
//
// Sky here is the smooth region: a gradient with soft clouds and sun glow,
// without edges. The method: a mask of low local contrast (colour gradient
// under a threshold), its connected components that reach the top rows (the
// zenith sees sky in a street), then per column the first run of non-sky
// rows from the top. The boundary is placed to sub-pixel precision by
// area: in the rows across the edge, each pixel's share of sky is its colour's
// position between the sky colour above and the building colour below, and
// the boundary lies that many rows below the last pure sky row (exact for
// box-filtered pixels, which is what antialiased renders and area
// downsampling give). Trees, awnings, signs that the model lacks are not
// removed here: the refinement's robust loss treats them as outliers.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace mavloc {

struct SkySegmentationOptions {
  // Colour gradient magnitude (Sobel 3x3 on a slightly smoothed image, 8-bit
  // units, max over channels) under which a pixel may be sky.
  double max_sky_gradient = 24;
  // Components must contain a pixel at latitude >= this (degrees) to be sky.
  double seed_min_elevation_deg = 70;
  // A column's skyline is the first run of at least this many non-sky rows.
  int min_building_rows = 3;
  // Minimum colour distance (8-bit RGB units) between the sky just above and
  // the building just below for sub-pixel placement; weaker edges keep the
  // pixel boundary and are flagged weak.
  double min_edge_contrast = 12;
};

struct SkyLine {
  int width = 0, height = 0;  // of the analysed equirectangular image
  // Per column: elevation (degrees) of the sky/building boundary; the band
  // minimum where sky reaches down to it; NaN where the column is unusable
  // (no sky at the top: under a tree or an awning).
  std::vector<double> elevation_deg;
  // Per column: true where the boundary edge had too little contrast.
  std::vector<bool> weak;
  cv::Mat sky_mask;  // 8-bit, 255 = sky, rows of the band only (height rows, below the band 0)
  double valid_fraction = 0;  // share of columns with a finite elevation
};

// equirect_bgr: 8-bit BGR, width = 2 height. Rows below
// band_min_elevation_deg are not analysed. Throws std::invalid_argument for
// an empty or non-2:1 image (the caller reports it).
SkyLine SegmentSky(const cv::Mat& equirect_bgr, double band_min_elevation_deg,
                   const SkySegmentationOptions& options = {});

}  // namespace mavloc
