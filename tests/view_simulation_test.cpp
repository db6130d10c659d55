// Tests of the affine view simulation of the cutouts
// (builder/view_simulation) on a synthetic textured image: simulated views
// map pixels as declared, and keypoints extracted from them map back into
// the cutout and honour its mask.
#include <cstdint>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <opencv2/imgproc.hpp>

#include "builder/view_simulation.h"
#include "common/features/features.h"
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
  // Padding bytes of the descriptors are zero.
  for (int k = 32; k < 64; ++k) EXPECT_EQ(out.descriptor(0)[k], 0);
}

}  // namespace
}  // namespace mavloc
