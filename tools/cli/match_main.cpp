// mavloc-match: runs the air-ground matcher and its verification on two
// images, A as the query (drone frame) and B as the database image (with the
// builder's view simulation), and writes the verified matches as CSV
// xa,ya,xb,yb,score; optionally draws them. Exit codes: 0 done, 1 bad input,
// 2 bad usage.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/csv.h"
#include "common/error.h"
#include "tools/cli/match_pair.h"

namespace {

constexpr const char* kUsage =
    "usage: mavloc-match A.jpg B.jpg --out matches.csv [--draw matches.png] [options]\n"
    "  A: query image (drone frame, features once); B: database image (view simulation).\n"
    "  Writes the verified matches as CSV xa,ya,xb,yb,score (pixels; score = ratio-test\n"
    "  margin 1 - d1/d2, higher is better); --draw puts A above B with verified matches\n"
    "  in green and rejected raw matches in red.\n"
    "  options:\n"
    "    --contrast-clip X      CLAHE clip limit before detection, 0 off (default 40, as tiles)\n"
    "    --presmooth SIGMA      Gaussian blur before detection, px, 0 off (default 1)\n"
    "    --no-upright           ORB oriented by the intensity centroid (default: upright,\n"
    "                           for gravity-aligned frames; use it for rotated pairs)\n"
    "    --local-norm SIGMA     local contrast normalisation, Gaussian sigma px, 0 off (default 8)\n"
    "    --plain-features       no CLAHE, no local normalisation, no presmoothing, not upright\n"
    "    --keypoints N          query keypoint budget (default 1500)\n"
    "    --per-view N           keypoints per simulated view of B (default 600)\n"
    "    --tilts T1,T2,...      ASIFT tilts of B (default 1.41421356,2)\n"
    "    --no-views             no view simulation (B described once, like A)\n"
    "    --ratio R              ratio test (default 0.9)\n"
    "    --threshold-px P       homography RANSAC threshold (default 3)\n"
    "    --no-verify            write the raw matches\n"
    "    --max-side N           downscale images whose longer side exceeds N px before\n"
    "                           matching (default 1024; 0: never); coordinates are\n"
    "                           written in the original pixels\n"
    "    --all                  write raw matches with a 'verified' column 0/1\n";

struct UsageError {
  std::string message;
};

std::vector<double> ParseList(const std::string& s) {
  std::vector<double> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (end == item.c_str() || *end != '\0') throw UsageError{"bad number in list: '" + item + "'"};
    out.push_back(v);
  }
  return out;
}

double ParseNumber(const std::string& flag, const std::string& s) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end == s.c_str() || *end != '\0') throw UsageError{flag + " needs a number, got '" + s + "'"};
  return v;
}

// The smallest image the detectors work on: ORB's 31-pixel patch plus its
// border fits in neither side of a smaller one.
constexpr int kMinImageSide = 64;

cv::Mat ReadImage(const std::string& path) {
  cv::Mat image = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw mavloc::InputError(path, "cannot read the image (missing, unreadable or not an image)");
  if (image.cols < kMinImageSide || image.rows < kMinImageSide)
    throw mavloc::InputError(path, "the image is " + std::to_string(image.cols) + " x " + std::to_string(image.rows) +
                                       " pixels; matching needs at least " + std::to_string(kMinImageSide) + " x " +
                                       std::to_string(kMinImageSide));
  return image;
}

// Area-downscales so that the longer side is at most max_side_px (0: never).
cv::Mat Downscale(const cv::Mat& image, int max_side_px, double* scale) {
  const int side = std::max(image.cols, image.rows);
  *scale = 1;
  if (max_side_px <= 0 || side <= max_side_px) return image;
  *scale = static_cast<double>(max_side_px) / side;
  cv::Mat out;
  cv::resize(image, out, cv::Size(), *scale, *scale, cv::INTER_AREA);
  return out;
}

// Working pixel -> original pixel (pixel centres: x_w = s (x + 0.5) - 0.5).
float ToOriginal(float x, double scale) { return static_cast<float>((x + 0.5) / scale - 0.5); }

