// Stitching: one equirectangular image per panorama from the provider's tiles
// (docs/dataset.md#dataset-layout), or the already stitched <pano_id>.jpg.
//
// Tiles at zoom z: the panorama is W = 416 * 2^z by H = W / 2 pixels, cut
// into ceil(W/512) x ceil(H/512) tiles of exactly 512 x 512 pixels named
// tiles/<pano_id>/<z>/<col>_<row>.jpg; the part of an edge tile beyond W or
// H is padding and is cropped away. A missing, unreadable or wrongly sized
// tile refuses the whole panorama (InputError naming the panorama and the
// tile): the caller skips it and goes on with the rest.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/dataset_io.h"

namespace mavloc {

inline constexpr int kPanoramaTilePx = 512;
inline constexpr int kPanoramaZoom0WidthPx = 416;

// Size of the stitched panorama at a zoom level (width = 416 * 2^zoom).
cv::Size PanoramaSizeAtZoom(int zoom);
// Tile grid (cols, rows) at a zoom level.
cv::Size TileGridAtZoom(int zoom);

// The source files of a panorama: its tiles (row-major) or the single
// stitched image; paths are dataset_dir joined with the layout of docs/dataset.md#dataset-layout.
// Locating touches no file content; StitchPanorama does the checks.
struct PanoramaSource {
  std::string pano_id;
  bool stitched = false;          // true: files[0] is <pano_id>.jpg
  int zoom = -1;                  // tiles only
  cv::Size size;                  // expected stitched size (tiles), or 0x0 (stitched: taken from the image)
  std::vector<std::string> files; // tiles: rows * cols files, index row * cols + col
};

// Where the images of this panorama are: tiles when geotag.zoom is set (or,
// if its tile folder is absent, a stitched <pano_id>.jpg if present), the
// stitched image when zoom is empty.
PanoramaSource LocatePanorama(const std::string& dataset_dir, const PanoramaGeotag& geotag);

// Reads and stitches; the result is 8-bit BGR, width = 2 * height. Throws
// InputError("<file>", "panorama <id>: ...") for a missing / unreadable /
// wrongly sized tile, or a stitched image that is not 2:1.
cv::Mat StitchPanorama(const PanoramaSource& source);

}  // namespace mavloc
