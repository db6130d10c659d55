// Tests of the feature extractor and its kernels (common/features): each
// kernel against a direct reference on seeded random images (FAST against a
// brute-force corner test, the separable blur against a 2D convolution,
// resize and remap against bilinear sampling in double precision, CLAHE
// against a direct histogram equalisation and its invariants), the
// comparison pattern's properties, descriptor repeatability under the known
// homographies of the Oxford photographs, and no allocation per call.
// Replay a failure with MAVLOC_TEST_SEED=<seed>.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <random>
#include <stdexcept>
#include <set>
#include <tuple>
#include <array>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "common/features/fast.h"
#include "common/features/features.h"
#include "common/features/image_ops.h"
#include "common/features/orb.h"
#include "common/random.h"
#include "runtime/image_decoder.h"
#include "tests/support/alloc_counter.h"
#include "tests/test_image.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

using testing::TestSeed;

const std::string kOxford = std::string(MAVLOC_TEST_DATA_DIR) + "/oxford/";

// A grey photograph decoded by the runtime's own decoder (the photographs are
// grey PNGs; OpenCV's imgcodecs is not among the runtime's libraries, so this
// test runs on the cross-built runtime too). Empty if unreadable.
cv::Mat ReadGrayPhoto(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ImageDecoder decoder;
  ImageSize size;
  const char* why = nullptr;
  if (!decoder.ReadSize(bytes.data(), bytes.size(), &size, &why)) return cv::Mat();
  cv::Mat image(size.height, size.width, CV_8U);
  if (!decoder.DecodeGray(bytes.data(), bytes.size(), image.data, image.cols, image.rows, image.step, &why))
    return cv::Mat();
  return image;
}

// Noise with structure: blurred uniform noise plus random rectangles.
cv::Mat RandomImage(std::mt19937_64& rng, int w, int h) {
  cv::Mat img(h, w, CV_8UC1);
  std::uniform_int_distribution<int> u(0, 255);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.at<uint8_t>(y, x) = static_cast<uint8_t>(u(rng));
  cv::GaussianBlur(img, img, cv::Size(3, 3), 0.8);
  for (int k = 0; k < 12; ++k) {
    const int x0 = u(rng) % w, y0 = u(rng) % h;
    cv::rectangle(img, cv::Rect(x0, y0, 1 + u(rng) % (w / 3 + 1), 1 + u(rng) % (h / 3 + 1)), cv::Scalar(u(rng)), cv::FILLED);
  }
  return img;
}

// ---- FAST ---------------------------------------------------------------------------

// The largest t >= threshold at which 9 contiguous circle pixels are all
// brighter than the centre by more than t (or all darker), by trying every t.
int BruteForceFastScore(const cv::Mat& img, int x, int y, int threshold) {
  const int c = img.at<uint8_t>(y, x);
  int best = 0;
  for (int t = threshold; t < 255; ++t) {
    bool corner = false;
    for (int start = 0; start < 16 && !corner; ++start)
      for (int sign : {1, -1}) {
        bool all = true;
        for (int k = 0; k < 9 && all; ++k) {
          const int* o = kFastCircle[(start + k) % 16];
          all = sign * (img.at<uint8_t>(y + o[1], x + o[0]) - c) > t;
        }
        if (all) corner = true;
      }
    if (!corner) break;
    best = t;
  }
  return best;
}

