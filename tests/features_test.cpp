// Tests of feature extraction (runtime/features) and the affine view
// simulation of the cutouts (builder/view_simulation) on a synthetic
// textured image: budgets and option checks, upright descriptors steered by
// a known homography, local contrast normalisation under a change of light,
// simulated views mapping pixels and keypoints as declared.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/view_simulation.h"
#include "runtime/features.h"
#include "tests/test_image.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

constexpr uint64_t kSeed = 20261213;

// Some textured image, the size of a half-resolution photograph.
const cv::Mat& TexturedImage() {
  static const cv::Mat image = testing::SyntheticPhoto(425, 340);
  return image;
}


// A bright dot rendered into every simulated view lands where sim_from_cutout
// says, and the ASIFT plan has the expected number of views.
TEST(ViewSimulation, ViewsMapPixelsAsDeclared) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937 rng(static_cast<uint32_t>(seed));
  ViewSimulationOptions vo;
  const std::vector<SimulatedView> views = PlanAffineViews(320, 200, vo);
  // 1 original + 4 longitudes at t = sqrt 2 (step 50.9 deg) + 5 at t = 2 (step 36 deg).
  EXPECT_EQ(views.size(), 10u);
  for (int trial = 0; trial < 5; ++trial) {
    const int x = 60 + static_cast<int>(rng() % 200), y = 50 + static_cast<int>(rng() % 100);
    cv::Mat image(200, 320, CV_8U, cv::Scalar(0));
    cv::circle(image, cv::Point(x, y), 4, cv::Scalar(255), -1);
    cv::GaussianBlur(image, image, cv::Size(0, 0), 2.0);
    for (const SimulatedView& v : views) {
      cv::Mat rendered, mask;
      RenderView(image, cv::Mat(), v, &rendered, &mask);
      ASSERT_EQ(rendered.cols, v.width);
      ASSERT_EQ(rendered.rows, v.height);
      // Intensity-weighted centroid of the dot.
      cv::Moments mo = cv::moments(rendered, false);
      ASSERT_GT(mo.m00, 0);
      const Eigen::Vector3d p = v.sim_from_cutout * Eigen::Vector3d(x, y, 1);
      EXPECT_NEAR(mo.m10 / mo.m00, p.x() / p.z(), 0.6) << "view " << v.view_id;
      EXPECT_NEAR(mo.m01 / mo.m00, p.y() / p.z(), 0.6) << "view " << v.view_id;
    }
  }
}

TEST(ViewSimulation, KeypointsMapBackIntoTheCutoutAndHonourTheMask) {
  const cv::Mat image = TexturedImage();
  cv::Mat valid(image.size(), CV_8U, cv::Scalar(0));
  valid(cv::Rect(0, 0, image.cols / 2, image.rows)).setTo(255);
  ViewSimulationOptions vo;
  const auto views = PlanAffineViews(image.cols, image.rows, vo);
  FeatureSet out(static_cast<int>(views.size()) * vo.max_keypoints_per_view);
  const int n = SimulateAndExtract(image, valid, views, vo.max_keypoints_per_view, FeatureOptions{}, &out);
  EXPECT_GT(n, 1000);
  std::vector<int> per_view(views.size(), 0);
  for (int i = 0; i < out.size(); ++i) {
    const Keypoint& k = out.keypoints()[i];
    ASSERT_GE(k.x, -0.5f);
    ASSERT_LT(k.x, image.cols / 2 + 0.5f);
    ASSERT_GE(k.y, -0.5f);
    ASSERT_LT(k.y, image.rows);
    ASSERT_GE(k.view_id, 0);
    ASSERT_LT(k.view_id, static_cast<int>(views.size()));
    per_view[static_cast<size_t>(k.view_id)]++;
  }
  for (size_t v = 0; v < views.size(); ++v) EXPECT_GT(per_view[v], 50) << "view " << v;
  EXPECT_EQ(reinterpret_cast<uintptr_t>(out.descriptors()) % 64, 0u);
  // Padding bytes of ORB descriptors are zero.
  for (int k = 32; k < 64; ++k) EXPECT_EQ(out.descriptor(0)[k], 0);
}

