// The feature extractor the builder and the runtime share, so that database
// and query descriptors are always of one kind: preprocessing (CLAHE, local
// contrast normalisation, a Gaussian presmoothing), FAST-9 corners on an
// image pyramid ranked by the Harris measure with a fixed budget per level,
// and a steered 256-bit binary descriptor (orb.h). Every buffer is sized for
// an image size at construction (Reserve) and reused: extracting from
// images of that size allocates nothing.
//
// Descriptors are stored with a stride of kDescriptorStrideBytes (64) per
// feature, zero padded (32 bytes carry bits), the layout the tile stores and
// the matcher (runtime/matcher.h) reads in place.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/features/fast.h"
#include "common/features/image_ops.h"

namespace mavloc {

constexpr int kDescriptorStrideBytes = 64;

enum class FeatureType : uint8_t {
  kOrb = 0,  // FAST + Harris + steered 256-bit binary descriptor, 32 bytes used
};

const char* FeatureTypeName(FeatureType type);
// "orb" -> type; false if unknown.
bool ParseFeatureType(const std::string& name, FeatureType* type);
// Bytes of the descriptor that carry bits (<= kDescriptorStrideBytes).
int DescriptorBytes(FeatureType type);

struct FeatureOptions {
  FeatureType type = FeatureType::kOrb;
  int max_keypoints = 1500;     // fixed budget per image (query frame or one simulated view)
  int pyramid_levels = 8;       // [1, 16]
  float scale_factor = 1.2f;    // (1, 2): each level is the previous one reduced by it
  int fast_threshold = 12;      // [1, 255] grey levels; low: facades are low contrast
  int edge_threshold_px = 19;   // >= 16: no keypoint closer to a level's border (the patch fits)

  // Preprocessing and orientation, chosen by the builder and recorded in the
  // tile (Tile.feature_preprocessing) so that the runtime describes its
  // frames the same way. Why: the frame and the database view differ by
  // sun, season, exposure and sensor noise. Measured on 30 frames of the
  // small world against a view rendered at the true pose (docs/matcher.md),
  // correct ratio-test matches per frame: plain 12.9, +CLAHE 29.6, +upright
  // 53.0, +blur 62.1; with local normalisation and a high CLAHE clip the
  // small flight's global recall@(5 m, 10 deg) doubled again.
  float contrast_clip = 0;      // CLAHE clip limit [0, 256] (0: off)
  int contrast_tile_px = 64;    // CLAHE tile edge in pixels, >= 8 (the grid follows the image size)
  float presmooth_sigma_px = 0; // Gaussian blur before detection [0, 5] px (0: off); evens out noise and resampling blur
  // The descriptor is steered by the direction of the reference image's x
  // axis instead of the patch's intensity centroid. The drone flies with
  // small roll and every database view is rendered upright, so the centroid
  // angle only adds noise (and confuses rotated look-alikes).
  bool upright = false;
  // Local contrast normalisation after CLAHE (image_ops.h), Gaussian window
  // sigma [0, 100] px (0: off) and floor [0.5, 128] grey levels (keeps
  // flat, noisy regions flat).
  float local_norm_sigma_px = 0;
  float local_norm_floor = 8;

  // Empty if valid, else the reason.
  std::string Check() const;
};

// What mavloc-build describes tiles with unless told otherwise (and
// mavloc-match, to show the same matcher): CLAHE (clip 40, 64 px tiles),
// local contrast normalisation (sigma 8 px, floor 8), a 1 px presmoothing
// and upright descriptors (docs/matcher.md has the search).
FeatureOptions DefaultTileFeatureOptions();

// A keypoint in image pixels (top-left pixel centre at 0,0).
struct Keypoint {
  float x = 0, y = 0;
  float size_px = 0;     // diameter of the support region
  float angle_deg = 0;   // orientation, [0, 360)
  float response = 0;
  int16_t octave = 0;
  int16_t view_id = 0;   // simulated view that produced it (0: the image itself)
};

// Keypoints and their descriptors, capacity fixed at construction.
class FeatureSet {
 public:
  explicit FeatureSet(int capacity);
  FeatureSet(const FeatureSet&) = delete;
  FeatureSet& operator=(const FeatureSet&) = delete;
  FeatureSet(FeatureSet&&) = default;
  FeatureSet& operator=(FeatureSet&&) = default;

