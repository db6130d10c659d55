// Tests of the air-ground matcher (common/features, runtime/matcher,
// runtime/verification, builder/view_simulation, tools/match_pair):
// real photographs with known geometry (Strecha Herz-Jesus-P8 facade, Oxford
// boat and bark), a synthetic oblique view of a real facade, a synthetic
// repetitive window grid, allocation counting and determinism.
#include <atomic>
#include <bitset>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <new>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/view_simulation.h"
#include "common/features/features.h"
#include "runtime/matcher.h"
#include "runtime/verification.h"
#include "tests/support/alloc_counter.h"
#include "tools/match_pair.h"

namespace mavloc {
namespace {

const std::string kRealData = std::string(MAVLOC_TEST_DATA_DIR) + "/";
const std::string kHerz = kRealData + "strecha/Herz-Jesus-P8/";

uint64_t TestSeed() {
  const char* s = std::getenv("MAVLOC_TEST_SEED");
  return s ? std::strtoull(s, nullptr, 10) : 20261213ull;
}

// ---- ground truth helpers ---------------------------------------------------

struct TrueCamera {
  Eigen::Matrix3d K, world_from_cam;
  Eigen::Vector3d centre;
};

// Strecha camera file (K, distortion, world_from_cam, centre, size).
TrueCamera ReadStrechaCamera(const std::string& path) {
  std::ifstream in(path);
  if (!in) ADD_FAILURE() << "cannot read " << path;
  TrueCamera c;
  double v;
  for (int i = 0; i < 9; ++i) { in >> v; c.K(i / 3, i % 3) = v; }
  for (int i = 0; i < 3; ++i) in >> v;
  for (int i = 0; i < 9; ++i) { in >> v; c.world_from_cam(i / 3, i % 3) = v; }
  for (int i = 0; i < 3; ++i) in >> c.centre(i);
  return c;
}

Eigen::Matrix<double, 3, 4> Projection(const TrueCamera& c) {
  Eigen::Matrix<double, 3, 4> p;
  p.leftCols<3>() = c.world_from_cam.transpose();
  p.col(3) = -c.world_from_cam.transpose() * c.centre;
  return c.K * p;
}

Eigen::Vector3d Triangulate(const TrueCamera& a, const TrueCamera& b, const cv::Point2f& xa, const cv::Point2f& xb) {
  const auto pa = Projection(a), pb = Projection(b);
  Eigen::Matrix4d m;
  m.row(0) = xa.x * pa.row(2) - pa.row(0);
  m.row(1) = xa.y * pa.row(2) - pa.row(1);
  m.row(2) = xb.x * pb.row(2) - pb.row(0);
  m.row(3) = xb.y * pb.row(2) - pb.row(1);
  Eigen::JacobiSVD<Eigen::Matrix4d> svd(m, Eigen::ComputeFullV);
  const Eigen::Vector4d x = svd.matrixV().col(3);
  return x.head<3>() / x(3);
}

double ReprojectionError(const TrueCamera& c, const Eigen::Vector3d& x, const cv::Point2f& p) {
  const Eigen::Vector3d y = Projection(c) * x.homogeneous();
  if (y.z() <= 0) return 1e9;
  return (y.head<2>() / y.z() - Eigen::Vector2d(p.x, p.y)).norm();
}

struct SiftPairs {
  std::vector<cv::Point2f> a, b;
};

// Plain SIFT + Lowe's ratio test (the baseline), a -> b.
SiftPairs SiftRatioMatches(const cv::Mat& a, const cv::Mat& b, float ratio = 0.8f) {
  auto sift = cv::SIFT::create();
  std::vector<cv::KeyPoint> ka, kb;
  cv::Mat da, db;
  sift->detectAndCompute(a, cv::noArray(), ka, da);
  sift->detectAndCompute(b, cv::noArray(), kb, db);
  SiftPairs out;
  if (da.empty() || db.empty()) return out;
  cv::BFMatcher bf(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  bf.knnMatch(da, db, knn, 2);
  for (const auto& k : knn) {
    if (k.size() == 2 && k[0].distance < ratio * k[1].distance) {
      out.a.push_back(ka[static_cast<size_t>(k[0].queryIdx)].pt);
      out.b.push_back(kb[static_cast<size_t>(k[0].trainIdx)].pt);
    }
  }
  return out;
}

// The dominant facade plane n . X = d (world), from SIFT matches of two
// close views triangulated with the true cameras, RANSAC + least squares.
void FitFacadePlane(const TrueCamera& c0, const TrueCamera& c1, const cv::Mat& i0, const cv::Mat& i1,
                    Eigen::Vector3d* n, double* d) {
  const SiftPairs m = SiftRatioMatches(i0, i1);
  std::vector<Eigen::Vector3d> points;
  for (size_t i = 0; i < m.a.size(); ++i) {
    const Eigen::Vector3d x = Triangulate(c0, c1, m.a[i], m.b[i]);
    if (ReprojectionError(c0, x, m.a[i]) < 1.5 && ReprojectionError(c1, x, m.b[i]) < 1.5) points.push_back(x);
  }
  ASSERT_GT(points.size(), 100u);
  std::mt19937 rng(7);
  std::uniform_int_distribution<size_t> pick(0, points.size() - 1);
  int best = 0;
  constexpr double kBandM = 0.05;
  for (int it = 0; it < 2000; ++it) {
    const Eigen::Vector3d a = points[pick(rng)], b = points[pick(rng)], c = points[pick(rng)];
    Eigen::Vector3d nn = (b - a).cross(c - a);
    if (nn.norm() < 1e-9) continue;
    nn.normalize();
    const double dd = nn.dot(a);
    int count = 0;
    for (const auto& x : points) count += std::abs(nn.dot(x) - dd) < kBandM ? 1 : 0;
    if (count > best) { best = count; *n = nn; *d = dd; }
  }
  for (int round = 0; round < 3; ++round) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    int count = 0;
    for (const auto& x : points)
      if (std::abs(n->dot(x) - *d) < kBandM) { mean += x; ++count; }
    mean /= count;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& x : points)
      if (std::abs(n->dot(x) - *d) < kBandM) cov += (x - mean) * (x - mean).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
    *n = es.eigenvectors().col(0);
    *d = n->dot(mean);
  }
}

// Homography of the world plane n . X = d from camera a to camera b: x_b ~ H x_a.
Eigen::Matrix3d PlaneHomography(const TrueCamera& a, const TrueCamera& b, const Eigen::Vector3d& n, double d) {
  const Eigen::Matrix3d b_from_a = b.world_from_cam.transpose() * a.world_from_cam;
  const Eigen::Vector3d t = b.world_from_cam.transpose() * (a.centre - b.centre);
  const Eigen::Vector3d na = a.world_from_cam.transpose() * n;
  const double da = d - n.dot(a.centre);
  return b.K * (b_from_a + t * na.transpose() / da) * a.K.inverse();
}

double TransferError(const Eigen::Matrix3d& h, double x, double y, double u, double v) {
  const Eigen::Vector3d p = h * Eigen::Vector3d(x, y, 1);
  return std::hypot(p.x() / p.z() - u, p.y() / p.z() - v);
}

// Correct = |x_a - H x_b| < 3 px, with H mapping B pixels to A pixels.
int CountCorrect(const std::vector<PairMatch>& m, const Eigen::Matrix3d& a_from_b, double tol_px = 3.0) {
  int ok = 0;
  for (const auto& p : m) ok += TransferError(a_from_b, p.xb, p.yb, p.xa, p.ya) < tol_px ? 1 : 0;
  return ok;
}
int CountCorrect(const SiftPairs& m, const Eigen::Matrix3d& a_from_b, double tol_px = 3.0) {
  int ok = 0;
  for (size_t i = 0; i < m.a.size(); ++i)
    ok += TransferError(a_from_b, m.b[i].x, m.b[i].y, m.a[i].x, m.a[i].y) < tol_px ? 1 : 0;
  return ok;
}

cv::Mat ReadGray(const std::string& path, int reduce = 1) {
  const int flag = reduce == 4 ? cv::IMREAD_REDUCED_GRAYSCALE_4 : reduce == 2 ? cv::IMREAD_REDUCED_GRAYSCALE_2
                                                                              : cv::IMREAD_GRAYSCALE;
  cv::Mat m = cv::imread(path, flag);
  if (m.empty()) ADD_FAILURE() << "cannot read " << path;
  return m;
}

Eigen::Matrix3d ReadOxfordHomography(const std::string& path) {
  std::ifstream in(path);
  if (!in) ADD_FAILURE() << "cannot read " << path;
  Eigen::Matrix3d h;
  for (int i = 0; i < 9; ++i) in >> h(i / 3, i % 3);
  return h;
}

cv::Mat ToCv(const Eigen::Matrix3d& h) {
  cv::Mat m(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = h(r, c);
  return m;
}

// Herz-Jesus at 768 x 512 (a quarter of 3072 x 2048), loaded once.
struct HerzJesus {
  cv::Mat image[8];
  TrueCamera camera[8];
  Eigen::Vector3d plane_n;
  double plane_d = 0;
  static const HerzJesus& Get() {
    static HerzJesus* h = [] {
      auto* p = new HerzJesus;
      for (int i : {0, 1, 7}) {
        char name[16];
        std::snprintf(name, sizeof name, "%04d", i);
        p->image[i] = ReadGray(kHerz + "images/" + name + ".png");
        p->camera[i] = ReadStrechaCamera(kHerz + "gt_dense_cameras/" + name + ".png.camera");
      }
      FitFacadePlane(p->camera[0], p->camera[1], p->image[0], p->image[1], &p->plane_n, &p->plane_d);
      return p;
    }();
    return *h;
  }
  // Angle between the optical axis of camera i and the facade normal, degrees.
  double ViewAngleDeg(int i) const {
    return std::acos(std::abs(camera[i].world_from_cam.col(2).dot(plane_n))) * 180.0 / 3.14159265358979;
  }
};

// ---- real photographs ---------------------------------------------------------

// The matcher with plain, rotation-invariant ORB (mavloc-build --plain-features):
// for pairs whose camera rotates about its axis (the Oxford sequences), where
// the tile default's upright descriptors cannot work by design.
PairMatchOptions RotationInvariantOptions() {
  PairMatchOptions o;
  o.features = FeatureOptions{};
  return o;
}

// 0000 looks at the facade at ~47 deg, 0007 at ~15 deg (nearly head-on).
// The query (drone-like) is the oblique one, the database the head-on one.
TEST(MatcherRealData, HerzJesusObliqueVsHeadOn) {
  const HerzJesus& hj = HerzJesus::Get();
  ASSERT_FALSE(hj.image[0].empty());
  const double angle_query = hj.ViewAngleDeg(0), angle_db = hj.ViewAngleDeg(7);
  std::printf("view angles to the facade normal: query 0000 %.1f deg, database 0007 %.1f deg\n", angle_query,
              angle_db);
  EXPECT_GT(angle_query, 40.0);
  EXPECT_LT(angle_db, 20.0);
  const Eigen::Matrix3d a_from_b = PlaneHomography(hj.camera[7], hj.camera[0], hj.plane_n, hj.plane_d);

  const SiftPairs sift = SiftRatioMatches(hj.image[0], hj.image[7]);
  const int sift_correct = CountCorrect(sift, a_from_b);
  std::printf("SIFT+ratio: %zu (%d correct)\n", sift.a.size(), sift_correct);
  EXPECT_LT(sift_correct, 10);
  EXPECT_LT(static_cast<double>(sift_correct), 0.2 * static_cast<double>(sift.a.size()));
  // Plain ORB (the two photographs were taken minutes apart, in the same
  // light) and upright ORB with presmoothing. Measured: plain 34 verified,
  // 21 correct; upright 35 verified, 23 correct; SIFT 77 with 2 correct (3%).
  // The tile default's contrast normalisation (CLAHE 40, local norm 8),
  // chosen for the lighting change between panorama and flight, verifies
  // none here (131 raw, 4 correct): it amplifies stone texture that the
  // other view sees differently. That trade-off is in docs/matcher.md.
  // Bounds leave room for OpenCV version differences; the correct-within-3-px
  // count is also limited by the facade's relief (pilasters, recessed
  // windows are off the plane and count as wrong).
  for (const bool plain : {false, true}) {
    SCOPED_TRACE(plain ? "plain ORB" : "upright ORB, presmoothed");
    PairMatchOptions options = RotationInvariantOptions();
    if (!plain) {
      options.features.upright = true;
      options.features.presmooth_sigma_px = 1;
    }
    const PairMatchResult r = MatchImagePair(hj.image[0], hj.image[7], options);
    const int ours_correct = CountCorrect(r.verified, a_from_b);
    const int raw_correct = CountCorrect(r.raw, a_from_b);
    std::printf("%s: %zu raw (%d correct), %zu verified (%d correct)\n", plain ? "plain" : "upright", r.raw.size(),
                raw_correct, r.verified.size(), ours_correct);
    EXPECT_GE(ours_correct, 15);
    EXPECT_GE(static_cast<double>(ours_correct), 0.6 * static_cast<double>(r.verified.size()));
    EXPECT_GT(ours_correct, 2 * sift_correct);
  }
}

// The head-on facade 0007 warped to a virtual camera that orbits the facade
// point on its axis by 62 deg (known homography of the fitted plane): a view
// at ~67 deg to the facade normal. Returns a_from_b (0007 -> virtual view).
Eigen::Matrix3d SyntheticObliqueHomography(const HerzJesus& hj, double* angle_deg) {
  const TrueCamera& cb = hj.camera[7];
  Eigen::Vector3d nb = cb.world_from_cam.transpose() * hj.plane_n;
  double db = hj.plane_d - hj.plane_n.dot(cb.centre);
  if (db < 0) { nb = -nb; db = -db; }
  const Eigen::Vector3d p0(0, 0, db / nb.z());
  const double a = 62.0 * 3.14159265358979 / 180.0;
  Eigen::Matrix3d b_from_virtual;
  b_from_virtual << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
  const Eigen::Vector3d centre = p0 - b_from_virtual * p0;
  *angle_deg = std::acos(std::abs(b_from_virtual.col(2).dot(nb))) * 180.0 / 3.14159265358979;
  return cb.K * b_from_virtual.transpose() * (Eigen::Matrix3d::Identity() - centre * nb.transpose() / db) *
         cb.K.inverse();
}

cv::Mat SyntheticObliqueHerzJesus() {
  const HerzJesus& hj = HerzJesus::Get();
  double angle = 0;
  cv::Mat query;
  cv::warpPerspective(hj.image[7], query, ToCv(SyntheticObliqueHomography(hj, &angle)), hj.image[7].size(),
                      cv::INTER_AREA);
  return query;
}

TEST(MatcherRealData, HerzJesusSyntheticOblique) {
  const HerzJesus& hj = HerzJesus::Get();
  double angle = 0;
  const Eigen::Matrix3d a_from_b = SyntheticObliqueHomography(hj, &angle);
  std::printf("virtual view at %.1f deg to the facade normal\n", angle);
  EXPECT_GT(angle, 60.0);
  const cv::Mat query = SyntheticObliqueHerzJesus();

  const SiftPairs sift = SiftRatioMatches(query, hj.image[7]);
  const int sift_correct = CountCorrect(sift, a_from_b);
  std::printf("SIFT+ratio: %zu (%d correct)\n", sift.a.size(), sift_correct);
  EXPECT_LT(static_cast<double>(sift_correct), 0.65 * static_cast<double>(sift.a.size()));
  // Measured: tile default 71 verified, 68 correct (upright steering loses
  // matches where the facade's horizontals converge at 62 deg); plain ORB 184
  // verified, 180 correct; SIFT 84 with 45 correct (54%).
  for (const bool plain : {false, true}) {
    SCOPED_TRACE(plain ? "plain ORB" : "tile default features");
    const PairMatchOptions options = plain ? RotationInvariantOptions() : PairMatchOptions{};
    const PairMatchResult r = MatchImagePair(query, hj.image[7], options);
    const int ours_correct = CountCorrect(r.verified, a_from_b);
    std::printf("%s: %zu verified (%d correct)\n", plain ? "plain" : "default", r.verified.size(), ours_correct);
    EXPECT_GE(ours_correct, plain ? 100 : 45);
    EXPECT_GE(static_cast<double>(ours_correct), 0.9 * static_cast<double>(r.verified.size()));
    EXPECT_GT(ours_correct, plain ? 2 * sift_correct : sift_correct);
  }
}

struct OxfordCase {
  const char* sequence;
  const char* image;
  int n;
};

class MatcherOxford : public ::testing::TestWithParam<OxfordCase> {};

// img1 (database) vs imgN (query, zoom + rotation); H1toNp maps img1 to imgN.
// Rotation-invariant features: the camera turns by up to ~45 deg.
TEST_P(MatcherOxford, ManyCorrectMatches) {
  const OxfordCase c = GetParam();
  const std::string dir = kRealData + "oxford/" + c.sequence + "/";
  const cv::Mat db = ReadGray(dir + "img1.png");
  const cv::Mat query = ReadGray(dir + "img" + std::to_string(c.n) + ".png");
  const Eigen::Matrix3d a_from_b = ReadOxfordHomography(dir + "H1to" + std::to_string(c.n) + "p");
  const PairMatchResult r = MatchImagePair(query, db, RotationInvariantOptions());
  const int correct = CountCorrect(r.verified, a_from_b);
  std::printf("%s 1->%d: %zu raw, %zu verified, %d correct\n", c.sequence, c.n, r.raw.size(), r.verified.size(),
              correct);
  EXPECT_GE(correct, 50);
  EXPECT_GE(static_cast<double>(correct), 0.9 * static_cast<double>(r.verified.size()));
}

INSTANTIATE_TEST_SUITE_P(BoatBark, MatcherOxford,
                         ::testing::Values(OxfordCase{"boat", "img", 3}, OxfordCase{"boat", "img", 4},
                                           OxfordCase{"bark", "img", 3}),
                         [](const ::testing::TestParamInfo<OxfordCase>& i) {
                           return std::string(i.param.sequence) + "_1to" + std::to_string(i.param.n);
                         });

// ---- repetitive facade ----------------------------------------------------------

// A window grid: true matches x -> H x, matches to the window one period
// over (what a repetitive facade gives), and random outliers. Verification
// must keep the true ones and drop the wrong-period ones.
TEST(Verification, RemovesWrongPeriodMatchesOfAWindowGrid) {
  const uint64_t seed = TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed) + " (replay with MAVLOC_TEST_SEED)");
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
  const uint64_t seed = TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed) + " (replay with MAVLOC_TEST_SEED)");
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