TEST(Fast, ScoresAndSuppressionMatchABruteForceReference) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  for (int round = 0; round < 3; ++round) {
    const int w = 60 + static_cast<int>(rng() % 40), h = 50 + static_cast<int>(rng() % 30);
    const cv::Mat img = RandomImage(rng, w, h);
    const int threshold = 5 + static_cast<int>(rng() % 30), border = 3 + static_cast<int>(rng() % 5);
    cv::Mat reference(h, w, CV_32SC1, cv::Scalar(0));
    int corners = 0;
    for (int y = 3; y < h - 3; ++y)
      for (int x = 3; x < w - 3; ++x) {
        reference.at<int>(y, x) = BruteForceFastScore(img, x, y, threshold);
        ASSERT_EQ(FastScore(img, x, y, threshold), reference.at<int>(y, x)) << x << "," << y;
        corners += reference.at<int>(y, x) > 0;
      }
    ASSERT_GT(corners, 20);
    // Non-maximum suppression: a corner survives when no earlier neighbour
    // (in scan order) is stronger and no later one as strong.
    std::vector<std::pair<int, int>> expected;
    for (int y = border; y < h - border; ++y)
      for (int x = border; x < w - border; ++x) {
        const int v = reference.at<int>(y, x);
        if (v == 0) continue;
        bool keep = true;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            if (dx == 0 && dy == 0) continue;
            const int n = reference.at<int>(y + dy, x + dx);
            const bool later = dy > 0 || (dy == 0 && dx > 0);
            if (later ? n >= v : n > v) keep = false;
          }
        if (keep) expected.emplace_back(x, y);
      }
    FastDetector fast(w, h);
    std::vector<Corner> out;
    out.reserve(static_cast<size_t>(w * h));
    fast.Detect(img, threshold, border, &out);
    ASSERT_EQ(out.size(), expected.size());
    for (size_t i = 0; i < out.size(); ++i) {
      EXPECT_EQ(out[i].x, expected[i].first);
      EXPECT_EQ(out[i].y, expected[i].second);
      EXPECT_EQ(out[i].score, reference.at<int>(out[i].y, out[i].x));
    }
  }
}

// ---- blur, resize, remap --------------------------------------------------------------

TEST(ImageOps, SeparableBlurEqualsTheDirectConvolution) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  for (Border border : {Border::kReplicate, Border::kReflect, Border::kReflect101}) {
    const int w = 20 + static_cast<int>(rng() % 30), h = 15 + static_cast<int>(rng() % 30);
    const double sigma = 0.5 + std::uniform_real_distribution<double>(0, 2.5)(rng);
    const cv::Mat img = RandomImage(rng, w, h);
    cv::Mat as_float;
    img.convertTo(as_float, CV_32F);
    GaussianBlur blur(sigma, 0, border);
    cv::Mat out8, out32;
    blur.Apply(img, &out8);
    blur.Apply(as_float, &out32);
    const int r = GaussianRadius(sigma);
    std::vector<float> k(static_cast<size_t>(2 * r + 1));
    GaussianKernel(sigma, r, k.data());
    double sum_k = 0;
    for (float v : k) sum_k += v;
    EXPECT_NEAR(sum_k, 1.0, 1e-6);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        double s = 0;
        for (int j = -r; j <= r; ++j)
          for (int i = -r; i <= r; ++i)
            s += k[static_cast<size_t>(j + r)] * k[static_cast<size_t>(i + r)] *
                 img.at<uint8_t>(BorderIndex(y + j, h, border), BorderIndex(x + i, w, border));
        ASSERT_NEAR(out32.at<float>(y, x), s, 1e-3) << x << "," << y;
        ASSERT_NEAR(out8.at<uint8_t>(y, x), s, 0.5 + 1e-3) << x << "," << y;
      }
  }
}

TEST(ImageOps, ScharrGradientsEqualTheDirectStencil) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const cv::Mat img = RandomImage(rng, 37, 23);
  cv::Mat gx, gy;
  ScharrGradients(img, &gx, &gy);
  const int kx[3][3] = {{-3, 0, 3}, {-10, 0, 10}, {-3, 0, 3}};
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      int dx = 0, dy = 0;
      for (int v = -1; v <= 1; ++v)
        for (int u = -1; u <= 1; ++u) {
          const int p = img.at<uint8_t>(BorderIndex(y + v, img.rows, Border::kReflect101),
                                        BorderIndex(x + u, img.cols, Border::kReflect101));
          dx += kx[v + 1][u + 1] * p;
          dy += kx[u + 1][v + 1] * p;
        }
      ASSERT_EQ(gx.at<int16_t>(y, x), dx) << x << "," << y;
      ASSERT_EQ(gy.at<int16_t>(y, x), dy) << x << "," << y;
    }
}

