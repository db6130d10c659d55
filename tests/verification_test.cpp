// Tests of match verification (runtime/verification) on repetitive
// facades: a window grid whose wrong-period matches must go, and a rendered
// grid with a copy shifted by one window, through the whole pair matcher.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <opencv2/imgproc.hpp>

#include "runtime/verification.h"
#include "tests/homography_checks.h"
#include "tests/test_util.h"
#include "tools/cli/match_pair.h"

namespace mavloc {
namespace {

using testing::CountCorrect;
using testing::ToCv;

constexpr uint64_t kSeed = 20261213;


// A window grid: true matches x -> H x, matches to the window one period
// over (what a repetitive facade gives), and random outliers. Verification
// must keep the true ones and drop the wrong-period ones.
TEST(Verification, RemovesWrongPeriodMatchesOfAWindowGrid) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0, 1);
  std::normal_distribution<double> noise(0, 0.7);
  for (int trial = 0; trial < 10; ++trial) {
    // Oblique homography of a 640 x 360 facade image.
    Eigen::Matrix3d h;
    h << 0.8 + 0.2 * u01(rng), 0.05 * u01(rng), 40 * u01(rng), 0.02 * u01(rng), 0.9 + 0.1 * u01(rng),
        20 * u01(rng), (0.3 + 0.4 * u01(rng)) * 1e-3, 1e-4 * u01(rng), 1;
    const double period_x = 60, period_y = 70;  // window spacing, pixels in B
    std::vector<PointMatch> m;
    std::vector<int> truth;  // 1 correct, 0 wrong period, -1 random
    // Points on window corners (4 per window, the repeated structure).
    for (int row = 0; row < 5; ++row)
      for (int col = 0; col < 10; ++col)
        for (int corner = 0; corner < 4; ++corner) {
          const double xb = 20 + col * period_x + (corner & 1) * 30 + noise(rng);
          const double yb = 20 + row * period_y + (corner >> 1) * 40 + noise(rng);
          double sx = 0, sy = 0;
          const double r = u01(rng);
          int kind = 1;
          if (r < 0.3) { sx = (u01(rng) < 0.5 ? -1 : 1) * period_x; kind = 0; }      // one window left/right
          else if (r < 0.4) { sy = (u01(rng) < 0.5 ? -1 : 1) * period_y; kind = 0; } // one floor up/down
          const Eigen::Vector3d pa = h * Eigen::Vector3d(xb + sx, yb + sy, 1);
          m.push_back(PointMatch{static_cast<float>(pa.x() / pa.z() + noise(rng)),
                                 static_cast<float>(pa.y() / pa.z() + noise(rng)), static_cast<float>(xb),
                                 static_cast<float>(yb)});
          truth.push_back(kind);
        }
    for (int i = 0; i < 40; ++i) {
      m.push_back(PointMatch{static_cast<float>(640 * u01(rng)), static_cast<float>(360 * u01(rng)),
                             static_cast<float>(640 * u01(rng)), static_cast<float>(360 * u01(rng))});
      truth.push_back(-1);
    }
    // Matcher output order is by query: shuffle so order carries no hint.
    std::vector<size_t> order(m.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::shuffle(order.begin(), order.end(), rng);
    std::vector<PointMatch> shuffled;
    std::vector<int> shuffled_truth;
    for (size_t i : order) { shuffled.push_back(m[i]); shuffled_truth.push_back(truth[i]); }

    // Here the matches are in a_from_b direction: A = H(B). Verify(A, B).
    Verifier verifier(VerificationOptions{});
    std::vector<uint8_t> keep(shuffled.size());
    const VerifyReport rep = verifier.Verify(shuffled.data(), static_cast<int>(shuffled.size()), keep.data());
    ASSERT_EQ(rep.status, VerifyStatus::kOk) << "trial " << trial;
    int kept_true = 0, kept_wrong = 0, n_true = 0;
    for (size_t i = 0; i < keep.size(); ++i) {
      n_true += shuffled_truth[i] == 1;
      if (!keep[i]) continue;
      if (shuffled_truth[i] == 1) ++kept_true;
      else ++kept_wrong;
    }
    EXPECT_EQ(kept_wrong, 0) << "trial " << trial;
    EXPECT_GE(kept_true, 0.9 * n_true) << "trial " << trial;
  }
}

// Rendered window grid, the same facade warped by a known homography, plus a
// distractor: a copy of the grid shifted by one window. Every match the
// full pipeline keeps must follow the true homography.
TEST(Verification, RenderedWindowGridWithShiftedDistractor) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_int_distribution<int> grey(60, 200);
  // Facade: identical windows (the repetition) on a wall with unique stains
  // (the only thing that tells the periods apart).
  cv::Mat facade(360, 640, CV_8U, cv::Scalar(150));
  cv::randn(facade, 150, 6);
  for (int i = 0; i < 60; ++i)
    cv::circle(facade, cv::Point(rng() % 640, rng() % 360), 3 + static_cast<int>(rng() % 8), cv::Scalar(grey(rng)),
               -1, cv::LINE_AA);
  for (int row = 0; row < 4; ++row)
    for (int col = 0; col < 8; ++col) {
      const cv::Rect w(30 + col * 76, 30 + row * 82, 40, 50);
      cv::rectangle(facade, w, cv::Scalar(40), -1);
      cv::rectangle(facade, w, cv::Scalar(230), 3);
      cv::line(facade, {w.x + 20, w.y}, {w.x + 20, w.y + 50}, cv::Scalar(230), 2);
      cv::line(facade, {w.x, w.y + 25}, {w.x + 40, w.y + 25}, cv::Scalar(230), 2);
    }
  cv::GaussianBlur(facade, facade, cv::Size(0, 0), 0.8);
  Eigen::Matrix3d a_from_b;
  a_from_b << 0.75, 0.04, 60, -0.05, 0.85, 30, -4e-4, 0, 1;
  cv::Mat query;
  cv::warpPerspective(facade, query, ToCv(a_from_b), facade.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                      cv::Scalar(150));
  // Distractor: the right part of the database image is the facade shifted
  // by one window (76 px), so half of the windows have a twin one period over.
  cv::Mat database = facade.clone();
  facade(cv::Rect(0, 0, 320 - 76, 360)).copyTo(database(cv::Rect(320 + 76, 0, 320 - 76, 360)));

  const PairMatchResult r = MatchImagePair(query, database, PairMatchOptions{});
  int correct = CountCorrect(r.verified, a_from_b);
  int raw_correct = CountCorrect(r.raw, a_from_b);
  std::printf("grid: %zu raw (%d correct), %zu verified (%d correct)\n", r.raw.size(), raw_correct,
              r.verified.size(), correct);
  EXPECT_GE(correct, 20);
  EXPECT_GE(static_cast<double>(correct), 0.95 * static_cast<double>(r.verified.size()));
}

}  // namespace
}  // namespace mavloc