// ---- matcher unit checks ------------------------------------------------------

std::vector<uint8_t> RandomDescriptors(int count, int stride, std::mt19937_64* rng) {
  std::vector<uint8_t> d(static_cast<size_t>(count) * stride, 0);
  for (auto& b : d) b = static_cast<uint8_t>((*rng)());
  return d;
}

TEST(Matcher, AgreesWithBruteForceReference) {
  const uint64_t seed = TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed) + " (replay with MAVLOC_TEST_SEED)");
  std::mt19937_64 rng(seed);
  for (int bytes : {32, 64}) {
    const int nq = 300, ndb = 2000, stride = 64;
    std::vector<uint8_t> db = RandomDescriptors(ndb, stride, &rng);
    std::vector<uint8_t> q = RandomDescriptors(nq, stride, &rng);
    std::vector<float> xy(2 * ndb);
    for (auto& v : xy) v = static_cast<float>(rng() % 640);
    // Half of the queries are noisy copies of database rows.
    for (int i = 0; i < nq; i += 2) {
      const int j = static_cast<int>(rng() % ndb);
      for (int k = 0; k < bytes; ++k) q[static_cast<size_t>(i) * stride + k] = db[static_cast<size_t>(j) * stride + k];
      for (int flip = 0; flip < 10; ++flip) {
        const int bit = static_cast<int>(rng() % (8 * bytes));
        q[static_cast<size_t>(i) * stride + bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
      }
    }
    MatcherOptions mo;
    mo.descriptor_bytes = bytes;
    mo.max_distance_bits = 8 * bytes;
    mo.max_query = nq;
    mo.max_db_per_cutout = ndb;
    Matcher matcher(mo);
    DescriptorSpan span{db.data(), ndb, stride, xy.data()};
    std::vector<DescriptorMatch> out(nq);
    const MatchReport rep = matcher.Match(q.data(), nq, stride, &span, 1, out.data(), nq);
    ASSERT_EQ(rep.status, MatchStatus::kOk);

    // Reference: plain loops with std::bitset popcounts.
    auto dist = [&](const uint8_t* a, const uint8_t* b) {
      int d = 0;
      for (int k = 0; k < bytes; ++k) d += static_cast<int>(std::bitset<8>(a[k] ^ b[k]).count());
      return d;
    };
    std::vector<int> ref_best(nq, -1), ref_d1(nq, 1 << 30), ref_d2(nq, 1 << 30);
    std::vector<int> db_best_q(ndb, -1), db_best_d(ndb, 1 << 30);
    for (int i = 0; i < nq; ++i)
      for (int j = 0; j < ndb; ++j) {
        const int d = dist(&q[static_cast<size_t>(i) * stride], &db[static_cast<size_t>(j) * stride]);
        if (d < ref_d1[i]) { ref_d2[i] = ref_d1[i]; ref_d1[i] = d; ref_best[i] = j; }
        else if (d < ref_d2[i]) ref_d2[i] = d;
        if (d < db_best_d[j]) { db_best_d[j] = d; db_best_q[j] = i; }
      }
    int expected = 0;
    for (int i = 0; i < nq; ++i) {
      // Random positions: the second best is at another place unless within 3 px (rare).
      if (db_best_q[ref_best[i]] == i && ref_d1[i] < mo.ratio * ref_d2[i]) ++expected;
    }
    int agree = 0;
    for (int k = 0; k < rep.matches; ++k) {
      const DescriptorMatch& m = out[static_cast<size_t>(k)];
      EXPECT_EQ(m.distance, ref_d1[m.query]);
      agree += m.db == ref_best[m.query] ? 1 : 0;
    }
    EXPECT_EQ(agree, rep.matches);
    EXPECT_NEAR(rep.matches, expected, 3) << "bytes " << bytes;
    EXPECT_GE(rep.matches, nq / 2 - 5);
    EXPECT_EQ(matcher.Distance(&q[0], &q[0]), 0);
  }
}

