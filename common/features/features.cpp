#include "common/features/features.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <numbers>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "common/features/orb.h"

namespace mavloc {

const char* FeatureTypeName(FeatureType type) {
  switch (type) {
    case FeatureType::kOrb: return "orb";
  }
  return "unknown";
}

bool ParseFeatureType(const std::string& name, FeatureType* type) {
  if (name == "orb") {
    *type = FeatureType::kOrb;
    return true;
  }
  return false;
}

int DescriptorBytes(FeatureType) { return kBriefBytes; }

std::string FeatureOptions::Check() const {
  if (max_keypoints < 1) return "max_keypoints must be >= 1";
  if (pyramid_levels < 1 || pyramid_levels > 16) return "pyramid_levels must be in [1, 16]";
  if (!(scale_factor > 1.0f && scale_factor < 2.0f)) return "scale_factor must be in (1, 2)";
  if (fast_threshold < 1 || fast_threshold > 255) return "fast_threshold must be in [1, 255]";
  if (edge_threshold_px < kPatchRadius + 1) return "edge_threshold_px must be >= 16";
  if (!(contrast_clip >= 0.0f && contrast_clip <= 256.0f)) return "contrast_clip must be in [0, 256]";
  if (contrast_tile_px < 8) return "contrast_tile_px must be >= 8";
  if (!(presmooth_sigma_px >= 0.0f && presmooth_sigma_px <= 5.0f)) return "presmooth_sigma_px must be in [0, 5]";
  if (!(local_norm_sigma_px >= 0.0f && local_norm_sigma_px <= 100.0f)) return "local_norm_sigma_px must be in [0, 100]";
  if (!(local_norm_floor >= 0.5f && local_norm_floor <= 128.0f)) return "local_norm_floor must be in [0.5, 128]";
  return "";
}

FeatureOptions DefaultTileFeatureOptions() {
  FeatureOptions o;
  o.contrast_clip = 40.0f;
  o.contrast_tile_px = 64;
  o.presmooth_sigma_px = 1.0f;
  o.local_norm_sigma_px = 8.0f;
  o.local_norm_floor = 8.0f;
  o.upright = true;
  return o;
}

// ---- FeatureSet -------------------------------------------------------------------

void FeatureSet::FreeDeleter::operator()(uint8_t* p) const { std::free(p); }

FeatureSet::FeatureSet(int capacity) : capacity_(std::max(capacity, 0)) {
  keypoints_.resize(static_cast<size_t>(capacity_));
  // aligned_alloc wants a size that is a multiple of the alignment: the
  // stride is 64, so it always is.
  size_t bytes = static_cast<size_t>(std::max(capacity_, 1)) * kDescriptorStrideBytes;
  storage_.reset(static_cast<uint8_t*>(std::aligned_alloc(64, bytes)));
  if (!storage_) throw std::bad_alloc();
  descriptors_ = storage_.get();
  std::memset(descriptors_, 0, bytes);
}

bool FeatureSet::Push(const Keypoint& kp, const uint8_t* descriptor, int descriptor_bytes) {
  if (size_ >= capacity_) return false;
  keypoints_[static_cast<size_t>(size_)] = kp;
  uint8_t* dst = descriptors_ + static_cast<size_t>(size_) * kDescriptorStrideBytes;
  int n = std::min(descriptor_bytes, kDescriptorStrideBytes);
  std::memcpy(dst, descriptor, static_cast<size_t>(n));
  std::memset(dst + n, 0, static_cast<size_t>(kDescriptorStrideBytes - n));
  ++size_;
  return true;
}

// ---- FeatureExtractor -----------------------------------------------------------------

namespace {

// Corners ranked by a total order (the value, then the position), so that
// the kept set does not depend on the order of equal values.
struct StrongerByScore {
  bool operator()(const Corner& a, const Corner& b) const {
    if (a.score != b.score) return a.score > b.score;
    return a.y != b.y ? a.y < b.y : a.x < b.x;
  }
};
struct StrongerByResponse {
  bool operator()(const Corner& a, const Corner& b) const {
    if (a.response != b.response) return a.response > b.response;
    return a.y != b.y ? a.y < b.y : a.x < b.x;
  }
};

// Level i of an image of w: cvRound-free, the size reduced by scale^i.
int LevelSize(int size, float scale_factor, int level) {
  return std::max(1, static_cast<int>(std::lround(size / std::pow(static_cast<double>(scale_factor), level))));
}

}  // namespace

FeatureExtractor::FeatureExtractor(const FeatureOptions& options, int width, int height)
    : options_(options), descriptor_blur_(2.0, 3, Border::kReflect101), fast_(width, height) {
  const std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("FeatureOptions: " + why);
  if (options.contrast_clip > 0) clahe_ = std::make_unique<Clahe>(options.contrast_clip, options.contrast_tile_px);
  if (options.local_norm_sigma_px > 0)
    local_norm_ = std::make_unique<LocalContrastNormalizer>(options.local_norm_sigma_px, options.local_norm_floor);
  if (options.presmooth_sigma_px > 0)
    presmooth_ = std::make_unique<GaussianBlur>(options.presmooth_sigma_px, 0, Border::kReplicate);
  // The budget per level falls with the level's area as a geometric series
  // of ratio 1 / scale_factor summing to max_keypoints (the last level
  // takes what rounding left).
  const int levels = options.pyramid_levels;
  level_budget_.resize(static_cast<size_t>(levels));
  const double r = 1.0 / options.scale_factor;
  double per_level = options.max_keypoints * (1 - r) / (1 - std::pow(r, levels));
  int given = 0;
  for (int i = 0; i < levels - 1; ++i) {
    level_budget_[static_cast<size_t>(i)] = static_cast<int>(std::lround(per_level));
    given += level_budget_[static_cast<size_t>(i)];
    per_level *= r;
  }
  level_budget_[static_cast<size_t>(levels - 1)] = std::max(options.max_keypoints - given, 0);
  level_scale_x_.resize(static_cast<size_t>(levels));
  level_scale_y_.resize(static_cast<size_t>(levels));
  levels_.resize(static_cast<size_t>(levels));
  smoothed_.resize(static_cast<size_t>(levels));
  kept_.reserve(static_cast<size_t>(options.max_keypoints));
  kept_level_.reserve(static_cast<size_t>(options.max_keypoints));
  Reserve(width, height);
}

FeatureExtractor::~FeatureExtractor() = default;

void FeatureExtractor::Reserve(int width, int height) {
  if (width <= reserved_width_ && height <= reserved_height_) return;
  reserved_width_ = std::max(width, reserved_width_);
  reserved_height_ = std::max(height, reserved_height_);
  // At most one corner per 2 x 2 pixels survives the 3 x 3 suppression.
  corners_.reserve(static_cast<size_t>(reserved_width_) * reserved_height_ / 4 + 16);
  // Every other buffer takes its size from one run on a blank image.
  const cv::Mat blank(height, width, CV_8UC1, cv::Scalar(0));
  BuildPyramid(Preprocess(blank));
}

const cv::Mat& FeatureExtractor::Preprocess(const cv::Mat& gray) {
  const cv::Mat* image = &gray;
  if (clahe_) {
    clahe_->Apply(*image, &clahe_out_);
    image = &clahe_out_;
  }
  if (local_norm_) {
    local_norm_->Apply(*image, &norm_out_);
    image = &norm_out_;
  }
  if (presmooth_) {
    presmooth_->Apply(*image, &smooth_out_);
    image = &smooth_out_;
  }
  return *image;
}

void FeatureExtractor::BuildPyramid(const cv::Mat& base) {
  for (int i = 0; i < options_.pyramid_levels; ++i) {
    const size_t k = static_cast<size_t>(i);
    const int w = LevelSize(base.cols, options_.scale_factor, i), h = LevelSize(base.rows, options_.scale_factor, i);
    levels_[k].create(h, w, CV_8UC1);
    if (i == 0)
      base.copyTo(levels_[k]);
    else
      ResizeBilinear(levels_[k - 1], &levels_[k], &resize_columns_, &resize_rows_);
    descriptor_blur_.Apply(levels_[k], &smoothed_[k]);
    // Each axis by its own ratio: the sizes are rounded apart (360 / 1.2^7
    // rounds to 100, 640 / 1.2^7 to 179), and one factor for both would
    // shift the coarse levels' keypoints by pixels.
    level_scale_x_[k] = static_cast<float>(base.cols) / static_cast<float>(w);
    level_scale_y_[k] = static_cast<float>(base.rows) / static_cast<float>(h);
  }
}

void FeatureExtractor::DetectLevel(int level, const cv::Mat& mask, int budget) {
  const cv::Mat& image = levels_[static_cast<size_t>(level)];
  if (budget <= 0) return;
  fast_.Detect(image, options_.fast_threshold, options_.edge_threshold_px, &corners_);
  // Inside the mask: the level pixel and its 8 neighbours, looked up at
  // their level-0 positions, so that at a coarse level a corner on the edge
  // of a masked (e.g. black warp border) region is not kept.
  if (!mask.empty()) {
    const float sx = static_cast<float>(mask.cols) / static_cast<float>(image.cols);
    const float sy = static_cast<float>(mask.rows) / static_cast<float>(image.rows);
    auto masked = [&](int lx, int ly) {
      const int x = std::clamp(static_cast<int>((static_cast<float>(lx) + 0.5f) * sx), 0, mask.cols - 1);
      const int y = std::clamp(static_cast<int>((static_cast<float>(ly) + 0.5f) * sy), 0, mask.rows - 1);
      return mask.at<uint8_t>(y, x) == 0;
    };
    auto outside = [&](const Corner& c) {
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
          if (masked(c.x + dx, c.y + dy)) return true;
      return false;
    };
    corners_.erase(std::remove_if(corners_.begin(), corners_.end(), outside), corners_.end());
  }
  // The strongest 2 x budget by FAST score, then the budget by Harris.
  const size_t pre = std::min(corners_.size(), static_cast<size_t>(2 * budget));
  if (pre < corners_.size()) std::nth_element(corners_.begin(), corners_.begin() + static_cast<long>(pre), corners_.end(), StrongerByScore());
  corners_.resize(pre);
  for (Corner& c : corners_) c.response = HarrisResponse(image, c.x, c.y);
  const size_t keep = std::min(corners_.size(), static_cast<size_t>(budget));
  if (keep < corners_.size()) std::nth_element(corners_.begin(), corners_.begin() + static_cast<long>(keep), corners_.end(), StrongerByResponse());
  std::sort(corners_.begin(), corners_.begin() + static_cast<long>(keep), StrongerByResponse());
  for (size_t i = 0; i < keep && kept_.size() < kept_.capacity(); ++i) {
    kept_.push_back(corners_[i]);
    kept_level_.push_back(static_cast<int16_t>(level));
  }
}

void FeatureExtractor::Describe(const cv::Matx33d* image_from_reference, FeatureSet* out) {
  cv::Matx33d reference_from_image = cv::Matx33d::eye();
  if (image_from_reference) reference_from_image = image_from_reference->inv();
  uint8_t descriptor[kBriefBytes];
  for (size_t i = 0; i < kept_.size(); ++i) {
    const Corner& c = kept_[i];
    const int level = kept_level_[i];
    const float sx = level_scale_x_[static_cast<size_t>(level)], sy = level_scale_y_[static_cast<size_t>(level)];
    Keypoint kp;
    kp.x = (static_cast<float>(c.x) + 0.5f) * sx - 0.5f;
    kp.y = (static_cast<float>(c.y) + 0.5f) * sy - 0.5f;
    kp.size_px = (2 * kPatchRadius + 1) * 0.5f * (sx + sy);  // the patch at this level
    kp.response = c.response;
    kp.octave = static_cast<int16_t>(level);
    if (!options_.upright) {
      kp.angle_deg = CentroidAngleDeg(levels_[static_cast<size_t>(level)], c.x, c.y);
    } else if (image_from_reference) {
      // The reference x axis at this keypoint: map it back, step one pixel
      // along x in the reference, map forward.
      const cv::Matx33d& h = *image_from_reference;
      const cv::Vec3d r = reference_from_image * cv::Vec3d(kp.x, kp.y, 1.0);
      const cv::Vec3d a = h * cv::Vec3d(r[0] / r[2], r[1] / r[2], 1.0);
      const cv::Vec3d b = h * cv::Vec3d(r[0] / r[2] + 1.0, r[1] / r[2], 1.0);
      double angle = std::atan2(b[1] / b[2] - a[1] / a[2], b[0] / b[2] - a[0] / a[2]) * 180.0 / std::numbers::pi;
      if (angle < 0) angle += 360.0;
      kp.angle_deg = static_cast<float>(angle);
    }
    DescribeBrief(smoothed_[static_cast<size_t>(level)], c.x, c.y, kp.angle_deg, descriptor);
    if (!out->Push(kp, descriptor, kBriefBytes)) return;
  }
}

cv::Point FeatureExtractor::DescriptorPixel(const Keypoint& kp) const {
  // The inverse of the level-0 position Describe gives a corner.
  const size_t level = static_cast<size_t>(kp.octave);
  return {static_cast<int>(std::lround((kp.x + 0.5f) / level_scale_x_[level] - 0.5f)),
          static_cast<int>(std::lround((kp.y + 0.5f) / level_scale_y_[level] - 0.5f))};
}

int FeatureExtractor::Extract(const cv::Mat& image, const cv::Mat& mask, FeatureSet* out,
                              const cv::Matx33d* image_from_reference) {
  out->Clear(options_.type);
  if (image.empty()) return 0;
  if (!mask.empty() && (mask.size() != image.size() || mask.type() != CV_8UC1))
    throw std::invalid_argument("FeatureExtractor: the mask must be 8-bit and of the image's size");
  const cv::Mat* gray = &image;
  if (image.channels() == 3 || image.channels() == 4) {
    cv::cvtColor(image, gray_, image.channels() == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
    gray = &gray_;
  } else if (image.type() != CV_8UC1) {
    throw std::invalid_argument("FeatureExtractor: an 8-bit image");
  }
  Reserve(gray->cols, gray->rows);
  BuildPyramid(Preprocess(*gray));
  kept_.clear();
  kept_level_.clear();
  for (int i = 0; i < options_.pyramid_levels; ++i) DetectLevel(i, mask, level_budget_[static_cast<size_t>(i)]);
  Describe(image_from_reference, out);
  return out->size();
}

}  // namespace mavloc
