#include "builder/stitch.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/error.h"

namespace mavloc {

namespace fs = std::filesystem;

cv::Size PanoramaSizeAtZoom(int zoom) {
  const int width = kPanoramaZoom0WidthPx << zoom;
  return {width, width / 2};
}

cv::Size TileGridAtZoom(int zoom) {
  const cv::Size size = PanoramaSizeAtZoom(zoom);
  return {(size.width + kPanoramaTilePx - 1) / kPanoramaTilePx, (size.height + kPanoramaTilePx - 1) / kPanoramaTilePx};
}

PanoramaSource LocatePanorama(const std::string& dataset_dir, const PanoramaGeotag& geotag) {
  PanoramaSource source;
  source.pano_id = geotag.pano_id;
  const fs::path pano_dir = fs::path(dataset_dir) / "panoramas";
  const fs::path stitched = pano_dir / (geotag.pano_id + ".jpg");
  if (geotag.zoom) {
    const int zoom = *geotag.zoom;
    // Zoom 0..6 covers every provider level in use (z = 6: 26624 px wide).
    if (zoom < 0 || zoom > 6)
      throw InputError((pano_dir / "index.csv").string(),
                       "panorama " + geotag.pano_id + ": zoom " + std::to_string(zoom) + " outside 0..6");
    const fs::path tile_dir = pano_dir / "tiles" / geotag.pano_id / std::to_string(zoom);
    if (!fs::is_directory(tile_dir) && fs::is_regular_file(stitched)) {
      source.stitched = true;
      source.files = {stitched.string()};
      return source;
    }
    source.zoom = zoom;
    source.size = PanoramaSizeAtZoom(zoom);
    const cv::Size grid = TileGridAtZoom(zoom);
    for (int row = 0; row < grid.height; ++row)
      for (int col = 0; col < grid.width; ++col)
        source.files.push_back((tile_dir / (std::to_string(col) + "_" + std::to_string(row) + ".jpg")).string());
    return source;
  }
  source.stitched = true;
  source.files = {stitched.string()};
  return source;
}

namespace {

// Empty, or why the file is a cut JPEG: OpenCV decodes one with only a
// warning on stderr and grey where the data ended. A JPEG (by its SOI
// marker; tests write PNG bytes under .jpg names) must end with the EOI
// marker, zero padding after it allowed.
std::string TruncatedJpegProblem(const std::string& file) {
  std::ifstream in(file, std::ios::binary | std::ios::ate);
  const std::streamoff size = in.tellg();
  if (!in || size < 4) return {};
  unsigned char head[2] = {};
  in.seekg(0);
  in.read(reinterpret_cast<char*>(head), 2);
  if (head[0] != 0xFF || head[1] != 0xD8) return {};
  const std::streamoff tail_size = std::min<std::streamoff>(size, 4096);
  std::string tail(static_cast<size_t>(tail_size), '\0');
  in.seekg(size - tail_size);
  in.read(tail.data(), tail_size);
  size_t end = tail.find_last_not_of('\0');
  if (end != std::string::npos && end >= 1 && static_cast<unsigned char>(tail[end - 1]) == 0xFF &&
      static_cast<unsigned char>(tail[end]) == 0xD9)
    return {};
  return "truncated JPEG (no end-of-image marker)";
}

// The image of a panorama file, refused by name if missing, cut or undecodable.
cv::Mat ReadPanoramaImage(const std::string& file, const std::string& what) {
  if (!fs::is_regular_file(file)) throw InputError(file, what + " missing");
  if (const std::string why = TruncatedJpegProblem(file); !why.empty()) throw InputError(file, what + ": " + why);
  cv::Mat image = cv::imread(file, cv::IMREAD_COLOR);
  if (image.empty()) throw InputError(file, what + " cannot be decoded");
  return image;
}

}  // namespace

cv::Mat StitchPanorama(const PanoramaSource& source) {
  const std::string who = "panorama " + source.pano_id + ": ";
  if (source.stitched) {
    const std::string& file = source.files.at(0);
    const cv::Mat image = ReadPanoramaImage(file, who + "stitched image");
    if (image.cols != 2 * image.rows)
      throw InputError(file, who + "stitched image is " + std::to_string(image.cols) + " x " +
                                 std::to_string(image.rows) + ", not 2:1 equirectangular");
    return image;
  }
  const cv::Size grid = TileGridAtZoom(source.zoom);
  cv::Mat pano(source.size, CV_8UC3);
  for (int row = 0; row < grid.height; ++row) {
    for (int col = 0; col < grid.width; ++col) {
      const std::string& file = source.files[static_cast<size_t>(row * grid.width + col)];
      const std::string tile_name = "tile " + std::to_string(col) + "_" + std::to_string(row);
      const cv::Mat tile = ReadPanoramaImage(file, who + tile_name);
      if (tile.cols != kPanoramaTilePx || tile.rows != kPanoramaTilePx)
        throw InputError(file, who + tile_name + " is " + std::to_string(tile.cols) + " x " +
                                   std::to_string(tile.rows) + ", expected 512 x 512");
      // Edge tiles: keep only the part inside the panorama (the rest is padding).
      const int x0 = col * kPanoramaTilePx, y0 = row * kPanoramaTilePx;
      const int w = std::min(kPanoramaTilePx, source.size.width - x0);
      const int h = std::min(kPanoramaTilePx, source.size.height - y0);
      tile(cv::Rect(0, 0, w, h)).copyTo(pano(cv::Rect(x0, y0, w, h)));
    }
  }
  return pano;
}

}  // namespace mavloc