TEST(Matcher, SimdKernelsAgreeWithThePortableOne) {
  // The AVX-512 and AVX2 kernels must return the portable kernel's matches exactly
  // (same candidates, same ties, same prefilter), for ORB's 32 compared bytes
  // and the odometry's 64, query counts that do not fill a group of eight,
  // several cutouts, with and without the prefilter and the mutual check.
  const uint64_t seed = TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed) + " (replay with MAVLOC_TEST_SEED)");
  std::mt19937_64 rng(seed);
  int kernels_run = 0;
  for (const MatcherKernel kernel : {MatcherKernel::kAvx512, MatcherKernel::kAvx2}) {
  MatcherOptions probe;
  probe.kernel = kernel;
  if (Matcher(probe).kernel() != kernel) {
    std::printf("this CPU has no %s kernel: not compared\n", MatcherKernelName(kernel));
    continue;
  }
  ++kernels_run;
  for (int bytes : {32, 64})
    for (int prefilter : {0, 24})
      for (bool mutual : {true, false}) {
        const int nq = 301, ndb = 700, cutouts = 3, stride = 64;
        std::vector<uint8_t> db = RandomDescriptors(ndb * cutouts, stride, &rng);
        std::vector<uint8_t> q = RandomDescriptors(nq, stride, &rng);
        std::vector<float> xy(2 * ndb * cutouts);
        for (auto& v : xy) v = static_cast<float>(rng() % 640);
        // Noisy copies (some with equal distances to two rows: ties) and
        // exact duplicates among the queries (ties in the mutual check).
        for (int i = 0; i < nq; ++i) {
          if (i % 3 == 2) continue;
          const int j = static_cast<int>(rng() % (ndb * cutouts));
          std::copy_n(&db[static_cast<size_t>(j) * stride], bytes, &q[static_cast<size_t>(i) * stride]);
          for (int flip = static_cast<int>(rng() % 30); flip > 0; --flip) {
            const int bit = static_cast<int>(rng() % (8 * bytes));
            q[static_cast<size_t>(i) * stride + bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
          }
          if (i % 7 == 0 && i > 0) std::copy_n(&q[static_cast<size_t>(i - 1) * stride], stride, &q[static_cast<size_t>(i) * stride]);
        }
        std::vector<DescriptorSpan> spans;
        for (int c = 0; c < cutouts; ++c)
          spans.push_back({&db[static_cast<size_t>(c) * ndb * stride], ndb, stride, &xy[static_cast<size_t>(c) * ndb * 2]});
        MatcherOptions mo;
        mo.descriptor_bytes = bytes;
        mo.max_distance_bits = 8 * bytes;
        mo.prefilter_bits = prefilter;
        mo.mutual_check = mutual;
        mo.max_query = 320;
        mo.max_db_per_cutout = ndb;
        mo.kernel = kernel;
        Matcher simd(mo);
        mo.kernel = MatcherKernel::kPortable;
        Matcher portable(mo);
        ASSERT_EQ(simd.kernel(), kernel);
        ASSERT_EQ(portable.kernel(), MatcherKernel::kPortable);
        std::vector<DescriptorMatch> a(4096), b(4096);
        for (int count : {nq, 8, 5}) {
          const MatchReport ra = simd.Match(q.data(), count, stride, spans.data(), cutouts, a.data(), 4096);
          const MatchReport rb = portable.Match(q.data(), count, stride, spans.data(), cutouts, b.data(), 4096);
          SCOPED_TRACE(std::string(MatcherKernelName(kernel)) + " bytes " + std::to_string(bytes) + " prefilter " + std::to_string(prefilter) + " mutual " +
                       std::to_string(mutual) + " queries " + std::to_string(count));
          ASSERT_EQ(ra.status, MatchStatus::kOk);
          ASSERT_EQ(rb.status, MatchStatus::kOk);
          ASSERT_EQ(ra.matches, rb.matches);
          if (count == nq) {
            EXPECT_GT(ra.matches, nq / 3);
          }
          for (int k = 0; k < ra.matches; ++k) {
            EXPECT_EQ(a[k].query, b[k].query);
            EXPECT_EQ(a[k].cutout, b[k].cutout);
            EXPECT_EQ(a[k].db, b[k].db);
            EXPECT_EQ(a[k].distance, b[k].distance);
            EXPECT_EQ(a[k].second_distance, b[k].second_distance);
          }
        }
      }
  }
  if (kernels_run == 0) GTEST_SKIP() << "no SIMD kernel on this CPU: only the portable one runs";
}


