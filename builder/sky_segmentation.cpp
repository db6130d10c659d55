#include "builder/sky_segmentation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace mavloc {

namespace {

// Row coordinate (continuous, pixel centres at integers) <-> latitude in degrees.
double LatitudeOfRow(double v, int height) { return (0.5 - (v + 0.5) / height) * 180.0; }
double RowOfLatitude(double lat_deg, int height) { return (0.5 - lat_deg / 180.0) * height - 0.5; }

}  // namespace

SkyLine SegmentSky(const cv::Mat& equirect_bgr, double band_min_elevation_deg, const SkySegmentationOptions& options) {
  if (equirect_bgr.empty() || equirect_bgr.type() != CV_8UC3 || equirect_bgr.cols != 2 * equirect_bgr.rows)
    throw std::invalid_argument("sky segmentation needs an 8-bit BGR equirectangular image of width = 2 height");
  const int W = equirect_bgr.cols, H = equirect_bgr.rows;
  // Last row whose centre lies at or above the band minimum.
  const int band_rows = std::clamp(static_cast<int>(std::floor(RowOfLatitude(band_min_elevation_deg, H))) + 1, 1, H);
  const cv::Mat band = equirect_bgr.rowRange(0, band_rows);

  // Low-contrast mask: Sobel on a lightly smoothed copy, max over channels.
  cv::Mat smooth;
  cv::GaussianBlur(band, smooth, cv::Size(3, 3), 0.8, 0.8, cv::BORDER_REPLICATE);
  cv::Mat gx, gy;
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3, 0.25, 0, cv::BORDER_REPLICATE);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3, 0.25, 0, cv::BORDER_REPLICATE);
  cv::Mat candidate(band_rows, W, CV_8UC1);
  const float max_g2 = static_cast<float>(options.max_sky_gradient * options.max_sky_gradient);
  for (int v = 0; v < band_rows; ++v) {
    const cv::Vec3f* px = gx.ptr<cv::Vec3f>(v);
    const cv::Vec3f* py = gy.ptr<cv::Vec3f>(v);
    uint8_t* c = candidate.ptr<uint8_t>(v);
    for (int u = 0; u < W; ++u) {
      float g2 = 0;
      for (int k = 0; k < 3; ++k) g2 = std::max(g2, px[u][k] * px[u][k] + py[u][k] * py[u][k]);
      c[u] = g2 <= max_g2 ? 255 : 0;
    }
  }
  // Components that reach the seed rows (near the zenith) are the sky.
  cv::Mat labels;
  const int n = cv::connectedComponents(candidate, labels, 4, CV_32S);
  std::vector<uint8_t> is_sky(static_cast<size_t>(n), 0);
  const int seed_rows = std::clamp(static_cast<int>(std::floor(RowOfLatitude(options.seed_min_elevation_deg, H))) + 1,
                                   1, band_rows);
  for (int v = 0; v < seed_rows; ++v) {
    const int* l = labels.ptr<int>(v);
    const uint8_t* c = candidate.ptr<uint8_t>(v);
    for (int u = 0; u < W; ++u)
      if (c[u]) is_sky[l[u]] = 1;
  }

  SkyLine out;
  out.width = W;
  out.height = H;
  out.sky_mask = cv::Mat::zeros(H, W, CV_8UC1);
  for (int v = 0; v < band_rows; ++v) {
    const int* l = labels.ptr<int>(v);
    const uint8_t* c = candidate.ptr<uint8_t>(v);
    uint8_t* m = out.sky_mask.ptr<uint8_t>(v);
    for (int u = 0; u < W; ++u) m[u] = (c[u] && is_sky[l[u]]) ? 255 : 0;
  }

  out.elevation_deg.assign(static_cast<size_t>(W), std::numeric_limits<double>::quiet_NaN());
  out.weak.assign(static_cast<size_t>(W), false);
  const int need = std::max(1, options.min_building_rows);
  int valid = 0;
  for (int u = 0; u < W; ++u) {
    // The top rows of a column are its view of the zenith: it must be sky there.
    if (!out.sky_mask.at<uint8_t>(0, u) && !out.sky_mask.at<uint8_t>(std::min(1, band_rows - 1), u)) continue;
    int first = -1;  // first row of a run of `need` non-sky rows
    for (int v = 0; v < band_rows; ++v) {
      if (out.sky_mask.at<uint8_t>(v, u)) continue;
      int run = 1;
      while (run < need && v + run < band_rows && !out.sky_mask.at<uint8_t>(v + run, u)) ++run;
      if (run >= need || v + run >= band_rows) {
        first = v;
        break;
      }
      v += run;  // a short gap (a bird, a wire, a speck): still sky
    }
    double boundary_row;
    if (first < 0) {
      boundary_row = RowOfLatitude(band_min_elevation_deg, H);  // sky down to the band minimum
      ++valid;
      out.elevation_deg[u] = band_min_elevation_deg;
      continue;
    }
    boundary_row = first - 0.5;  // between the last sky row and the first building row
    // Sub-pixel by area, rows first-2 .. first+1, colours from rows above/below.
    if (first >= 4 && first + 3 < band_rows) {
      cv::Vec3f sky(0, 0, 0), bld(0, 0, 0);
      for (int k = 2; k <= 4; ++k) {
        const cv::Vec3b a = band.at<cv::Vec3b>(first - k, u), b = band.at<cv::Vec3b>(first + k - 1, u);
        sky += cv::Vec3f(a[0], a[1], a[2]);
        bld += cv::Vec3f(b[0], b[1], b[2]);
      }
      sky *= 1.0f / 3;
      bld *= 1.0f / 3;
      const cv::Vec3f d = sky - bld;
      const double d2 = d.dot(d);
      if (d2 >= options.min_edge_contrast * options.min_edge_contrast) {
        double share = 0;
        for (int v = first - 1; v <= first + 1; ++v) {
          const cv::Vec3b p = band.at<cv::Vec3b>(v, u);
          const cv::Vec3f c(p[0], p[1], p[2]);
          share += std::clamp((c - bld).dot(d) / d2, 0.0, 1.0);
        }
        boundary_row = (first - 1) - 0.5 + share;
      } else {
        out.weak[u] = true;
      }
    }
    out.elevation_deg[u] = LatitudeOfRow(boundary_row, H);
    ++valid;
  }
  out.valid_fraction = static_cast<double>(valid) / W;
  return out;
}

}  // namespace mavloc