double Bilinear(const cv::Mat& img, double x, double y) {
  const int x0 = std::min(static_cast<int>(std::floor(x)), img.cols - 2), y0 = std::min(static_cast<int>(std::floor(y)), img.rows - 2);
  const double ax = x - x0, ay = y - y0;
  auto p = [&](int u, int v) { return static_cast<double>(img.at<uint8_t>(v, u)); };
  return (1 - ay) * ((1 - ax) * p(x0, y0) + ax * p(x0 + 1, y0)) + ay * ((1 - ax) * p(x0, y0 + 1) + ax * p(x0 + 1, y0 + 1));
}

TEST(ImageOps, ResizeAndRemapEqualBilinearSampling) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const int w = 80, h = 60;
  const cv::Mat img = RandomImage(rng, w, h);
  cv::Mat small(50, 67, CV_8UC1);
  BilinearTaps columns, rows;
  ResizeBilinear(img, &small, &columns, &rows);
  for (int y = 0; y < small.rows; ++y)
    for (int x = 0; x < small.cols; ++x) {
      const double sx = std::clamp((x + 0.5) * w / small.cols - 0.5, 0.0, w - 1.0);
      const double sy = std::clamp((y + 0.5) * h / small.rows - 0.5, 0.0, h - 1.0);
      ASSERT_NEAR(small.at<uint8_t>(y, x), Bilinear(img, sx, sy), 0.5 + 1e-3) << x << "," << y;
    }
  // A random smooth warp, partly outside the source.
  cv::Mat map_x(45, 70, CV_32FC1), map_y(45, 70, CV_32FC1);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  const double a = u(rng), b = u(rng), c = u(rng);
  for (int y = 0; y < map_x.rows; ++y)
    for (int x = 0; x < map_x.cols; ++x) {
      map_x.at<float>(y, x) = static_cast<float>(x * (1.1 + a) + 3 * std::sin(y * 0.2 + b) - 4);
      map_y.at<float>(y, x) = static_cast<float>(y * (1.2 + c) + 2 * std::cos(x * 0.15) - 3);
    }
  const RemapTable table(map_x, map_y, w, h);
  cv::Mat out;
  table.Apply(img, &out, 7);
  int inside = 0;
  for (int y = 0; y < out.rows; ++y)
    for (int x = 0; x < out.cols; ++x) {
      const double sx = map_x.at<float>(y, x), sy = map_y.at<float>(y, x);
      if (sx < 0 || sy < 0 || sx > w - 1 || sy > h - 1) {
        ASSERT_EQ(out.at<uint8_t>(y, x), 7) << x << "," << y;
        continue;
      }
      ++inside;
      // Weights in 1/1024: at most half a grey level of rounding plus 255 x 2/1024.
      ASSERT_NEAR(out.at<uint8_t>(y, x), Bilinear(img, sx, sy), 1.0) << x << "," << y;
    }
  EXPECT_GT(inside, out.rows * out.cols / 2);
  EXPECT_LT(inside, out.rows * out.cols);
}

// ---- CLAHE --------------------------------------------------------------------------

TEST(ImageOps, ClaheWithoutClippingOnOneTileIsHistogramEqualisation) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const cv::Mat img = RandomImage(rng, 40, 30);
  Clahe clahe(256.0f, 64);  // one tile (40 / 64 rounds to 1), limit = the area: nothing clipped
  cv::Mat out;
  clahe.Apply(img, &out);
  std::vector<int> cdf(256, 0);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) ++cdf[img.at<uint8_t>(y, x)];
  for (int i = 1; i < 256; ++i) cdf[static_cast<size_t>(i)] += cdf[static_cast<size_t>(i - 1)];
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      ASSERT_EQ(out.at<uint8_t>(y, x), std::lround(cdf[img.at<uint8_t>(y, x)] * 255.0 / img.total())) << x << "," << y;
}