TEST(Matcher, SamePlaceDuplicatesDoNotFailTheRatioTest) {
  // The same point stored twice (two simulated views) at one place: a plain
  // second-best ratio test would reject it, the other-place test keeps it.
  std::mt19937_64 rng(TestSeed());
  const int stride = 64;
  std::vector<uint8_t> db = RandomDescriptors(3, stride, &rng);
  std::vector<uint8_t> q(db.begin(), db.begin() + stride);
  for (int k = 0; k < stride; ++k) db[stride + k] = db[k];  // row 1: the same point from another view
  q[5] ^= 0x3;
  std::vector<float> xy = {100, 100, 101, 100, 400, 300};
  MatcherOptions mo;
  Matcher matcher(mo);
  DescriptorMatch out[4];
  DescriptorSpan span{db.data(), 3, stride, xy.data()};
  EXPECT_EQ(matcher.Match(q.data(), 1, stride, &span, 1, out, 4).matches, 1);
  span.xy = nullptr;  // without positions: the duplicate is the second best
  EXPECT_EQ(matcher.Match(q.data(), 1, stride, &span, 1, out, 4).matches, 0);
}

TEST(Matcher, DeadlineAndBadInput) {
  std::mt19937_64 rng(TestSeed());
  std::vector<uint8_t> db = RandomDescriptors(500, 64, &rng), q = RandomDescriptors(100, 64, &rng);
  MatcherOptions mo;
  mo.max_query = 100;
  mo.max_db_per_cutout = 500;
  Matcher matcher(mo);
  DescriptorSpan spans[2] = {{db.data(), 500, 64, nullptr}, {db.data(), 500, 64, nullptr}};
  std::vector<DescriptorMatch> out(200);
  MatchReport rep = matcher.Match(q.data(), 100, 64, spans, 2, out.data(), 200, SteadyClock::now() - std::chrono::seconds(1));
  EXPECT_EQ(rep.status, MatchStatus::kOverBudget);
  EXPECT_EQ(rep.cutouts_done, 0);
  EXPECT_EQ(rep.matches, 0);
  rep = matcher.Match(q.data(), 101, 64, spans, 2, out.data(), 200);
  EXPECT_EQ(rep.status, MatchStatus::kBadInput);
  DescriptorSpan bad{db.data(), 500, 20, nullptr};
  EXPECT_EQ(matcher.Match(q.data(), 100, 64, &bad, 1, out.data(), 200).status, MatchStatus::kBadInput);
  EXPECT_THROW(Matcher(MatcherOptions{.descriptor_bytes = 12}), std::invalid_argument);
}

