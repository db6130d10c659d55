// mavloc-learn-pattern: learns the descriptor's comparison pattern
// (tools/features/pattern_learning.h) from the keypoints the extractor
// finds in a set of images, described as tiles describe them
// (DefaultTileFeatureOptions), each keypoint's patch paired with its twin
// in perturbed copies of its image, and writes the pattern as the table
// common/features/brief_pattern.inc.
//
//   mavloc-learn-pattern --out FILE [--keypoints N] [--candidates N]
//                        [--copies N] [--seed N] IMAGE...
//
// A perturbed copy: the image through a random homography (rotation up to
// 8 deg, scale 0.85-1.15 per axis, a perspective foreshortening of up to
// 20% across the image, a shift of up to 10 px), then a gain 0.7-1.3, an
// offset of up to 25 grey levels and Gaussian noise of sigma up to 4.
// Exit status: 0 written, 1 an image cannot be read or too few keypoints,
// 2 bad command line.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/features/features.h"
#include "common/random.h"
#include "tools/features/pattern_learning.h"

namespace {

int Usage(const char* why) {
  std::fprintf(stderr, "mavloc-learn-pattern: %s\nusage: mavloc-learn-pattern --out FILE [--keypoints N] "
               "[--candidates N] IMAGE...\n", why);
  return 2;
}

bool ParseCount(const char* text, long lo, long hi, long* out) {
  char* end = nullptr;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v < lo || v > hi) return false;
  *out = v;
  return true;
}

// A random perturbation of the image (see the header) and where it is valid.
cv::Matx33d Perturb(const cv::Mat& image, uint64_t& rng, cv::Mat* out, cv::Mat* valid) {
  using mavloc::RandomUniform;
  const double w = image.cols, h = image.rows;
  const double angle = RandomUniform(rng, -8, 8) * CV_PI / 180, sx = RandomUniform(rng, 0.85, 1.15),
               sy = RandomUniform(rng, 0.85, 1.15);
  const double px = RandomUniform(rng, -0.2, 0.2) / w, py = RandomUniform(rng, -0.2, 0.2) / h;
  const cv::Matx33d to_centre(1, 0, -w / 2, 0, 1, -h / 2, 0, 0, 1);
  const cv::Matx33d back(1, 0, w / 2 + RandomUniform(rng, -10, 10), 0, 1, h / 2 + RandomUniform(rng, -10, 10), 0, 0, 1);
  const cv::Matx33d rotate_scale(sx * std::cos(angle), -sy * std::sin(angle), 0, sx * std::sin(angle),
                                 sy * std::cos(angle), 0, 0, 0, 1);
  const cv::Matx33d perspective(1, 0, 0, 0, 1, 0, px, py, 1);
  const cv::Matx33d warp = back * perspective * rotate_scale * to_centre;
  cv::Mat warped;
  cv::warpPerspective(image, warped, warp, image.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::warpPerspective(cv::Mat(image.size(), CV_8U, cv::Scalar(255)), *valid, warp, image.size(), cv::INTER_NEAREST,
                      cv::BORDER_CONSTANT, 0);
  const double gain = RandomUniform(rng, 0.7, 1.3), offset = RandomUniform(rng, -25, 25),
               sigma = RandomUniform(rng, 0, 4);
  out->create(image.size(), CV_8U);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      const double v = gain * warped.at<uint8_t>(y, x) + offset + sigma * mavloc::RandomGaussian(rng);
      out->at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(v);
    }
  return warp;
}