TEST(ImageOps, ClaheInvariants) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  Clahe clahe(4.0f, 16);
  cv::Mat out;
  // A constant image stays constant (every tile maps alike).
  clahe.Apply(cv::Mat(48, 64, CV_8UC1, cv::Scalar(90)), &out);
  double lo, hi;
  cv::minMaxLoc(out, &lo, &hi);
  EXPECT_EQ(lo, hi);
  // At each pixel the mapping is monotone in the grey level: raising one
  // pixel of an image cannot lower its output (its own tiles' mappings
  // only gain mass at or above its old value).
  const cv::Mat img = RandomImage(rng, 64, 48);
  clahe.Apply(img, &out);
  // (Within one grey level: the clipped excess is spread over the bins by
  // a rule that shifts by one count when the excess does.)
  for (int k = 0; k < 200; ++k) {
    const int x = static_cast<int>(rng() % 64), y = static_cast<int>(rng() % 48);
    cv::Mat raised = img.clone();
    raised.at<uint8_t>(y, x) = static_cast<uint8_t>(std::min(255, img.at<uint8_t>(y, x) + 1 + static_cast<int>(rng() % 40)));
    cv::Mat out2;
    clahe.Apply(raised, &out2);
    ASSERT_GE(out2.at<uint8_t>(y, x) + 1, out.at<uint8_t>(y, x)) << x << "," << y;
  }
  // Clipping limits the contrast gain: with clip c the mapping's slope is
  // at most about c (plus the redistributed excess), so a low-contrast
  // ramp gains far less than plain equalisation gives it.
  cv::Mat ramp(64, 64, CV_8UC1);
  for (int y = 0; y < 64; ++y)
    for (int x = 0; x < 64; ++x) ramp.at<uint8_t>(y, x) = static_cast<uint8_t>(100 + x / 8);
  Clahe plain(256.0f, 64), clipped(2.0f, 64);
  cv::Mat a, b;
  plain.Apply(ramp, &a);
  clipped.Apply(ramp, &b);
  double alo, ahi, blo, bhi;
  cv::minMaxLoc(a, &alo, &ahi);
  cv::minMaxLoc(b, &blo, &bhi);
  EXPECT_GT(ahi - alo, 150);
  EXPECT_LT(bhi - blo, 2.0 * 8 * 3);
}

// ---- the descriptor --------------------------------------------------------------------

