#include "builder/database_features.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <numeric>

#include "common/dataset_io.h"
#include "common/error.h"

namespace mavloc {

std::string DatabaseFeatureOptions::Check() const {
  std::string why = features.Check();
  if (!why.empty()) return why;
  why = views.Check();
  if (!why.empty()) return why;
  if (max_features_per_cutout < 1) return "max_features_per_cutout must be >= 1";
  if (discontinuity_radius_px < 1 || discontinuity_radius_px > 16) return "discontinuity_radius_px must be in 1..16";
  if (!(max_inverse_depth_curvature > 0)) return "max_inverse_depth_curvature must be > 0";
  if (!(max_range_m > 0)) return "max_range_m must be > 0";
  return "";
}

bool OnSmoothSurface(const cv::Mat& depth, int x, int y, int r, double max_curvature) {
  if (x - r < 0 || y - r < 0 || x + r >= depth.cols || y + r >= depth.rows) return false;
  for (int dy = -r; dy <= r; ++dy)
    for (int dx = -r; dx <= r; ++dx)
      if (!std::isfinite(depth.at<float>(y + dy, x + dx))) return false;
  const double inv0 = 1.0 / depth.at<float>(y, x);
  const double limit = max_curvature * inv0;
  static const int kDirs[4][2] = {{1, 0}, {0, 1}, {1, 1}, {1, -1}};
  for (const auto& d : kDirs) {
    for (int k = 1; k <= r; ++k) {
      // Second difference centred on the keypoint, and on each side of it
      // (a step one pixel beside the keypoint shows in these).
      for (int c = -(r - k); c <= r - k; ++c) {
        const int cx = x + c * d[0], cy = y + c * d[1];
        const double a = 1.0 / depth.at<float>(cy - k * d[1], cx - k * d[0]);
        const double m = 1.0 / depth.at<float>(cy, cx);
        const double b = 1.0 / depth.at<float>(cy + k * d[1], cx + k * d[0]);
        if (std::abs(a + b - 2 * m) > limit) return false;
      }
    }
  }
  return true;
}

CutoutFeatures ExtractDatabaseFeatures(const cv::Mat& cutout_image, const CoordinateMap& map, const RayCaster& caster,
                                       const std::vector<SimulatedView>& views,
                                       const DatabaseFeatureOptions& options, const Mesh* mesh) {
  CutoutFeatures out;
  const cv::Mat valid = map.ValidMask();
  // Capacity: every view may return its full budget.
  FeatureSet raw(static_cast<int>(views.size()) * options.views.max_keypoints_per_view + 1);
  SimulateAndExtract(cutout_image, valid, views, options.views.max_keypoints_per_view, options.features, &raw);
  out.detected = raw.size();

  struct Kept {
    int index;
    Vec3 point;
  };
  std::vector<Kept> kept;
  for (int i = 0; i < raw.size(); ++i) {
    const Keypoint& k = raw.keypoints()[i];
    const int x = static_cast<int>(std::lround(k.x)), y = static_cast<int>(std::lround(k.y));
    if (x < 0 || y < 0 || x >= valid.cols || y >= valid.rows || !map.Valid(x, y)) {
      ++out.rejected_invalid;
      continue;
    }
    if (!OnSmoothSurface(map.depth, x, y, options.discontinuity_radius_px, options.max_inverse_depth_curvature)) {
      ++out.rejected_discontinuity;
      continue;
    }
    Vec3 point;
    double depth_m = 0;
    if (!CastPixel(caster, map.world_from_cam, map.camera, Vec2(k.x, k.y), options.max_range_m, &point, &depth_m, mesh)) {
      ++out.rejected_invalid;
      continue;
    }
    // The sub-pixel ray must land on the same surface as the pixel's.
    const double pixel_depth = map.depth.at<float>(y, x);
    if (std::abs(depth_m - pixel_depth) > 0.05 * pixel_depth) {
      ++out.rejected_discontinuity;
      continue;
    }
    kept.push_back({i, point});
  }
  // Strongest first; ties broken by position and view so the order never
  // depends on the detector's internal order.
  std::sort(kept.begin(), kept.end(), [&](const Kept& a, const Kept& b) {
    const Keypoint& ka = raw.keypoints()[a.index];
    const Keypoint& kb = raw.keypoints()[b.index];
    if (ka.response != kb.response) return ka.response > kb.response;
    if (ka.y != kb.y) return ka.y < kb.y;
    if (ka.x != kb.x) return ka.x < kb.x;
    return ka.view_id < kb.view_id;
  });
  if (kept.size() > static_cast<size_t>(options.max_features_per_cutout)) {
    out.dropped_by_cap = static_cast<int>(kept.size()) - options.max_features_per_cutout;
    kept.resize(static_cast<size_t>(options.max_features_per_cutout));
  }
  out.keypoints.reserve(kept.size());
  out.points_world.reserve(kept.size());
  out.descriptors.resize(kept.size() * kDescriptorStrideBytes);
  for (size_t j = 0; j < kept.size(); ++j) {
    const Keypoint& k = raw.keypoints()[kept[j].index];
    TileKeypoint t;
    t.x = k.x;
    t.y = k.y;
    t.size = k.size_px;
    t.angle = k.angle_deg;
    t.response = k.response;
    t.octave = k.octave;
    t.view_id = static_cast<uint16_t>(std::max<int16_t>(k.view_id, 0));
    out.keypoints.push_back(t);
    out.points_world.push_back(kept[j].point);
    std::memcpy(out.descriptors.data() + j * kDescriptorStrideBytes, raw.descriptor(kept[j].index),
                kDescriptorStrideBytes);
  }
  return out;
}

// ---- cache file ------------------------------------------------------------
namespace {
constexpr char kMagic[8] = {'M', 'V', 'F', 'E', 'A', 'T', '0', '1'};

template <typename T>
void Put(std::string* s, const T& v) {
  s->append(reinterpret_cast<const char*>(&v), sizeof(T));
}
}  // namespace

void WriteCutoutFeatures(const std::string& path, const std::vector<CutoutFeatures>& cutouts) {
  std::string s(kMagic, sizeof kMagic);
  Put(&s, static_cast<uint64_t>(cutouts.size()));
  for (const CutoutFeatures& c : cutouts) {
    Put(&s, static_cast<uint64_t>(c.size()));
    for (int v : {c.detected, c.rejected_invalid, c.rejected_discontinuity, c.dropped_by_cap})
      Put(&s, static_cast<int32_t>(v));
    s.append(reinterpret_cast<const char*>(c.keypoints.data()), c.keypoints.size() * sizeof(TileKeypoint));
    s.append(reinterpret_cast<const char*>(c.descriptors.data()), c.descriptors.size());
    for (const Vec3& p : c.points_world)
      for (int i = 0; i < 3; ++i) Put(&s, p[i]);
  }
  WriteFileAtomic(path, s);
}

std::vector<CutoutFeatures> ReadCutoutFeatures(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot open the feature cache");
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  size_t at = 0;
  auto take = [&](void* dst, size_t n) {
    if (at + n > s.size()) throw InputError(path, "feature cache truncated");
    if (n == 0) return;  // dst may be an empty vector's null data(): memcpy's arguments must not be null (UBSan)
    std::memcpy(dst, s.data() + at, n);
    at += n;
  };
  char magic[8];
  take(magic, sizeof magic);
  if (std::memcmp(magic, kMagic, sizeof kMagic) != 0) throw InputError(path, "not a mavloc feature cache");
  uint64_t count = 0;
  take(&count, sizeof count);
  if (count > (uint64_t{1} << 24)) throw InputError(path, "feature cache corrupt (cutout count)");
  std::vector<CutoutFeatures> out(count);
  for (CutoutFeatures& c : out) {
    uint64_t n = 0;
    take(&n, sizeof n);
    if (n > (uint64_t{1} << 26)) throw InputError(path, "feature cache corrupt (feature count)");
    int32_t stats[4];
    take(stats, sizeof stats);
    c.detected = stats[0];
    c.rejected_invalid = stats[1];
    c.rejected_discontinuity = stats[2];
    c.dropped_by_cap = stats[3];
    c.keypoints.resize(n);
    take(c.keypoints.data(), n * sizeof(TileKeypoint));
    c.descriptors.resize(n * kDescriptorStrideBytes);
    take(c.descriptors.data(), c.descriptors.size());
    c.points_world.resize(n);
    for (Vec3& p : c.points_world) take(p.data(), 3 * sizeof(double));
  }
  if (at != s.size()) throw InputError(path, "feature cache has trailing bytes");
  return out;
}

}  // namespace mavloc
