#include "common/features/fast.h"

#include <algorithm>
#include <stdexcept>

namespace mavloc {

const int kFastCircle[16][2] = {{0, -3}, {1, -3}, {2, -2}, {3, -1}, {3, 0},  {3, 1},  {2, 2},  {1, 3},
                                {0, 3},  {-1, 3}, {-2, 2}, {-3, 1}, {-3, 0}, {-3, -1}, {-2, -2}, {-1, -3}};

namespace {

// Whether the 16-bit circular mask has a run of 9 set bits.
inline bool HasRunOf9(uint32_t m) {
  m |= m << 16;  // circular: bit j of `run` says bits j..j+8 are all set, j < 16 covers every start
  uint32_t run = m;
  for (int i = 1; i < 9; ++i) run &= m >> i;
  return (run & 0xFFFF) != 0;
}

// The largest t such that 9 contiguous differences all exceed t (d: 16
// signed differences, negated for dark corners), or 0: the best over the
// 16 starts of the minimum of 9 in a row, by doubling (pairs, fours,
// eights, plus the ninth).
inline int BestArc(const int* d) {
  int d2[24];
  for (int i = 0; i < 24; ++i) d2[i] = d[i & 15];
  int m2[23], m4[21], m8[17];
  for (int i = 0; i < 23; ++i) m2[i] = std::min(d2[i], d2[i + 1]);
  for (int i = 0; i < 21; ++i) m4[i] = std::min(m2[i], m2[i + 2]);
  for (int i = 0; i < 17; ++i) m8[i] = std::min(m4[i], m4[i + 4]);
  int best = 0;
  for (int i = 0; i < 16; ++i) best = std::max(best, std::min(m8[i], d2[i + 8]));
  return best;
}

// The full test of a pixel that passed the compass test: the score, or 0.
inline int FullScore(const uint8_t* p, const int* offsets, int threshold) {
  const int c = p[0];
  int d[16];
  uint32_t bright_mask = 0, dark_mask = 0;
  for (int i = 0; i < 16; ++i) {
    d[i] = p[offsets[i]] - c;
    bright_mask |= static_cast<uint32_t>(d[i] > threshold) << i;
    dark_mask |= static_cast<uint32_t>(d[i] < -threshold) << i;
  }
  int score = 0;
  if (HasRunOf9(bright_mask)) score = BestArc(d);
  if (HasRunOf9(dark_mask)) {
    for (int& v : d) v = -v;
    score = std::max(score, BestArc(d));
  }
  // The largest threshold still passing is one below the weakest difference of the best arc.
  return score > threshold ? std::min(score - 1, 255) : 0;
}

// Any 9 contiguous of the 16 include two of the four compass points: a
// corner has two of them beyond the threshold on one side.
inline bool PassesCompass(const uint8_t* p, const int* offsets, int threshold) {
  const int c = p[0], hi = c + threshold, lo = c - threshold;
  const int n = p[offsets[0]], e = p[offsets[4]], s = p[offsets[8]], w = p[offsets[12]];
  const int bright = (n > hi) + (e > hi) + (s > hi) + (w > hi);
  const int dark = (n < lo) + (e < lo) + (s < lo) + (w < lo);
  return bright >= 2 || dark >= 2;
}

inline int ScoreAt(const uint8_t* p, const int* offsets, int threshold) {
  return PassesCompass(p, offsets, threshold) ? FullScore(p, offsets, threshold) : 0;
}

void CircleOffsets(size_t step, int* offsets) {
  for (int i = 0; i < 16; ++i) offsets[i] = kFastCircle[i][1] * static_cast<int>(step) + kFastCircle[i][0];
}

}  // namespace

int FastScore(const cv::Mat& image, int x, int y, int threshold) {
  int offsets[16];
  CircleOffsets(image.step, offsets);
  return ScoreAt(image.ptr<uint8_t>(y) + x, offsets, threshold);
}

FastDetector::FastDetector(int max_width, int max_height)
    : scores_(max_height, max_width, CV_8UC1), bright_(static_cast<size_t>(max_width)), dark_(static_cast<size_t>(max_width)) {}

int FastDetector::Detect(const cv::Mat& image, int threshold, int border, std::vector<Corner>* out) {
  out->clear();
  if (image.type() != CV_8UC1) throw std::invalid_argument("FastDetector: CV_8UC1 only");
  const int w = image.cols, h = image.rows;
  border = std::max(border, 3);
  if (w <= 2 * border || h <= 2 * border) return 0;
  if (scores_.cols < w || scores_.rows < h) scores_.create(std::max(h, scores_.rows), std::max(w, scores_.cols), CV_8UC1);
  int offsets[16];
  CircleOffsets(image.step, offsets);
  // Scores one pixel beyond the detection window, so that its edge
  // corners are compared with real neighbours (they are still >= 3 inside).
  const int s0 = std::max(border - 1, 3);
  for (int y = s0 - 1; y < std::min(h - s0 + 1, h); ++y) std::fill_n(scores_.ptr<uint8_t>(y), w, uint8_t{0});
  if (bright_.size() < static_cast<size_t>(w)) {
    bright_.resize(static_cast<size_t>(w));
    dark_.resize(static_cast<size_t>(w));
  }
  uint16_t* bright = bright_.data();
  uint16_t* dark = dark_.data();
  for (int y = s0; y < h - s0; ++y) {
    const uint8_t* row = image.ptr<uint8_t>(y);
    uint8_t* score = scores_.ptr<uint8_t>(y);
    // The 16 comparisons of every pixel of the row as two bit masks, one
    // circle position at a time over the whole row (vectorised), then the
    // run-of-9 test on the masks; the score only for the corners.
    std::fill(bright + s0, bright + w - s0, uint16_t{0});
    std::fill(dark + s0, dark + w - s0, uint16_t{0});
    for (int i = 0; i < 16; ++i) {
      const uint8_t* q = row + offsets[i];
      for (int x = s0; x < w - s0; ++x) {
        const int c = row[x], v = q[x];
        bright[x] = static_cast<uint16_t>(bright[x] | ((v > c + threshold) << i));
        dark[x] = static_cast<uint16_t>(dark[x] | ((v < c - threshold) << i));
      }
    }
    for (int x = s0; x < w - s0; ++x)
      score[x] = (HasRunOf9(bright[x]) || HasRunOf9(dark[x])) ? static_cast<uint8_t>(FullScore(row + x, offsets, threshold)) : 0;
  }
  const size_t capacity = out->capacity();
  for (int y = border; y < h - border; ++y) {
    const uint8_t* above = scores_.ptr<uint8_t>(y - 1);
    const uint8_t* here = scores_.ptr<uint8_t>(y);
    const uint8_t* below = scores_.ptr<uint8_t>(y + 1);
    for (int x = border; x < w - border; ++x) {
      const int v = here[x];
      if (v == 0) continue;
      // Strict maximum; on ties the later pixel (in scan order) wins, so
      // that a plateau keeps exactly one corner.
      if (v < above[x - 1] || v < above[x] || v < above[x + 1] || v < here[x - 1] || v <= here[x + 1] ||
          v <= below[x - 1] || v <= below[x] || v <= below[x + 1])
        continue;
      if (out->size() >= capacity) return static_cast<int>(out->size());
      out->push_back(Corner{static_cast<int16_t>(x), static_cast<int16_t>(y), static_cast<int16_t>(v), 0.0f});
    }
  }
  return static_cast<int>(out->size());
}

}  // namespace mavloc