// The shipped pattern: distinct pairs of distinct points within 13 px of
// the centre (room to steer), each bit close to an even split and the bits
// far less correlated than those of pairs drawn from a Gaussian, measured
// on images it was not learned from (synthetic textures, tests/test_image.h).
TEST(Brief, PatternIsInsideThePatchBalancedAndFixed) {
  const auto& pattern = BriefPattern();
  std::set<std::tuple<int, int, int, int>> seen;
  for (const BriefPair& q : pattern) {
    EXPECT_LE(q.x1 * q.x1 + q.y1 * q.y1, 13 * 13);
    EXPECT_LE(q.x2 * q.x2 + q.y2 * q.y2, 13 * 13);
    EXPECT_FALSE(q.x1 == q.x2 && q.y1 == q.y2);
    EXPECT_TRUE(seen.insert({q.x1, q.y1, q.x2, q.y2}).second);
  }
  // Bits of the pattern and of a Gaussian one over the keypoints of synthetic photographs.
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = 800;
  FeatureExtractor extractor(fo);
  FeatureSet features(800);
  uint64_t rng = TestSeed();
  std::array<BriefPair, kBriefPairs> gaussian{};
  for (BriefPair& q : gaussian) {
    auto point = [&](int8_t* x, int8_t* y) {
      for (;;) {
        const long px = std::lround(31.0 / 5.0 * RandomGaussian(rng)), py = std::lround(31.0 / 5.0 * RandomGaussian(rng));
        if (px * px + py * py > 13 * 13) continue;
        *x = static_cast<int8_t>(px);
        *y = static_cast<int8_t>(py);
        return;
      }
    };
    do {
      point(&q.x1, &q.y1);
      point(&q.x2, &q.y2);
    } while (q.x1 == q.x2 && q.y1 == q.y2);
  }
  auto statistics = [&](const std::array<BriefPair, kBriefPairs>& p, double* bias, double* correlation) {
    std::vector<std::array<uint8_t, kBriefPairs>> bits;
    for (int image = 0; image < 4; ++image) {
      extractor.Extract(testing::SyntheticPhoto(640, 360, 100 + image), cv::Mat(), &features);
      for (int k = 0; k < features.size(); ++k) {
        const Keypoint& kp = features.keypoints()[k];
        const cv::Mat& level = extractor.DescriptorImage(kp);
        const cv::Point c = extractor.DescriptorPixel(kp);
        std::array<uint8_t, kBriefPairs> b{};
        for (int i = 0; i < kBriefPairs; ++i) {
          const BriefPair& q = p[static_cast<size_t>(i)];
          b[static_cast<size_t>(i)] = level.at<uint8_t>(c.y + q.y1, c.x + q.x1) < level.at<uint8_t>(c.y + q.y2, c.x + q.x2);
        }
        bits.push_back(b);
      }
    }
    const double n = static_cast<double>(bits.size());
    std::vector<double> mean(kBriefPairs, 0);
    for (const auto& b : bits)
      for (int i = 0; i < kBriefPairs; ++i) mean[static_cast<size_t>(i)] += b[static_cast<size_t>(i)] / n;
    *bias = 0;
    *correlation = 0;
    long pairs = 0;
    for (int i = 0; i < kBriefPairs; ++i) {
      const double pi = mean[static_cast<size_t>(i)];
      *bias += std::abs(pi - 0.5) / kBriefPairs;
      for (int j = 0; j < i; j += 7, ++pairs) {  // every 7th pair of bits is plenty
        const double pj = mean[static_cast<size_t>(j)];
        double both = 0;
        for (const auto& b : bits) both += (b[static_cast<size_t>(i)] & b[static_cast<size_t>(j)]) / n;
        const double var = pi * (1 - pi) * pj * (1 - pj);
        *correlation += var > 0 ? std::abs(both - pi * pj) / std::sqrt(var) : 1.0;
      }
    }
    *correlation /= static_cast<double>(pairs);
  };
  double bias = 0, correlation = 0, g_bias = 0, g_correlation = 0;
  statistics(pattern, &bias, &correlation);
  statistics(gaussian, &g_bias, &g_correlation);
  SCOPED_TRACE(::testing::Message() << "learned: bias " << bias << " correlation " << correlation << "; Gaussian: bias "
                                    << g_bias << " correlation " << g_correlation);
  EXPECT_LT(bias, 0.05);
  EXPECT_LT(correlation, 0.8 * g_correlation);
  // The pattern is part of the tile format: a change must come with a new
  // tile schema version (schemas/tile.fbs), and this value with it.
  constexpr uint64_t kPatternHashOfSchemaVersion4 = 0x8460b302f415f7e7ull;
  EXPECT_EQ(BriefPatternHash(), kPatternHashOfSchemaVersion4);
}

std::vector<float> ReadHomography(const std::string& path) {
  std::ifstream in(path);
  std::vector<float> h(9);
  for (float& v : h) in >> v;
  return h;
}

cv::Matx33d ToMatx(const std::vector<float>& h) {
  cv::Matx33d m;
  for (int i = 0; i < 9; ++i) m.val[i] = h[static_cast<size_t>(i)];
  return m;
}

cv::Point2d Map(const cv::Matx33d& h, double x, double y) {
  const cv::Vec3d p = h * cv::Vec3d(x, y, 1);
  return {p[0] / p[2], p[1] / p[2]};
}

int Hamming(const uint8_t* a, const uint8_t* b) {
  int d = 0;
  for (int i = 0; i < kBriefBytes; ++i) d += __builtin_popcount(static_cast<unsigned>(a[i] ^ b[i]));
  return d;
}

