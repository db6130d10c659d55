// mavloc-score-oracle-pairs: how well the extractor (common/features, the
// tile defaults) matches a flight's frames with the views rendered at their
// true poses, the pairs `mavloc-diagnose --oracle DIR` writes
// (frame_NNNNNN_undistorted.png, frame_NNNNNN_oracle.png). Both images show
// the scene from the same pose, so a match is correct when its two
// keypoints are within --tolerance-px of each other. Prints the mean count
// of ratio-test matches and of correct ones per pair.
//
//   mavloc-score-oracle-pairs DIR [--step N] [--ratio R] [--tolerance-px P]
//
// Exit status: 0 scored, 1 no pair in DIR, 2 bad command line.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "common/features/features.h"

namespace {

int Usage(const char* why) {
  std::fprintf(stderr, "mavloc-score-oracle-pairs: %s\nusage: mavloc-score-oracle-pairs DIR [--step N] [--ratio R] "
               "[--tolerance-px P]\n", why);
  return 2;
}

int Hamming(const uint8_t* a, const uint8_t* b) {
  int d = 0;
  for (int i = 0; i < mavloc::kDescriptorStrideBytes; ++i) d += __builtin_popcount(static_cast<unsigned>(a[i] ^ b[i]));
  return d;
}

// Ratio-test matches a -> b (nearest over second nearest below ratio) and
// how many of them are within the tolerance.
void Score(const mavloc::FeatureSet& a, const mavloc::FeatureSet& b, double ratio, double tolerance, long* matches,
           long* correct) {
  for (int i = 0; i < a.size(); ++i) {
    int best = 1 << 30, second = 1 << 30, best_j = -1;
    for (int j = 0; j < b.size(); ++j) {
      const int d = Hamming(a.descriptor(i), b.descriptor(j));
      if (d < best) {
        second = best;
        best = d;
        best_j = j;
      } else if (d < second) {
        second = d;
      }
    }
    if (best_j < 0 || !(best < ratio * second)) continue;
    ++*matches;
    const double dx = a.keypoints()[i].x - b.keypoints()[best_j].x, dy = a.keypoints()[i].y - b.keypoints()[best_j].y;
    if (dx * dx + dy * dy < tolerance * tolerance) ++*correct;
  }
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mavloc;
  if (argc < 2) return Usage("a directory is needed");
  const std::string dir = argv[1];
  int step = 1;
  double ratio = 0.8, tolerance = 5;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return Usage(("a value is missing after " + a).c_str());
    char* end = nullptr;
    const double v = std::strtod(argv[++i], &end);
    if (end == argv[i] || *end != '\0') return Usage(("not a number after " + a).c_str());
    if (a == "--step" && v >= 1 && v <= 1000) step = static_cast<int>(v);
    else if (a == "--ratio" && v > 0 && v <= 1) ratio = v;
    else if (a == "--tolerance-px" && v > 0 && v <= 100) tolerance = v;
    else return Usage(("unknown option or value out of range: " + a).c_str());
  }
  std::vector<std::string> frames;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string(), suffix = "_undistorted.png";
    if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
      frames.push_back(name.substr(0, name.size() - suffix.size()));
  }
  std::sort(frames.begin(), frames.end());
  FeatureOptions fo = DefaultTileFeatureOptions();
  FeatureExtractor extractor(fo);
  FeatureSet a(fo.max_keypoints), b(fo.max_keypoints);
  long pairs = 0, matches = 0, correct = 0;
  for (size_t k = 0; k < frames.size(); k += static_cast<size_t>(step)) {
    const std::string base = (std::filesystem::path(dir) / frames[k]).string();
    const cv::Mat frame = cv::imread(base + "_undistorted.png", cv::IMREAD_GRAYSCALE);
    const cv::Mat oracle = cv::imread(base + "_oracle.png", cv::IMREAD_GRAYSCALE);
    if (frame.empty() || oracle.empty() || frame.size() != oracle.size()) continue;
    extractor.Extract(frame, cv::Mat(), &a);
    extractor.Extract(oracle, oracle > 0, &b);  // the oracle view is black where the model has no texture
    Score(a, b, ratio, tolerance, &matches, &correct);
    ++pairs;
  }
  if (pairs == 0) {
    std::fprintf(stderr, "mavloc-score-oracle-pairs: %s: no frame_*_undistorted.png / _oracle.png pair\n", dir.c_str());
    return 1;
  }
  std::printf("%ld pairs: %.1f ratio-test matches, %.1f correct (within %.1f px) per pair\n", pairs,
              static_cast<double>(matches) / pairs, static_cast<double>(correct) / pairs, tolerance);
  return 0;
}