// The patches of a's keypoints and their twins in b = warp(a), where the
// twin's patch lies wholly inside b's valid region.
void AddTwins(const mavloc::FeatureExtractor& a_extractor, const mavloc::FeatureSet& a_features,
              const mavloc::FeatureExtractor& b_extractor, const cv::Matx33d& warp, const cv::Mat& b_valid,
              mavloc::PatchSet* patches, mavloc::PatchSet* twins) {
  using namespace mavloc;
  for (int k = 0; k < a_features.size(); ++k) {
    const Keypoint& kp = a_features.keypoints()[k];
    const cv::Vec3d q = warp * cv::Vec3d(kp.x, kp.y, 1);
    Keypoint twin = kp;
    twin.x = static_cast<float>(q[0] / q[2]);
    twin.y = static_cast<float>(q[1] / q[2]);
    const cv::Mat& b_level = b_extractor.DescriptorImage(twin);
    const cv::Point pb = b_extractor.DescriptorPixel(twin);
    if (pb.x <= kPatchRadius || pb.y <= kPatchRadius || pb.x >= b_level.cols - kPatchRadius - 1 ||
        pb.y >= b_level.rows - kPatchRadius - 1)
      continue;
    // The patch's corners at level 0 (size_px is the patch's diameter there).
    const float r = 0.5f * kp.size_px + 2;
    bool inside = true;
    for (float dy : {-r, r})
      for (float dx : {-r, r}) {
        const int x = static_cast<int>(twin.x + dx), y = static_cast<int>(twin.y + dy);
        inside = inside && x >= 0 && y >= 0 && x < b_valid.cols && y < b_valid.rows && b_valid.at<uint8_t>(y, x);
      }
    if (!inside) continue;
    const cv::Point pa = a_extractor.DescriptorPixel(kp);
    patches->Add(a_extractor.DescriptorImage(kp), pa.x, pa.y);
    twins->Add(b_level, pb.x, pb.y);
  }
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mavloc;
  // OpenCV's scalar paths only (its warp dispatches to the CPU's SIMD
  // kernels otherwise), so that every machine learns the same table.
  cv::setUseOptimized(false);
  std::string out_path;
  long keypoints = 1500, copies = 4, candidates = 100000, seed = 20140531;
  PatternLearningOptions options;
  std::vector<std::string> images;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--out" && i + 1 < argc) {
      out_path = argv[++i];
    } else if (a == "--keypoints" && i + 1 < argc) {
      if (!ParseCount(argv[++i], 1, 100000, &keypoints)) return Usage("--keypoints must be in [1, 100000]");
    } else if (a == "--candidates" && i + 1 < argc) {
      if (!ParseCount(argv[++i], kBriefPairs, 250000, &candidates)) return Usage("--candidates must be in [256, 250000]");
    } else if (a == "--copies" && i + 1 < argc) {
      if (!ParseCount(argv[++i], 1, 100, &copies)) return Usage("--copies must be in [1, 100]");
    } else if (a == "--seed" && i + 1 < argc) {
      if (!ParseCount(argv[++i], 0, 0x7fffffffl, &seed)) return Usage("--seed must be in [0, 2^31)");
    } else if (!a.empty() && a[0] == '-') {
      return Usage(("unknown option " + a).c_str());
    } else {
      images.push_back(a);
    }
  }
  if (out_path.empty() || images.empty()) return Usage("--out and at least one image are needed");

  options.candidates = static_cast<int>(candidates);
  options.seed = static_cast<uint64_t>(seed);
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = static_cast<int>(keypoints);
  FeatureExtractor original(fo), perturbed(fo);
  FeatureSet features(fo.max_keypoints), unused(fo.max_keypoints);
  PatchSet patches, twins;
  uint64_t rng = static_cast<uint64_t>(seed);
  for (const std::string& path : images) {
    const cv::Mat image = cv::imread(path, cv::IMREAD_GRAYSCALE);
    if (image.empty()) {
      std::fprintf(stderr, "mavloc-learn-pattern: %s: cannot read the image\n", path.c_str());
      return 1;
    }
    original.Extract(image, cv::Mat(), &features);
    for (long c = 0; c < copies; ++c) {
      cv::Mat copy, valid;
      const cv::Matx33d warp = Perturb(image, rng, &copy, &valid);
      perturbed.Extract(copy, cv::Mat(), &unused);
      AddTwins(original, features, perturbed, warp, valid, &patches, &twins);
    }
  }
  PatternLearningReport report;
  std::array<BriefPair, kBriefPairs> pattern;
  try {
    pattern = LearnPattern(patches, twins, options, &report);
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "mavloc-learn-pattern: %s\n", e.what());
    return 1;
  }
  const std::string tmp = out_path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << "// The descriptor's comparison pattern (x1, y1, x2, y2), written by\n"
           "// mavloc-learn-pattern (tools/features/pattern_learning.h); see\n"
           "// common/features/orb.h for the images it was learned from.\n"
        << PatternSource(pattern);
    if (!out.good()) {
      std::fprintf(stderr, "mavloc-learn-pattern: %s: cannot write\n", tmp.c_str());
      return 1;
    }
  }
  if (std::rename(tmp.c_str(), out_path.c_str()) != 0) {
    std::fprintf(stderr, "mavloc-learn-pattern: %s: cannot write\n", out_path.c_str());
    return 1;
  }
  std::printf("%d patch twins, %d candidates, correlation bound %.2f, mean |P(bit) - 0.5| %.4f, "
              "mean |correlation| %.4f, mean flip rate %.4f\n",
              report.patches, report.candidates, report.final_correlation_bound, report.mean_abs_bit_bias,
              report.mean_abs_correlation, report.mean_flip_rate);
  return 0;
}