// ---- no heap allocation in steady state ----------------------------------------

TEST(Matcher, NoHeapAllocationPerCall) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  std::mt19937_64 rng(TestSeed());
  const int nq = 1000, ndb = 4000, cutouts = 8;
  std::vector<uint8_t> q = RandomDescriptors(nq, 64, &rng), db = RandomDescriptors(ndb * cutouts, 64, &rng);
  std::vector<float> xy(2 * ndb * cutouts);
  for (auto& v : xy) v = static_cast<float>(rng() % 640);
  for (int i = 0; i < nq; i += 3)  // some real matches
    std::copy_n(&db[static_cast<size_t>(i * 7 % (ndb * cutouts)) * 64], 64, &q[static_cast<size_t>(i) * 64]);
  std::vector<DescriptorSpan> spans;
  for (int c = 0; c < cutouts; ++c)
    spans.push_back({&db[static_cast<size_t>(c) * ndb * 64], ndb, 64, &xy[static_cast<size_t>(c) * ndb * 2]});
  MatcherOptions mo;
  mo.max_query = nq;
  mo.max_db_per_cutout = ndb;
  Matcher matcher(mo);
  std::vector<DescriptorMatch> out(8192);
  VerificationOptions vo;
  vo.max_matches = 8192;
  Verifier verifier(vo);
  std::vector<PointMatch> pm(2000);
  std::uniform_real_distribution<float> u(0, 600);
  for (size_t i = 0; i < pm.size(); ++i) {
    const float x = u(rng), y = u(rng);
    pm[i] = i % 3 == 0 ? PointMatch{u(rng), u(rng), x, y} : PointMatch{0.9f * x + 10, 0.8f * y + 5, x, y};
  }
  std::vector<uint8_t> keep(pm.size());
  // Warm-up, then count.
  matcher.Match(q.data(), nq, 64, spans.data(), cutouts, out.data(), 8192);
  verifier.Verify(pm.data(), static_cast<int>(pm.size()), keep.data());
  alloc_counter::Start();
  const MatchReport rep = matcher.Match(q.data(), nq, 64, spans.data(), cutouts, out.data(), 8192);
  const VerifyReport vrep = verifier.Verify(pm.data(), static_cast<int>(pm.size()), keep.data());
  EXPECT_EQ(alloc_counter::Stop(), 0);
  EXPECT_EQ(rep.status, MatchStatus::kOk);
  EXPECT_GT(rep.matches, 100);
  EXPECT_EQ(vrep.status, VerifyStatus::kOk);
  EXPECT_GT(vrep.kept, 1000);
}

