// Query-side features: one detector + binary descriptor with a fixed keypoint
// budget, writing into buffers sized once at construction. The builder's view
// simulation (builder/view_simulation.h) uses the same extractor on the
// database side, so query and database descriptors are always of one kind.
//
// Descriptors are stored with a stride of kDescriptorStrideBytes (64) per
// feature, zero padded (ORB uses 32 of them, AKAZE/MLDB 61), the layout the
// tile stores and the matcher (runtime/matcher.h) reads in place.
//
// ORB: Rublee et al., "ORB: an efficient alternative to SIFT or SURF",
// ICCV 2011. AKAZE: Alcantarilla et al., "Fast explicit diffusion for
// accelerated features in nonlinear scale spaces", BMVC 2013.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace mavloc {

constexpr int kDescriptorStrideBytes = 64;

enum class FeatureType : uint8_t {
  kOrb = 0,    // 256-bit rBRIEF, 32 bytes used
  kAkaze = 1,  // 486-bit MLDB, 61 bytes used
};

const char* FeatureTypeName(FeatureType type);
// "orb" / "akaze" -> type; false if unknown.
bool ParseFeatureType(const std::string& name, FeatureType* type);
// Bytes of the descriptor that carry bits (<= kDescriptorStrideBytes).
int DescriptorBytes(FeatureType type);

struct FeatureOptions {
  FeatureType type = FeatureType::kOrb;
  int max_keypoints = 1500;     // fixed budget per image (query frame or one simulated view)
  // ORB only.
  int pyramid_levels = 8;
  float scale_factor = 1.2f;
  int fast_threshold = 12;      // lower than OpenCV's 20: facades are low contrast
  int edge_threshold_px = 19;
  // AKAZE only: detector response threshold.
  float akaze_threshold = 0.0008f;

  // Preprocessing and orientation, chosen by the builder and recorded in the
  // tile (Tile.feature_preprocessing) so that the runtime describes its
  // frames the same way; every step is off by default here and on in
  // DefaultTileFeatureOptions(). Why: the frame and the database view differ by sun, season, exposure and
  // sensor noise. Measured on 30 frames of the small world against a view
  // rendered at the true pose (docs/matcher.md), correct ratio-test matches
  // per frame: plain ORB 12.9, +CLAHE 29.6, +upright 53.0, +blur 62.1; and
  // with local normalisation and a high CLAHE clip the small flight's
  // global recall@(5 m, 10 deg) doubled again.
  float contrast_clip = 0;      // CLAHE clip limit (0: off)
  int contrast_tile_px = 64;    // CLAHE tile edge in pixels (the grid follows the image size)
  float presmooth_sigma_px = 0; // Gaussian blur before detection (0: off); evens out noise and resampling blur
  // ORB only: the descriptor is steered by the direction of the reference
  // image's x axis instead of the patch's intensity centroid. The drone flies
  // with small roll and every database view is rendered upright, so the
  // centroid angle only adds noise (and confuses rotated look-alikes).
  bool upright = false;
  // Local contrast normalisation after CLAHE: (I - mean) / (std + floor)
  // over a Gaussian window, remapped to 8 bits. Removes the local gain and
  // offset a change of light puts on a surface. 0: off. The window's mean
  // and mean square are smooth, so they are computed on the image reduced
  // by about sigma / 2.5 (area averages, a Gaussian of the remaining width,
  // bilinear back up): a quarter of the time of full-size blurs.
  float local_norm_sigma_px = 0;
  float local_norm_floor = 8;   // grey levels: keeps flat, noisy regions flat

  // Empty if valid, else the reason.
  std::string Check() const;
};

// What mavloc-build describes tiles with unless told otherwise (and
// mavloc-match, to show the same matcher): ORB with CLAHE (clip 40, 64 px
// tiles), local contrast normalisation (sigma 8 px, floor 8), a 1 px
// presmoothing and upright descriptors (docs/matcher.md has the search).
FeatureOptions DefaultTileFeatureOptions();

// A keypoint in image pixels (OpenCV convention, top-left pixel centre at 0,0).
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

// Detects and describes. OpenCV allocates internally (features are outside the
// zero-allocation set of docs/design.md#hot-loop); the output buffers are not reallocated.
class FeatureExtractor {
 public:
  explicit FeatureExtractor(const FeatureOptions& options);  // throws std::invalid_argument if !Check().empty()
  ~FeatureExtractor();

  const FeatureOptions& options() const { return options_; }

  // gray: 8-bit single channel (a 3-channel image is converted). mask: empty
  // or 8-bit, non-zero where keypoints may lie. Keeps the max_keypoints
  // strongest, at most out->capacity(). Returns the count written.
  int Extract(const cv::Mat& gray, const cv::Mat& mask, FeatureSet* out);
  // The same, as OpenCV types (for the builder and tools). With upright,
  // image_from_reference (if given) is the homography from the reference
  // image (whose x axis is "horizontal", e.g. a cutout) to this image (a
  // simulated view of it): each descriptor is steered along the reference x
  // axis as it appears at that keypoint. Without it, along this image's x axis.
  void Detect(const cv::Mat& gray, const cv::Mat& mask, std::vector<cv::KeyPoint>* keypoints,
              cv::Mat* descriptors, const cv::Matx33d* image_from_reference = nullptr);

 private:
  FeatureOptions options_;
  cv::Ptr<cv::Feature2D> detector_;
  cv::Ptr<cv::CLAHE> clahe_;
  cv::Mat gray_, normalized_, smoothed_;
  cv::Mat ln_float_, ln_mean_, ln_sq_, ln_sq_mean_, ln_out_;
  cv::Mat ln_small_, ln_small_sq_, ln_small_blur_, ln_small_sq_blur_;
  std::vector<cv::KeyPoint> cv_keypoints_;
  cv::Mat cv_descriptors_;
};

}  // namespace mavloc