// Mutual nearest neighbours by Hamming distance: (index in a, index in b).
std::vector<std::pair<int, int>> MutualMatches(const FeatureSet& a, const FeatureSet& b) {
  auto nearest = [](const FeatureSet& from, const FeatureSet& to, int i) {
    int best = -1, best_d = 1 << 30;
    for (int j = 0; j < to.size(); ++j) {
      const int d = Hamming(from.descriptor(i), to.descriptor(j));
      if (d < best_d) {
        best_d = d;
        best = j;
      }
    }
    return best;
  };
  std::vector<std::pair<int, int>> out;
  for (int i = 0; i < a.size(); ++i) {
    const int j = nearest(a, b, i);
    if (j >= 0 && nearest(b, a, j) == i) out.emplace_back(i, j);
  }
  return out;
}

// The boat sequence (zoom and rotation, known homographies): keypoints of
// img1 reappear in img3 / img4 where the homography puts them, and the
// descriptors of img3 / img4 steered along img1's x axis through the
// homography match img1's upright ones at those places. Measured (default
// tile features, 1000 keypoints): img3 512 of 991 repeated, 277 of 399
// mutual matches correct; img4 270 of 1000, 103 of 330 (the comparison
// pattern was learned from these photographs among others, without their
// homographies: common/features/orb.h).
TEST(Features, RepeatableAndMatchingUnderKnownHomographies) {
  const cv::Mat reference = ReadGrayPhoto(kOxford + "boat/img1.png");
  ASSERT_FALSE(reference.empty());
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = 1000;
  FeatureExtractor fx(fo, reference.cols, reference.rows);
  FeatureSet ref(1000), view(1000);
  ASSERT_GT(fx.Extract(reference, cv::Mat(), &ref), 800);
  for (int n : {3, 4}) {
    SCOPED_TRACE("img" + std::to_string(n));
    const cv::Mat image = ReadGrayPhoto(kOxford + "boat/img" + std::to_string(n) + ".png");
    const cv::Matx33d h = ToMatx(ReadHomography(kOxford + "boat/H1to" + std::to_string(n) + "p"));
    ASSERT_GT(fx.Extract(image, cv::Mat(), &view, &h), 800);
    // Repeatability: reference keypoints that land inside the view and
    // find a view keypoint within 3 px (the view's own scale) there.
    int visible = 0, repeated = 0;
    for (int i = 0; i < ref.size(); ++i) {
      const cv::Point2d p = Map(h, ref.keypoints()[i].x, ref.keypoints()[i].y);
      if (p.x < 20 || p.y < 20 || p.x > image.cols - 20 || p.y > image.rows - 20) continue;
      ++visible;
      for (int j = 0; j < view.size(); ++j)
        if (std::hypot(view.keypoints()[j].x - p.x, view.keypoints()[j].y - p.y) < 3.0) {
          ++repeated;
          break;
        }
    }
    const auto matches = MutualMatches(view, ref);
    int correct = 0;
    for (const auto& [i, j] : matches) {
      const cv::Point2d p = Map(h, ref.keypoints()[j].x, ref.keypoints()[j].y);
      correct += std::hypot(view.keypoints()[i].x - p.x, view.keypoints()[i].y - p.y) < 3.0;
    }
    std::printf("boat img1 -> img%d: repeatability %d / %d, correct mutual matches %d / %zu\n", n, repeated, visible,
                correct, matches.size());
    // img4 is the harder pair (a stronger zoom): lower bounds there.
    ASSERT_GT(visible, 300);
    EXPECT_GT(repeated, n == 3 ? visible / 3 : visible / 5);
    EXPECT_GT(correct, n == 3 ? 150 : 60);
    EXPECT_GT(correct, static_cast<int>(matches.size()) / (n == 3 ? 2 : 4));
  }
}