  int capacity() const { return capacity_; }
  int size() const { return size_; }
  FeatureType type() const { return type_; }
  const Keypoint* keypoints() const { return keypoints_.data(); }
  Keypoint* keypoints() { return keypoints_.data(); }
  // 64-byte aligned, size() * kDescriptorStrideBytes bytes.
  const uint8_t* descriptors() const { return descriptors_; }
  const uint8_t* descriptor(int i) const { return descriptors_ + static_cast<size_t>(i) * kDescriptorStrideBytes; }

  void Clear(FeatureType type) { size_ = 0; type_ = type; }
  // Appends one feature (descriptor_bytes <= 64 bytes, rest zero). False when full.
  bool Push(const Keypoint& kp, const uint8_t* descriptor, int descriptor_bytes);

 private:
  struct FreeDeleter { void operator()(uint8_t* p) const; };
  int capacity_ = 0;
  int size_ = 0;
  FeatureType type_ = FeatureType::kOrb;
  std::vector<Keypoint> keypoints_;
  std::unique_ptr<uint8_t, FreeDeleter> storage_;
  uint8_t* descriptors_ = nullptr;
};

class FeatureExtractor {
 public:
  // Buffers for images of width x height (see Reserve). Throws
  // std::invalid_argument if !Check().empty().
  explicit FeatureExtractor(const FeatureOptions& options, int width = 640, int height = 480);
  ~FeatureExtractor();
  FeatureExtractor(const FeatureExtractor&) = delete;
  FeatureExtractor& operator=(const FeatureExtractor&) = delete;

  const FeatureOptions& options() const { return options_; }

  // Sizes every buffer for images of width x height (an image of another
  // size resizes them once, on its first Extract; the candidate list keeps
  // room for the largest image seen).
  void Reserve(int width, int height);

  // gray: 8-bit single channel (a 3- or 4-channel image is converted,
  // allocating). mask: empty or 8-bit of the image's size, non-zero where
  // keypoints may lie. Keeps at most max_keypoints (and out->capacity()).
  // With upright, image_from_reference (if given) is the homography from
  // the reference image (whose x axis is "horizontal", e.g. a cutout) to
  // this image (a simulated view of it): each descriptor is steered along
  // the reference x axis as it appears at that keypoint; without it, along
  // this image's x axis. Returns the count written.
  int Extract(const cv::Mat& gray, const cv::Mat& mask, FeatureSet* out,
              const cv::Matx33d* image_from_reference = nullptr);

  // The preprocessed image the last Extract detected on (level 0 of the pyramid).
  const cv::Mat& preprocessed() const { return levels_[0]; }
  // What the descriptor of a keypoint of the last Extract was computed on:
  // the smoothed image of its pyramid level (kp.octave) and its pixel there
  // (for learning and checking the comparison pattern, tools/features/).
  const cv::Mat& DescriptorImage(const Keypoint& kp) const { return smoothed_[static_cast<size_t>(kp.octave)]; }
  cv::Point DescriptorPixel(const Keypoint& kp) const;

 private:
  const cv::Mat& Preprocess(const cv::Mat& gray);
  void BuildPyramid(const cv::Mat& base);
  void DetectLevel(int level, const cv::Mat& mask, int budget);
  void Describe(const cv::Matx33d* image_from_reference, FeatureSet* out);
  

  FeatureOptions options_;
  std::unique_ptr<Clahe> clahe_;
  std::unique_ptr<LocalContrastNormalizer> local_norm_;
  std::unique_ptr<GaussianBlur> presmooth_;
  GaussianBlur descriptor_blur_;
  FastDetector fast_;
  std::vector<int> level_budget_;
  std::vector<float> level_scale_x_, level_scale_y_;  // level-0 pixels per level pixel
  int reserved_width_ = 0, reserved_height_ = 0;
  cv::Mat gray_, clahe_out_, norm_out_, smooth_out_;
  std::vector<cv::Mat> levels_, smoothed_;  // the pyramid and its descriptor smoothing
  BilinearTaps resize_columns_, resize_rows_;
  std::vector<Corner> corners_;
  std::vector<Corner> kept_;        // the kept corners of all levels, at their level's coordinates
  std::vector<int16_t> kept_level_;  // and their level
};

}  // namespace mavloc
