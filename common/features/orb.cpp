#include "common/features/orb.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace mavloc {
const std::array<BriefPair, kBriefPairs>& BriefPattern() {
  static constexpr std::array<BriefPair, kBriefPairs> kPattern = {{
#include "common/features/brief_pattern.inc"
  }};
  return kPattern;
}

uint64_t BriefPatternHash() {
  uint64_t hash = 1469598103934665603ull;
  for (const BriefPair& q : BriefPattern())
    for (int v : {q.x1, q.y1, q.x2, q.y2}) hash = (hash ^ static_cast<uint8_t>(v)) * 1099511628211ull;
  return hash;
}

float HarrisResponse(const cv::Mat& image, int x, int y, int block_size, float k) {
  const int r = block_size / 2;
  const size_t step = image.step;
  float a = 0, b = 0, c = 0;
  for (int v = -r; v <= r; ++v) {
    const uint8_t* p = image.ptr<uint8_t>(y + v) + x;
    for (int u = -r; u <= r; ++u) {
      const uint8_t* q = p + u;
      const int up = -static_cast<int>(step), down = static_cast<int>(step);
      const float dx = static_cast<float>((q[up + 1] + 2 * q[1] + q[down + 1]) - (q[up - 1] + 2 * q[-1] + q[down - 1]));
      const float dy = static_cast<float>((q[down - 1] + 2 * q[down] + q[down + 1]) - (q[up - 1] + 2 * q[up] + q[up + 1]));
      a += dx * dx;
      b += dy * dy;
      c += dx * dy;
    }
  }
  // Sobel gains 4 per unit step; normalise by 4 * block_size * 255 per gradient factor.
  const float scale = 1.0f / (4.0f * static_cast<float>(block_size) * 255.0f);
  const float s4 = scale * scale * scale * scale;
  return (a * b - c * c - k * (a + b) * (a + b)) * s4;
}

float CentroidAngleDeg(const cv::Mat& image, int x, int y) {
  long m01 = 0, m10 = 0;
  for (int v = -kPatchRadius; v <= kPatchRadius; ++v) {
    const uint8_t* row = image.ptr<uint8_t>(y + v) + x;
    const int half = static_cast<int>(std::sqrt(static_cast<double>(kPatchRadius * kPatchRadius - v * v)));
    long sum = 0, xsum = 0;
    for (int u = -half; u <= half; ++u) {
      sum += row[u];
      xsum += static_cast<long>(u) * row[u];
    }
    m10 += xsum;
    m01 += static_cast<long>(v) * sum;
  }
  float angle = static_cast<float>(std::atan2(static_cast<double>(m01), static_cast<double>(m10)) * 180.0 / std::numbers::pi);
  if (angle < 0) angle += 360.0f;
  if (angle >= 360.0f) angle -= 360.0f;
  return angle;
}

void DescribeBrief(const cv::Mat& smoothed, int x, int y, float angle_deg, uint8_t* out) {
  const std::array<BriefPair, kBriefPairs>& pattern = BriefPattern();
  const uint8_t* centre = smoothed.ptr<uint8_t>(y) + x;
  const long step = static_cast<long>(smoothed.step);
  std::fill(out, out + kBriefBytes, uint8_t{0});
  if (angle_deg == 0.0f) {
    for (int i = 0; i < kBriefPairs; ++i) {
      const BriefPair& p = pattern[static_cast<size_t>(i)];
      const bool bit = centre[p.y1 * step + p.x1] < centre[p.y2 * step + p.x2];
      out[i >> 3] = static_cast<uint8_t>(out[i >> 3] | (bit << (i & 7)));
    }
    return;
  }
  const double a = angle_deg * std::numbers::pi / 180.0;
  const float cs = static_cast<float>(std::cos(a)), sn = static_cast<float>(std::sin(a));
  // The pattern's x axis along angle_deg: a point (u, v) lands at
  // (u cos - v sin, u sin + v cos), rounded to the pixel.
  auto at = [&](int u, int v) {
    const int px = static_cast<int>(std::lround(cs * static_cast<float>(u) - sn * static_cast<float>(v)));
    const int py = static_cast<int>(std::lround(sn * static_cast<float>(u) + cs * static_cast<float>(v)));
    return centre[py * step + px];
  };
  for (int i = 0; i < kBriefPairs; ++i) {
    const BriefPair& p = pattern[static_cast<size_t>(i)];
    const bool bit = at(p.x1, p.y1) < at(p.x2, p.y2);
    out[i >> 3] = static_cast<uint8_t>(out[i >> 3] | (bit << (i & 7)));
  }
}

}  // namespace mavloc
