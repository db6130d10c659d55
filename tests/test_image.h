// A synthetic grey photograph for tests that need some textured image but no
// particular scene: a "dead leaves" picture (overlapping discs, rotated
// rectangles and strokes, large ones first, sizes log-uniform), so that
// corners and blobs exist at every scale, softened like a lens and with
// sensor noise. The same seed gives the same pixels everywhere (cv::RNG).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace mavloc::testing {

inline cv::Mat SyntheticPhoto(int width, int height, uint64_t seed = 1) {
  cv::RNG rng(seed);
  cv::Mat image(height, width, CV_8U);
  for (int y = 0; y < height; ++y)  // soft shading under everything
    for (int x = 0; x < width; ++x)
      image.at<uint8_t>(y, x) = static_cast<uint8_t>(90 + 60 * x / width + 40 * y / height);
  const double min_size = 3, max_size = std::min(width, height) / 5.0;
  std::vector<double> sizes(static_cast<size_t>(width) * height / 150);
  for (double& s : sizes) s = std::exp(rng.uniform(std::log(min_size), std::log(max_size)));
  std::sort(sizes.begin(), sizes.end(), [](double a, double b) { return a > b; });
  for (const double size : sizes) {
    const cv::Point2f centre(rng.uniform(0.f, static_cast<float>(width)), rng.uniform(0.f, static_cast<float>(height)));
    const cv::Scalar grey(rng.uniform(15, 240));
    switch (rng.uniform(0, 3)) {
      case 0:
        cv::circle(image, centre, static_cast<int>(size / 2), grey, cv::FILLED, cv::LINE_AA);
        break;
      case 1: {
        const cv::RotatedRect box(
            centre, cv::Size2f(static_cast<float>(size), static_cast<float>(size * rng.uniform(0.3, 1.0))),
            rng.uniform(0.f, 180.f));
        cv::Point2f corners[4];
        box.points(corners);
        std::vector<cv::Point> polygon(corners, corners + 4);
        cv::fillConvexPoly(image, polygon, grey, cv::LINE_AA);
        break;
      }
      default: {
        const double angle = rng.uniform(0.0, CV_PI);
        const cv::Point2f half(static_cast<float>(size * std::cos(angle)), static_cast<float>(size * std::sin(angle)));
        cv::line(image, centre - half, centre + half, grey, rng.uniform(1, 4), cv::LINE_AA);
      }
    }
  }
  cv::GaussianBlur(image, image, cv::Size(0, 0), 0.8);
  cv::Mat noise(image.size(), CV_16S);
  rng.fill(noise, cv::RNG::NORMAL, 0, 3);
  cv::Mat noisy;
  image.convertTo(noisy, CV_16S);
  noisy += noise;
  noisy.convertTo(image, CV_8U);
  return image;
}

}  // namespace mavloc::testing
