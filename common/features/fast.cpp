#include "common/features/fast.h"

#include <algorithm>
#include <stdexcept>

namespace mavloc {

const int kFastCircle[16][2] = {{0, -3}, {1, -3}, {2, -2}, {3, -1}, {3, 0},  {3, 1},  {2, 2},  {1, 3},
                                {0, 3},  {-1, 3}, {-2, 2}, {-3, 1}, {-3, 0}, {-3, -1}, {-2, -2}, {-1, -3}};

namespace {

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

// The score of a pixel, or 0: with d the 16 differences to the centre, a
// bright corner at t has a run of 9 with all d > t, a dark one all d < -t,
// so the largest such t is one below the better of BestArc(d), BestArc(-d).
inline int FullScore(const uint8_t* p, const int* offsets, int threshold) {
  const int c = p[0];
  int d[16], n[16];
  for (int i = 0; i < 16; ++i) {
    d[i] = p[offsets[i]] - c;
    n[i] = -d[i];
  }
  const int best = std::max(BestArc(d), BestArc(n));
  return best > threshold ? std::min(best - 1, 255) : 0;
}

// FullScore of kLanes pixels at once (lane by lane in the innermost loops,
// which vectorise): xs the pixels' columns in `row`.
constexpr int kLanes = 8;
void ScoreLanes(const uint8_t* row, const int* xs, const int* offsets, int threshold, int* scores) {
  int16_t d[24][kLanes], n[24][kLanes];
  for (int l = 0; l < kLanes; ++l) {
    const uint8_t* p = row + xs[l];
    for (int i = 0; i < 16; ++i) {
      d[i][l] = static_cast<int16_t>(p[offsets[i]] - p[0]);
      n[i][l] = static_cast<int16_t>(-d[i][l]);
    }
  }
  for (int i = 16; i < 24; ++i)
    for (int l = 0; l < kLanes; ++l) {
      d[i][l] = d[i - 16][l];
      n[i][l] = n[i - 16][l];
    }
  auto best_arc = [](int16_t (*v)[kLanes], int16_t* best) {
    int16_t m2[23][kLanes], m4[21][kLanes], m8[17][kLanes];
    for (int i = 0; i < 23; ++i)
      for (int l = 0; l < kLanes; ++l) m2[i][l] = std::min(v[i][l], v[i + 1][l]);
    for (int i = 0; i < 21; ++i)
      for (int l = 0; l < kLanes; ++l) m4[i][l] = std::min(m2[i][l], m2[i + 2][l]);
    for (int i = 0; i < 17; ++i)
      for (int l = 0; l < kLanes; ++l) m8[i][l] = std::min(m4[i][l], m4[i + 4][l]);
    for (int l = 0; l < kLanes; ++l) best[l] = 0;
    for (int i = 0; i < 16; ++i)
      for (int l = 0; l < kLanes; ++l) best[l] = std::max(best[l], std::min(m8[i][l], v[i + 8][l]));
  };
  int16_t bd[kLanes], bn[kLanes];
  best_arc(d, bd);
  best_arc(n, bn);
  for (int l = 0; l < kLanes; ++l) {
    const int best = std::max(bd[l], bn[l]);
    scores[l] = best > threshold ? std::min(best - 1, 255) : 0;
  }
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
    : scores_(max_height, max_width, CV_8UC1), bright_(static_cast<size_t>(max_width)),
      dark_(static_cast<size_t>(max_width)), high_(static_cast<size_t>(max_width)), low_(static_cast<size_t>(max_width)) {}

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
    for (std::vector<uint8_t>* v : {&bright_, &dark_, &high_, &low_}) v->resize(static_cast<size_t>(w));
  }
  uint8_t* bright = bright_.data();
  uint8_t* dark = dark_.data();
  uint8_t* high = high_.data();
  uint8_t* low = low_.data();
  const int x0 = s0, x1 = w - s0;
  for (int y = s0; y < h - s0; ++y) {
    const uint8_t* row = image.ptr<uint8_t>(y);
    uint8_t* score = scores_.ptr<uint8_t>(y);
    // How many of the 16 circle pixels are brighter than c + t and how many
    // darker than c - t, one circle position at a time over the whole row
    // in 8-bit lanes (vectorised; the bounds saturate, so a bound at 255 or
    // 0 counts nothing). A corner needs 9 on one side; only those pixels get
    // the exact test and the score.
    for (int x = x0; x < x1; ++x) {
      const int c = row[x];
      high[x] = static_cast<uint8_t>(std::min(c + threshold, 255));
      low[x] = static_cast<uint8_t>(std::max(c - threshold, 0));
      bright[x] = 0;
      dark[x] = 0;
    }
    for (int i = 0; i < 16; ++i) {
      const uint8_t* q = row + offsets[i];
      for (int x = x0; x < x1; ++x) {
        bright[x] = static_cast<uint8_t>(bright[x] + (q[x] > high[x]));
        dark[x] = static_cast<uint8_t>(dark[x] + (q[x] < low[x]));
      }
    }
    // The candidates' scores, kLanes at a time (the last batch padded by repeating its last pixel).
    int xs[kLanes], lane_scores[kLanes], lanes = 0;
    auto flush = [&]() {
      for (int l = lanes; l < kLanes; ++l) xs[l] = xs[lanes - 1];
      ScoreLanes(row, xs, offsets, threshold, lane_scores);
      for (int l = 0; l < lanes; ++l) score[xs[l]] = static_cast<uint8_t>(lane_scores[l]);
      lanes = 0;
    };
    for (int x = x0; x < x1; ++x) {
      score[x] = 0;
      if (bright[x] < 9 && dark[x] < 9) continue;
      xs[lanes++] = x;
      if (lanes == kLanes) flush();
    }
    if (lanes > 0) flush();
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
