#include "runtime/features.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

namespace mavloc {

const char* FeatureTypeName(FeatureType type) {
  switch (type) {
    case FeatureType::kOrb: return "orb";
    case FeatureType::kAkaze: return "akaze";
  }
  return "unknown";
}

bool ParseFeatureType(const std::string& name, FeatureType* type) {
  if (name == "orb") { *type = FeatureType::kOrb; return true; }
  if (name == "akaze") { *type = FeatureType::kAkaze; return true; }
  return false;
}

int DescriptorBytes(FeatureType type) { return type == FeatureType::kOrb ? 32 : 61; }

std::string FeatureOptions::Check() const {
  if (max_keypoints < 1) return "max_keypoints must be >= 1";
  if (pyramid_levels < 1 || pyramid_levels > 16) return "pyramid_levels must be in [1, 16]";
  if (!(scale_factor > 1.0f && scale_factor < 2.0f)) return "scale_factor must be in (1, 2)";
  if (fast_threshold < 1 || fast_threshold > 255) return "fast_threshold must be in [1, 255]";
  if (edge_threshold_px < 3) return "edge_threshold_px must be >= 3";
  if (!(akaze_threshold > 0.0f)) return "akaze_threshold must be > 0";
  if (!(contrast_clip >= 0.0f && contrast_clip <= 256.0f)) return "contrast_clip must be in [0, 256]";
  if (contrast_tile_px < 8) return "contrast_tile_px must be >= 8";
  if (!(presmooth_sigma_px >= 0.0f && presmooth_sigma_px <= 5.0f)) return "presmooth_sigma_px must be in [0, 5]";
  if (!(local_norm_sigma_px >= 0.0f && local_norm_sigma_px <= 100.0f)) return "local_norm_sigma_px must be in [0, 100]";
  if (!(local_norm_floor >= 0.5f && local_norm_floor <= 128.0f)) return "local_norm_floor must be in [0.5, 128]";
  if (upright && type != FeatureType::kOrb) return "upright is implemented for ORB only";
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

FeatureExtractor::FeatureExtractor(const FeatureOptions& options) : options_(options) {
  std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("FeatureOptions: " + why);
  if (options.type == FeatureType::kOrb) {
    detector_ = cv::ORB::create(options.max_keypoints, options.scale_factor, options.pyramid_levels,
                                options.edge_threshold_px, 0, 2, cv::ORB::HARRIS_SCORE, 31,
                                options.fast_threshold);
  } else {
    detector_ = cv::AKAZE::create(cv::AKAZE::DESCRIPTOR_MLDB, 0, 3, options.akaze_threshold, 4, 4,
                                  cv::KAZE::DIFF_PM_G2);
  }
  if (options.contrast_clip > 0) clahe_ = cv::createCLAHE(options.contrast_clip);
  cv_keypoints_.reserve(static_cast<size_t>(options.max_keypoints) * 2);
}

FeatureExtractor::~FeatureExtractor() = default;

void FeatureExtractor::Detect(const cv::Mat& image, const cv::Mat& mask,
                              std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors,
                              const cv::Matx33d* image_from_reference) {
  const cv::Mat* gray = &image;
  if (image.channels() == 3) {
    cv::cvtColor(image, gray_, cv::COLOR_BGR2GRAY);
    gray = &gray_;
  } else if (image.channels() == 4) {
    cv::cvtColor(image, gray_, cv::COLOR_BGRA2GRAY);
    gray = &gray_;
  }
  if (clahe_) {
    const int tiles_x = std::max(1, (gray->cols + options_.contrast_tile_px / 2) / options_.contrast_tile_px);
    const int tiles_y = std::max(1, (gray->rows + options_.contrast_tile_px / 2) / options_.contrast_tile_px);
    clahe_->setTilesGridSize(cv::Size(tiles_x, tiles_y));
    clahe_->apply(*gray, normalized_);
    gray = &normalized_;
  }
  if (options_.local_norm_sigma_px > 0) {
    const double sigma = options_.local_norm_sigma_px;
    gray->convertTo(ln_float_, CV_32F);
    cv::multiply(ln_float_, ln_float_, ln_sq_);
    // Reduce by d (an area average: a box of width d, variance d^2 / 12),
    // blur with what is left of sigma at that scale, and interpolate back.
    const int d = std::max(1, static_cast<int>(sigma / 2.5));
    if (d > 1) {
      const cv::Size small((gray->cols + d - 1) / d, (gray->rows + d - 1) / d);
      cv::resize(ln_float_, ln_small_, small, 0, 0, cv::INTER_AREA);
      cv::resize(ln_sq_, ln_small_sq_, small, 0, 0, cv::INTER_AREA);
      const double rest = std::sqrt(std::max(sigma * sigma - d * d / 12.0, 0.25)) / d;
      cv::GaussianBlur(ln_small_, ln_small_blur_, cv::Size(), rest, rest, cv::BORDER_REFLECT);
      cv::GaussianBlur(ln_small_sq_, ln_small_sq_blur_, cv::Size(), rest, rest, cv::BORDER_REFLECT);
      cv::resize(ln_small_blur_, ln_mean_, gray->size(), 0, 0, cv::INTER_LINEAR);
      cv::resize(ln_small_sq_blur_, ln_sq_mean_, gray->size(), 0, 0, cv::INTER_LINEAR);
    } else {
      cv::GaussianBlur(ln_float_, ln_mean_, cv::Size(), sigma, sigma, cv::BORDER_REFLECT);
      cv::GaussianBlur(ln_sq_, ln_sq_mean_, cv::Size(), sigma, sigma, cv::BORDER_REFLECT);
    }
    // out = 128 + 32 (x - mean) / (sqrt(max(E[x^2] - mean^2, 0)) + floor), one pass.
    ln_out_.create(gray->size(), CV_8U);
    const float floor_gray = options_.local_norm_floor;
    for (int y = 0; y < gray->rows; ++y) {
      const float* x = ln_float_.ptr<float>(y);
      const float* m = ln_mean_.ptr<float>(y);
      const float* q = ln_sq_mean_.ptr<float>(y);
      uint8_t* o = ln_out_.ptr<uint8_t>(y);
      for (int i = 0; i < gray->cols; ++i) {
        const float sd = std::sqrt(std::max(q[i] - m[i] * m[i], 0.0f)) + floor_gray;
        o[i] = cv::saturate_cast<uint8_t>(128.0f + 32.0f * (x[i] - m[i]) / sd);
      }
    }
    gray = &ln_out_;
  }
  if (options_.presmooth_sigma_px > 0) {
    cv::GaussianBlur(*gray, smoothed_, cv::Size(), options_.presmooth_sigma_px, options_.presmooth_sigma_px,
                     cv::BORDER_REPLICATE);
    gray = &smoothed_;
  }
  keypoints->clear();
  if (!options_.upright) {
    detector_->detectAndCompute(*gray, mask, *keypoints, *descriptors);
  } else {
    detector_->detect(*gray, *keypoints, mask);
    const cv::Matx33d reference_from_image =
        image_from_reference ? image_from_reference->inv() : cv::Matx33d::eye();
    for (cv::KeyPoint& k : *keypoints) {
      k.angle = 0;
      if (!image_from_reference) continue;
      // The reference x axis at this keypoint: map the keypoint back, step
      // one pixel along x in the reference, map forward.
      const cv::Matx33d& h = *image_from_reference;
      const cv::Vec3d r = reference_from_image * cv::Vec3d(k.pt.x, k.pt.y, 1.0);
      const cv::Vec3d a = h * cv::Vec3d(r[0] / r[2], r[1] / r[2], 1.0);
      const cv::Vec3d b = h * cv::Vec3d(r[0] / r[2] + 1.0, r[1] / r[2], 1.0);
      const double dx = b[0] / b[2] - a[0] / a[2], dy = b[1] / b[2] - a[1] / a[2];
      double angle = std::atan2(dy, dx) * 180.0 / CV_PI;
      if (angle < 0) angle += 360.0;
      k.angle = static_cast<float>(angle);
    }
    // ORB keeps the provided angles when it only describes.
    detector_->compute(*gray, *keypoints, *descriptors);
  }
  // AKAZE has no keypoint budget of its own: keep the strongest. Stable order
  // on ties keeps the result deterministic.
  if (static_cast<int>(keypoints->size()) > options_.max_keypoints) {
    std::vector<int> order(keypoints->size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return (*keypoints)[static_cast<size_t>(a)].response > (*keypoints)[static_cast<size_t>(b)].response;
    });
    order.resize(static_cast<size_t>(options_.max_keypoints));
    std::sort(order.begin(), order.end());
    std::vector<cv::KeyPoint> kept;
    kept.reserve(order.size());
    cv::Mat kept_desc(static_cast<int>(order.size()), descriptors->cols, descriptors->type());
    for (size_t i = 0; i < order.size(); ++i) {
      kept.push_back((*keypoints)[static_cast<size_t>(order[i])]);
      descriptors->row(order[i]).copyTo(kept_desc.row(static_cast<int>(i)));
    }
    keypoints->swap(kept);
    *descriptors = kept_desc;
  }
}

int FeatureExtractor::Extract(const cv::Mat& image, const cv::Mat& mask, FeatureSet* out) {
  out->Clear(options_.type);
  Detect(image, mask, &cv_keypoints_, &cv_descriptors_);
  const int bytes = DescriptorBytes(options_.type);
  for (size_t i = 0; i < cv_keypoints_.size(); ++i) {
    const cv::KeyPoint& k = cv_keypoints_[i];
    Keypoint kp;
    kp.x = k.pt.x;
    kp.y = k.pt.y;
    kp.size_px = k.size;
    kp.angle_deg = k.angle;
    kp.response = k.response;
    kp.octave = static_cast<int16_t>(k.octave & 0xff);
    kp.view_id = 0;
    if (!out->Push(kp, cv_descriptors_.ptr<uint8_t>(static_cast<int>(i)), bytes)) break;
  }
  return out->size();
}

}  // namespace mavloc
