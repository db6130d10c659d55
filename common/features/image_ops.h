// The image operations of the feature front end, each writing into buffers
// the caller or the operation sized once (no allocation per call once an
// image of the largest size has been seen): separable Gaussian blur, CLAHE,
// local contrast normalisation, bilinear resize and remapping. 8-bit
// single-channel images (the blur also takes 32-bit float) in cv::Mat
// headers, which own or view memory; only OpenCV's core container is used.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace mavloc {

// For each destination column (or row) of a bilinear map between sizes:
// the two source indices and the weight of the second; built per call into
// vectors that only grow.
struct BilinearTaps {
  std::vector<int> i0, i1;
  std::vector<float> w1;
  // Pixel centres: source position (i + 0.5) * src / dst - 0.5, clamped.
  void Make(int dst, int src);
  // Between tile centres: position (i + 0.5) / tile - 0.5 on a grid of `cells`, clamped.
  void MakeTiles(int dst, int tile, int cells);
};

enum class Border : uint8_t {
  kReplicate,   // aaa|abcd|ddd
  kReflect,     // cba|abcd|dcb (the edge pixel repeated)
  kReflect101,  // dcb|abcd|cba
};

// Index of pixel i (any integer) inside [0, n) under the border rule.
int BorderIndex(int i, int n, Border border);

// The normalised Gaussian kernel of `radius` (weights for -radius..radius).
void GaussianKernel(double sigma, int radius, float* weights);
// The radius the filters below use for sigma: ceil(3 sigma), at least 1.
int GaussianRadius(double sigma);

// Separable Gaussian blur (radius GaussianRadius(sigma) unless given) of an
// 8-bit (rounded, saturated) or float image; dst may not alias src. The
// intermediate row pass is kept between calls (grown, never shrunk, so
// images of several sizes, e.g. the levels of a pyramid, share it).
class GaussianBlur {
 public:
  explicit GaussianBlur(double sigma, int radius = 0, Border border = Border::kReflect101);
  // dst gets src's size and type (cv::Mat::create: no allocation when it has them already).
  void Apply(const cv::Mat& src, cv::Mat* dst);

 private:
  std::vector<float> kernel_;
  int radius_;
  Border border_;
  std::vector<float> rows_;    // the horizontal pass, rows of the image's width (kept for the largest image)
  std::vector<float> padded_;  // one source row with its borders
};

// Contrast-limited adaptive histogram equalisation (Zuiderveld, Graphics
// Gems IV, 1994): one histogram per tile of about tile_px x tile_px pixels
// (tiles_x = round(width / tile_px), at least 1; likewise y), clipped at
// clip_limit times the mean bin count with the excess spread evenly, its
// cumulative sum as the tile's mapping, bilinearly blended between the four
// nearest tile centres.
class Clahe {
 public:
  Clahe(float clip_limit, int tile_px);
  void Apply(const cv::Mat& src, cv::Mat* dst);  // CV_8UC1; dst may not alias src

 private:
  float clip_limit_;
  int tile_px_;
  std::vector<uint8_t> luts_;  // 256 per tile
  std::vector<int> histogram_;
  BilinearTaps columns_, rows_;
};

// (I - mean) / (std + floor) over a Gaussian window of sigma, as
// 128 + 32 x that, saturated to 8 bits: removes the local gain and offset a
// change of light puts on a surface. The window's mean and mean square are
// smooth, so they are computed on the image reduced by d = max(1,
// floor(sigma / 2.5)) (box averages), blurred with the rest of sigma at that
// scale and interpolated back bilinearly.
class LocalContrastNormalizer {
 public:
  LocalContrastNormalizer(float sigma_px, float floor_gray);
  void Apply(const cv::Mat& src, cv::Mat* dst);  // CV_8UC1; dst may not alias src

 private:
  float floor_gray_;
  int reduction_;
  GaussianBlur blur_;
  cv::Mat small_mean_, small_square_, blurred_mean_, blurred_square_;
  BilinearTaps columns_, rows_;
};

// The 3 x 3 Scharr derivatives of an 8-bit image, d/dx with weights
// (3, 10, 3) across the rows and (-1, 0, 1) along them, d/dy transposed,
// into CV_16SC1 images of its size (created if they are not); borders
// reflected (kReflect101).
void ScharrGradients(const cv::Mat& src, cv::Mat* gx, cv::Mat* gy);

// Bilinear resize of an 8-bit image to dst's size (dst allocated by the
// caller): the pixel centres map as (x + 0.5) * src / dst - 0.5, clamped.
// columns, rows: the caller's tables (filled here).
void ResizeBilinear(const cv::Mat& src, cv::Mat* dst, BilinearTaps* columns, BilinearTaps* rows);

// A pixel map for Remap: for every destination pixel the source position,
// as 16.16 fixed point offsets into the source plus bilinear weights, made
// once (undistortion maps are fixed for a camera).
class RemapTable {
 public:
  // map_x, map_y: CV_32FC1, the source position of each destination pixel.
  RemapTable(const cv::Mat& map_x, const cv::Mat& map_y, int src_width, int src_height);
  int width() const { return width_; }
  int height() const { return height_; }
  // Bilinear sampling of src (src_width x src_height, CV_8UC1) into dst
  // (created at the map's size); positions outside src give `outside`.
  void Apply(const cv::Mat& src, cv::Mat* dst, uint8_t outside = 0) const;

 private:
  int width_ = 0, height_ = 0, src_width_ = 0, src_height_ = 0;
  std::vector<int32_t> offset_;    // y0 * src_width + x0, or -1 when outside
  std::vector<uint16_t> weights_;  // 4 per pixel: (1-fx)(1-fy), fx(1-fy), (1-fx)fy, fx fy in 1/1024
};

}  // namespace mavloc
