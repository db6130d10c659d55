// FAST-9 corners (Rosten and Drummond, "Machine learning for high-speed
// corner detection", ECCV 2006): a pixel is a corner when 9 contiguous
// pixels of the 16 on the Bresenham circle of radius 3 around it are all
// brighter than it by more than `threshold`, or all darker. Its score is
// the largest threshold at which it still is one; corners that are not the
// strict maximum of their 3 x 3 neighbourhood are suppressed.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace mavloc {

struct Corner {
  int16_t x = 0, y = 0;
  int16_t score = 0;  // FAST score, 1..255
  float response = 0; // filled by the ranking that follows (Harris)
};

// The circle's 16 offsets (dx, dy), clockwise from the top.
extern const int kFastCircle[16][2];

// The FAST score of the pixel at (x, y) (3 <= x < cols - 3, same for y):
// 0 if it is not a corner at `threshold`, else the largest t >= threshold
// at which it is.
int FastScore(const cv::Mat& image, int x, int y, int threshold);

class FastDetector {
 public:
  // max_width x max_height: the largest image; buffers are sized for it.
  FastDetector(int max_width, int max_height);
  // Corners of an 8-bit image at least `border` (>= 3) pixels inside it,
  // after 3 x 3 non-maximum suppression, into *out (cleared first) up to
  // out->capacity() (the strongest are not preferred: raise the threshold
  // if it fills). Returns the count.
  int Detect(const cv::Mat& image, int threshold, int border, std::vector<Corner>* out);

 private:
  cv::Mat scores_;                     // CV_8UC1: FAST score or 0, the image's size
  std::vector<uint8_t> bright_, dark_, high_, low_;  // one row's counts and bounds
};

}  // namespace mavloc