// ---- determinism ---------------------------------------------------------------

TEST(Matcher, DeterministicEndToEnd) {
  // Both feature settings: rotation-invariant on the rotated boat pair, the
  // tile default (contrast normalisation, upright) on the Herz-Jesus facade
  // seen at 62 deg.
  struct Case {
    cv::Mat query, db;
    PairMatchOptions options;
  };
  const HerzJesus& hj = HerzJesus::Get();
  const Case cases[] = {{ReadGray(kRealData + "oxford/boat/img3.png", 2), ReadGray(kRealData + "oxford/boat/img1.png", 2),
                         RotationInvariantOptions()},
                        {SyntheticObliqueHerzJesus(), hj.image[7], PairMatchOptions{}}};
  for (const Case& c : cases) {
    const PairMatchResult r1 = MatchImagePair(c.query, c.db, c.options);
    const PairMatchResult r2 = MatchImagePair(c.query, c.db, c.options);
    ASSERT_EQ(r1.raw.size(), r2.raw.size());
    ASSERT_EQ(r1.verified.size(), r2.verified.size());
    EXPECT_GT(r1.verified.size(), 5u);
    for (size_t i = 0; i < r1.verified.size(); ++i) {
      EXPECT_EQ(r1.verified[i].xa, r2.verified[i].xa);
      EXPECT_EQ(r1.verified[i].yb, r2.verified[i].yb);
      EXPECT_EQ(r1.verified[i].score, r2.verified[i].score);
    }
  }
}