cv::Mat ReadHalfSizeGray(const std::string& path) {
  const cv::Mat full = ReadGrayPhoto(path);
  cv::Mat half;
  if (!full.empty()) cv::resize(full, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  return half;
}

// Upright descriptors steered through a known homography: every keypoint of
// the rotated view carries the direction of the reference x axis (the
// rotation angle), and the descriptors then match the reference's upright
// ones; a view without a homography gets angle 0.
TEST(Features, UprightDescriptorsFollowTheReferenceAxis) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const cv::Mat reference = ReadHalfSizeGray(kOxford + "boat/img1.png");
  ASSERT_FALSE(reference.empty());
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = 800;
  FeatureExtractor fx(fo, reference.cols, reference.rows);
  FeatureSet kr(800), kv(800);
  fx.Extract(reference, cv::Mat(), &kr);
  ASSERT_GT(kr.size(), 200);
  for (int i = 0; i < kr.size(); ++i) ASSERT_EQ(kr.keypoints()[i].angle_deg, 0.0f);
  for (int round = 0; round < 3; ++round) {
    const double angle_deg = std::uniform_real_distribution<double>(-60, 60)(rng);
    const cv::Mat a = cv::getRotationMatrix2D(cv::Point2f(reference.cols * 0.5f, reference.rows * 0.5f), angle_deg, 1.0);
    cv::Matx33d view_from_reference = cv::Matx33d::eye();
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 3; ++c) view_from_reference(r, c) = a.at<double>(r, c);
    cv::Mat view;
    cv::warpAffine(reference, view, a, reference.size());
    cv::Mat mask(view.size(), CV_8U, cv::Scalar(0));
    cv::warpAffine(cv::Mat(reference.size(), CV_8U, cv::Scalar(255)), mask, a, reference.size());
    cv::erode(mask, mask, cv::Mat(), cv::Point(-1, -1), 20);
    fx.Extract(view, mask, &kv, &view_from_reference);
    ASSERT_GT(kv.size(), 200);
    // The image x axis turned by the rotation, as a keypoint angle
    // (degrees, clockwise on screen since y points down, in [0, 360)).
    double expected = std::atan2(view_from_reference(1, 0), view_from_reference(0, 0)) * 180.0 / CV_PI;
    if (expected < 0) expected += 360;
    for (int i = 0; i < kv.size(); ++i) {
      const double diff = std::abs(std::remainder(kv.keypoints()[i].angle_deg - expected, 360.0));
      ASSERT_LT(diff, 1e-3) << "keypoint angle " << kv.keypoints()[i].angle_deg << " vs " << expected;
    }
    const auto m = MutualMatches(kv, kr);
    int correct = 0;
    for (const auto& [i, j] : m) {
      const cv::Point2d q = Map(view_from_reference, kr.keypoints()[j].x, kr.keypoints()[j].y);
      correct += std::hypot(q.x - kv.keypoints()[i].x, q.y - kv.keypoints()[i].y) < 3 ? 1 : 0;
    }
    std::printf("rotation %.1f deg: %zu mutual matches, %d correct\n", angle_deg, m.size(), correct);
    EXPECT_GT(correct, 100);
    EXPECT_GT(correct, static_cast<int>(m.size()) / 2);
  }
  fo.contrast_clip = -1;
  EXPECT_FALSE(fo.Check().empty());
}