TEST(Features, BudgetAndOptionsChecked) {
  const cv::Mat image = TexturedImage();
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

// Upright ORB steered through a known homography: every keypoint of the
// rotated view carries the direction of the reference x axis (the rotation
// angle), and the descriptors then match the reference's upright ones; a
// view without a homography gets angle 0.
TEST(Features, UprightDescriptorsFollowTheReferenceAxis) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  const cv::Mat reference = TexturedImage();
  ASSERT_FALSE(reference.empty());
  FeatureOptions fo = DefaultTileFeatureOptions();
  fo.max_keypoints = 800;
  FeatureExtractor fx(fo);
  std::vector<cv::KeyPoint> kr, kv;
  cv::Mat dr, dv;
  fx.Detect(reference, cv::Mat(), &kr, &dr);
  ASSERT_GT(kr.size(), 200u);
  for (const cv::KeyPoint& k : kr) ASSERT_EQ(k.angle, 0.0f);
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
    fx.Detect(view, mask, &kv, &dv, &view_from_reference);
    ASSERT_GT(kv.size(), 200u);
    // The image x axis turned by the rotation, as an OpenCV keypoint angle
    // (degrees, clockwise on screen since y points down, in [0, 360)).
    double expected = std::atan2(view_from_reference(1, 0), view_from_reference(0, 0)) * 180.0 / CV_PI;
    if (expected < 0) expected += 360;
    for (const cv::KeyPoint& k : kv) {
      const double diff = std::abs(std::remainder(k.angle - expected, 360.0));
      ASSERT_LT(diff, 1e-3) << "keypoint angle " << k.angle << " vs " << expected;
    }
    cv::BFMatcher bf(cv::NORM_HAMMING, true);
    std::vector<cv::DMatch> m;
    bf.match(dv, dr, m);
    int correct = 0;
    for (const cv::DMatch& d : m) {
      const cv::Point2f p = kr[static_cast<size_t>(d.trainIdx)].pt;
      const cv::Vec3d q = view_from_reference * cv::Vec3d(p.x, p.y, 1);
      correct += std::hypot(q[0] - kv[static_cast<size_t>(d.queryIdx)].pt.x, q[1] - kv[static_cast<size_t>(d.queryIdx)].pt.y) < 3 ? 1 : 0;
    }
    std::printf("rotation %.1f deg: %zu mutual matches, %d correct\n", angle_deg, m.size(), correct);
    EXPECT_GT(correct, 100);
    EXPECT_GT(correct, static_cast<int>(m.size()) / 2);
  }
  fo.type = FeatureType::kAkaze;
  EXPECT_FALSE(fo.Check().empty());  // upright is an ORB option
  fo = DefaultTileFeatureOptions();
  fo.contrast_clip = -1;
  EXPECT_FALSE(fo.Check().empty());
}

// A change of light as a smooth gain and offset over the image (a shadow
// edge softened, the sun on one side): with local contrast normalisation the
// same points are found and described alike, many more than without it.
TEST(Features, LocalNormalisationUndoesASmoothChangeOfLight) {
  const cv::Mat reference = TexturedImage();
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
    FeatureExtractor fx(fo);
    std::vector<cv::KeyPoint> ka, kb;
    cv::Mat da, db;
    fx.Detect(reference, cv::Mat(), &ka, &da);
    fx.Detect(relit, cv::Mat(), &kb, &db);
    cv::BFMatcher bf(cv::NORM_HAMMING, true);
    std::vector<cv::DMatch> m;
    if (!da.empty() && !db.empty()) bf.match(db, da, m);
    int correct = 0;
    for (const cv::DMatch& d : m)
      correct += cv::norm(kb[static_cast<size_t>(d.queryIdx)].pt - ka[static_cast<size_t>(d.trainIdx)].pt) < 2 ? 1 : 0;
    return correct;
  };
  FeatureOptions base;
  base.max_keypoints = 800;
  base.upright = true;
  FeatureOptions normalised = base;
  normalised.local_norm_sigma_px = 8;
  const int without = count_correct(base), with = count_correct(normalised);
  std::printf("relit pair: %d correct matches without local normalisation, %d with\n", without, with);
  // Measured on TexturedImage(): 455 without, 654 with (of 800 keypoints).
  EXPECT_GT(with, 550);
  EXPECT_GT(static_cast<double>(with), 1.2 * without);
  normalised.local_norm_floor = 0;
  EXPECT_FALSE(normalised.Check().empty());
}

}  // namespace
}  // namespace mavloc