// ---- view simulation -----------------------------------------------------------

// A bright dot rendered into every simulated view lands where sim_from_cutout
// says, and the ASIFT plan has the expected number of views.
TEST(ViewSimulation, ViewsMapPixelsAsDeclared) {
  const uint64_t seed = TestSeed();
  SCOPED_TRACE("seed " + std::to_string(seed) + " (replay with MAVLOC_TEST_SEED)");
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
  const cv::Mat image = ReadGray(kRealData + "oxford/boat/img1.png", 2);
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
  const cv::Mat image = ReadGray(kRealData + "oxford/boat/img1.png", 2);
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

// ---- the program ----------------------------------------------------------------

TEST(MatchProgram, WritesCsvAndRefusesBadInput) {
  const std::string bin = std::string(MAVLOC_BIN_DIR) + "/mavloc-match";
  const std::string dir = ::testing::TempDir();
  const std::string out = dir + "/mavloc_match_test.csv";
  const std::string a = kRealData + "oxford/boat/img3.png", b = kRealData + "oxford/boat/img1.png";
  std::remove(out.c_str());
  // The boat pair is rotated: rotation-invariant features.
  int rc = std::system((bin + " " + a + " " + b + " --plain-features --out " + out + " 2>/dev/null").c_str());
  ASSERT_EQ(rc, 0);
  std::ifstream in(out);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "xa,ya,xb,yb,score");
  const Eigen::Matrix3d a_from_b = ReadOxfordHomography(kRealData + "oxford/boat/H1to3p");
  int rows = 0, correct = 0;
  std::string line;
  while (std::getline(in, line)) {
    double xa, ya, xb, yb, score;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf", &xa, &ya, &xb, &yb, &score), 5) << line;
    ++rows;
    correct += TransferError(a_from_b, xb, yb, xa, ya) < 3.0 ? 1 : 0;
  }
  EXPECT_GE(rows, 50);
  EXPECT_GE(correct, 0.9 * rows);
  rc = std::system((bin + " " + dir + "/does_not_exist.jpg " + b + " --out " + out + " 2>/dev/null").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  rc = std::system((bin + " " + a + " 2>/dev/null").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
}

}  // namespace
}  // namespace mavloc