std::string Fmt(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

void Draw(const cv::Mat& a, const cv::Mat& b, const mavloc::PairMatchResult& r, const std::string& path) {
  const int w = std::max(a.cols, b.cols);
  cv::Mat canvas(a.rows + b.rows, w, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::Mat ca, cb;
  cv::cvtColor(a, ca, cv::COLOR_GRAY2BGR);
  cv::cvtColor(b, cb, cv::COLOR_GRAY2BGR);
  ca.copyTo(canvas(cv::Rect(0, 0, a.cols, a.rows)));
  cb.copyTo(canvas(cv::Rect(0, a.rows, b.cols, b.rows)));
  for (const auto& m : r.raw)
    cv::line(canvas, cv::Point2f(m.xa, m.ya), cv::Point2f(m.xb, m.yb + a.rows), cv::Scalar(0, 0, 200), 1, cv::LINE_AA);
  for (const auto& m : r.verified) {
    cv::line(canvas, cv::Point2f(m.xa, m.ya), cv::Point2f(m.xb, m.yb + a.rows), cv::Scalar(0, 220, 0), 1, cv::LINE_AA);
    cv::circle(canvas, cv::Point2f(m.xa, m.ya), 3, cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
    cv::circle(canvas, cv::Point2f(m.xb, m.yb + a.rows), 3, cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
  }
  if (!cv::imwrite(path, canvas)) throw mavloc::InputError(path, "cannot write the drawing");
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::vector<std::string> positional;
    std::string out_path, draw_path;
    bool all = false;
    int max_side_px = 1024;
    mavloc::PairMatchOptions options;
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw UsageError{arg + " needs a value"};
        return argv[++i];
      };
      if (arg == "--out") out_path = value();
      else if (arg == "--draw") draw_path = value();
      else if (arg == "--contrast-clip") options.features.contrast_clip = static_cast<float>(ParseNumber(arg, value()));
      else if (arg == "--presmooth") options.features.presmooth_sigma_px = static_cast<float>(ParseNumber(arg, value()));
      else if (arg == "--no-upright") options.features.upright = false;
      else if (arg == "--local-norm") options.features.local_norm_sigma_px = static_cast<float>(ParseNumber(arg, value()));
      else if (arg == "--plain-features") {
        options.features.contrast_clip = 0;
        options.features.presmooth_sigma_px = 0;
        options.features.local_norm_sigma_px = 0;
        options.features.upright = false;
      } else if (arg == "--keypoints") options.features.max_keypoints = static_cast<int>(ParseNumber(arg, value()));
      else if (arg == "--per-view") options.views.max_keypoints_per_view = static_cast<int>(ParseNumber(arg, value()));
      else if (arg == "--tilts") options.views.tilts = ParseList(value());
      else if (arg == "--no-views") options.simulate_views = false;
      else if (arg == "--ratio") options.matcher.ratio = static_cast<float>(ParseNumber(arg, value()));
      else if (arg == "--threshold-px") options.verification.homography_threshold_px = ParseNumber(arg, value());
      else if (arg == "--no-verify") options.verify = false;
      else if (arg == "--all") all = true;
      else if (arg == "--max-side") max_side_px = static_cast<int>(ParseNumber(arg, value()));
      else if (arg == "-h" || arg == "--help") { std::fputs(kUsage, stdout); return 0; }
      else if (!arg.empty() && arg[0] == '-') throw UsageError{"unknown option " + arg};
      else positional.push_back(arg);
    }
    if (positional.size() != 2) throw UsageError{"need exactly two images"};
    if (out_path.empty()) throw UsageError{"--out is required"};
    if (max_side_px < 0) throw UsageError{"--max-side must be >= 0"};
    for (const std::string& why : {options.features.Check(), options.views.Check(), options.matcher.Check(),
                                   options.verification.Check()})
      if (!why.empty()) throw UsageError{why};

    const cv::Mat a = ReadImage(positional[0]);
    const cv::Mat b = ReadImage(positional[1]);
    double scale_a = 1, scale_b = 1;  // working pixels per original pixel
    const cv::Mat wa = Downscale(a, max_side_px, &scale_a);
    const cv::Mat wb = Downscale(b, max_side_px, &scale_b);
    mavloc::PairMatchResult r = mavloc::MatchImagePair(wa, wb, options);
    for (auto* list : {&r.raw, &r.verified})
      for (auto& m : *list) {
        m.xa = ToOriginal(m.xa, scale_a); m.ya = ToOriginal(m.ya, scale_a);
        m.xb = ToOriginal(m.xb, scale_b); m.yb = ToOriginal(m.yb, scale_b);
      }

    std::vector<std::string> header = {"xa", "ya", "xb", "yb", "score"};
    if (all) header.push_back("verified");
    mavloc::CsvWriter csv(out_path, header);
    if (all) {
      size_t v = 0;
      for (const auto& m : r.raw) {
        const bool kept = v < r.verified.size() && r.verified[v].xa == m.xa && r.verified[v].ya == m.ya &&
                          r.verified[v].xb == m.xb && r.verified[v].yb == m.yb;
        if (kept) ++v;
        csv.Row({Fmt(m.xa, 2), Fmt(m.ya, 2), Fmt(m.xb, 2), Fmt(m.yb, 2), Fmt(m.score, 4), kept ? "1" : "0"});
      }
    } else {
      for (const auto& m : r.verified)
        csv.Row({Fmt(m.xa, 2), Fmt(m.ya, 2), Fmt(m.xb, 2), Fmt(m.yb, 2), Fmt(m.score, 4)});
    }
    csv.Close();
    if (!draw_path.empty()) Draw(a, b, r, draw_path);
    std::fprintf(stderr,
                 "mavloc-match: %d query features (%.1f ms), %d database features in %d views (%.1f ms), "
                 "%zu raw matches (%.1f ms), %zu verified (%.1f ms, %s)\n",
                 r.query_features, r.query_features_ms, r.database_features, r.views, r.database_features_ms,
                 r.raw.size(), r.match_ms, r.verified.size(), r.verify_ms,
                 options.verify ? mavloc::VerifyStatusName(r.verify_report.status) : "off");
    return 0;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "mavloc-match: %s\n%s", e.message.c_str(), kUsage);
    return 2;
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-match: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-match: %s\n", e.what());
    return 1;
  }
}