// A change of light as a smooth gain and offset over the image (a shadow
// edge softened, the sun on one side): with local contrast normalisation the
// same points are found and described alike, many more than without it.
TEST(Features, LocalNormalisationUndoesASmoothChangeOfLight) {
  const cv::Mat reference = ReadHalfSizeGray(kOxford + "boat/img1.png");
  ASSERT_FALSE(reference.empty());
  cv::Mat relit(reference.size(), CV_8U);
  for (int y = 0; y < reference.rows; ++y)
    for (int x = 0; x < reference.cols; ++x) {
      const double u = static_cast<double>(x) / reference.cols, v = static_cast<double>(y) / reference.rows;
      const double gain = 0.35 + 0.65 * u;        // dark on the left
      const double offset = 60.0 * v * (1.0 - u);  // hazy at the bottom left
      relit.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(gain * reference.at<uint8_t>(y, x) + offset);
    }
  auto count_correct = [&](const FeatureOptions& fo) {
    FeatureExtractor fx(fo, reference.cols, reference.rows);
    FeatureSet ka(fo.max_keypoints), kb(fo.max_keypoints);
    fx.Extract(reference, cv::Mat(), &ka);
    fx.Extract(relit, cv::Mat(), &kb);
    int correct = 0;
    for (const auto& [i, j] : MutualMatches(kb, ka))
      correct += std::hypot(kb.keypoints()[i].x - ka.keypoints()[j].x, kb.keypoints()[i].y - ka.keypoints()[j].y) < 2 ? 1 : 0;
    return correct;
  };
  FeatureOptions base;
  base.max_keypoints = 800;
  base.upright = true;
  FeatureOptions normalised = base;
  normalised.local_norm_sigma_px = 8;
  const int without = count_correct(base), with = count_correct(normalised);
  std::printf("relit pair: %d correct matches without local normalisation, %d with\n", without, with);
  EXPECT_GT(with, 550);
  EXPECT_GT(static_cast<double>(with), 1.2 * without);
  normalised.local_norm_floor = 0;
  EXPECT_FALSE(normalised.Check().empty());
}

// Every keypoint lies inside its level's border, inside the mask, with a
// level's scale; the same image gives the same features; and after the first
// call nothing is allocated.
TEST(Features, KeypointsRespectBordersMaskAndBudgetWithoutAllocating) {
  const uint64_t seed = TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const cv::Mat image = RandomImage(rng, 320, 240);
  cv::Mat mask(image.size(), CV_8UC1, cv::Scalar(255));
  mask(cv::Rect(0, 0, 160, 240)).setTo(0);
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = 400;
  FeatureExtractor fx(fo, image.cols, image.rows);
  FeatureSet a(500), b(500);
  fx.Extract(image, mask, &a);
  ASSERT_GT(a.size(), 100);
  EXPECT_LE(a.size(), 400);
  for (int i = 0; i < a.size(); ++i) {
    const Keypoint& k = a.keypoints()[i];
    const float s = std::pow(fo.scale_factor, k.octave);
    EXPECT_GE(k.x, 160 - 1) << i;
    EXPECT_GE(k.x, fo.edge_threshold_px * s - s) << i;
    EXPECT_GE(k.y, fo.edge_threshold_px * s - s) << i;
    EXPECT_LE(k.x, image.cols - fo.edge_threshold_px * s + s) << i;
    EXPECT_LE(k.y, image.rows - fo.edge_threshold_px * s + s) << i;
    EXPECT_NEAR(k.size_px, 31 * s, 0.05 * 31 * s) << i;
    EXPECT_EQ(k.angle_deg, 0.0f);
  }
  const bool counting = alloc_counter::Available();
  if (counting) alloc_counter::Start();
  for (int k = 0; k < 3; ++k) fx.Extract(image, mask, &b);
  if (counting) {
    EXPECT_EQ(alloc_counter::Stop(), 0);
  }
  ASSERT_EQ(a.size(), b.size());
  for (int i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a.keypoints()[i].x, b.keypoints()[i].x);
    EXPECT_EQ(std::memcmp(a.descriptor(i), b.descriptor(i), kDescriptorStrideBytes), 0);
  }
}

TEST(Features, BudgetAndOptionsChecked) {
  const cv::Mat image = testing::SyntheticPhoto(425, 340);
  FeatureOptions fo;
  fo.max_keypoints = 300;
  FeatureExtractor fx(fo);
  FeatureSet fs(250);  // smaller than the budget: capped by the capacity
  EXPECT_EQ(fx.Extract(image, cv::Mat(), &fs), 250);
  FeatureSet big(1000);
  EXPECT_LE(fx.Extract(image, cv::Mat(), &big), 300);
  EXPECT_GT(big.size(), 250);
  fo.max_keypoints = 0;
  EXPECT_FALSE(fo.Check().empty());
  EXPECT_THROW(FeatureExtractor{fo}, std::invalid_argument);
}

}  // namespace
}  // namespace mavloc
