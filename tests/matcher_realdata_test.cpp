// Tests of the air-ground matcher on real photographs with known geometry
// (tests/data): the Strecha Herz-Jesus-P8 facade seen obliquely and head-on,
// a synthetic oblique view of that facade, the Oxford boat and bark
// sequences (zoom and rotation), determinism of the whole chain, and the
// mavloc-match program. SIFT with Lowe's ratio test is the baseline.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tests/homography_checks.h"
#include "tools/cli/match_pair.h"

namespace mavloc {
namespace {

using testing::CountCorrect;
using testing::ToCv;
using testing::TransferError;

const std::string kRealData = std::string(MAVLOC_TEST_DATA_DIR) + "/";
const std::string kHerz = kRealData + "strecha/Herz-Jesus-P8/";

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

int CountCorrect(const SiftPairs& m, const Eigen::Matrix3d& a_from_b, double tol_px = 3.0) {
  int ok = 0;
  for (size_t i = 0; i < m.a.size(); ++i)
    ok += TransferError(a_from_b, m.b[i].x, m.b[i].y, m.a[i].x, m.a[i].y) < tol_px ? 1 : 0;
  return ok;
}

// reduce 2: half size (OpenCV's area average).
cv::Mat ReadGray(const std::string& path, int reduce = 1) {
  cv::Mat m = cv::imread(path, reduce == 2 ? cv::IMREAD_REDUCED_GRAYSCALE_2 : cv::IMREAD_GRAYSCALE);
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
  // light) and upright ORB with presmoothing. Measured over the eight seeds:
  // plain 31-39 verified, 20-27 correct; upright 38-47 verified, 26-35
  // correct; SIFT 77 with 2 correct (3%).
  // The tile default's contrast normalisation (CLAHE 40, local norm 8),
  // chosen for the lighting change between panorama and flight, verifies
  // none here (131 raw, 4 correct): it amplifies stone texture that the
  // other view sees differently. That trade-off is in docs/matcher.md.
  // Bounds leave room for OpenCV version differences; the correct-within-3-px
  // count is also limited by the facade's relief (pilasters, recessed
  // windows are off the plane and count as wrong).
  // The verification's RANSAC draws its samples from a seed, and on a pair
  // with this few correct matches one draw may keep a wrong plane: the
  // bounds are on the sum over eight seeds (and each seed has a floor).
  for (const bool plain : {false, true}) {
    SCOPED_TRACE(plain ? "plain ORB" : "upright ORB, presmoothed");
    PairMatchOptions options = RotationInvariantOptions();
    if (!plain) {
      options.features.upright = true;
      options.features.presmooth_sigma_px = 1;
    }
    int verified = 0, correct = 0;
    for (uint64_t seed = 1; seed <= 8; ++seed) {
      options.verification.seed = seed;
      const PairMatchResult r = MatchImagePair(hj.image[0], hj.image[7], options);
      const int ours_correct = CountCorrect(r.verified, a_from_b);
      std::printf("%s, seed %d: %zu raw (%d correct), %zu verified (%d correct)\n", plain ? "plain" : "upright",
                  static_cast<int>(seed), r.raw.size(), CountCorrect(r.raw, a_from_b), r.verified.size(), ours_correct);
      EXPECT_GE(ours_correct, 10) << "seed " << seed;
      verified += static_cast<int>(r.verified.size());
      correct += ours_correct;
    }
    EXPECT_GE(correct, 8 * 15);
    EXPECT_GE(static_cast<double>(correct), 0.6 * verified);
    EXPECT_GT(correct, 8 * 2 * sift_correct);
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

// The Notre-Dame facade photographed years apart (day, night, scaffolding,
// crowds): img1 (database) vs imgN (query), H1toNp maps img1 to imgN. The
// tile's default features (upright, contrast normalised): the photographs
// are upright.
struct MatchFloor {
  int correct;   // verified matches within 3 px of the true homography, at least
  double share;  // of the verified, at least
};
// Indexed by the query image 2..6: 85% of what the tile default features
// verify and 7 points below their share of correct ones (measured 70/75,
// 59/76, 22/23, 101/101, 99/104). The night pair 1->4 and the scaffolded
// 1->3 stay below what a changed city needs (60 verified at 90%).
constexpr MatchFloor kNotreDameFloor[7] = {{0, 0}, {0, 0}, {60, 0.86}, {50, 0.70}, {18, 0.88}, {86, 0.93}, {84, 0.88}};

class MatcherNotreDame : public ::testing::TestWithParam<int> {};

TEST_P(MatcherNotreDame, MatchesAcrossYearsOfChange) {
  const int n = GetParam();
  const std::string dir = kRealData + "ef/notredame/";
  const cv::Mat db = ReadGray(dir + "img1.png");
  const cv::Mat query = ReadGray(dir + "img" + std::to_string(n) + ".png");
  const Eigen::Matrix3d a_from_b = ReadOxfordHomography(dir + "H1to" + std::to_string(n) + "p");
  const PairMatchResult r = MatchImagePair(query, db, PairMatchOptions{});
  const int correct = CountCorrect(r.verified, a_from_b);
  std::printf("notredame 1->%d: %zu raw, %zu verified, %d correct (%.0f%%)\n", n, r.raw.size(), r.verified.size(),
              correct, r.verified.empty() ? 0.0 : 100.0 * correct / r.verified.size());
  // A floor against regressions (kNotreDameFloor), not the aim for a
  // changed city (docs/matcher.md#accuracy-on-real-photographs).
  EXPECT_GE(correct, kNotreDameFloor[n].correct) << "pair 1->" << n;
  EXPECT_GE(static_cast<double>(correct), kNotreDameFloor[n].share * static_cast<double>(r.verified.size()))
      << "pair 1->" << n;
}

INSTANTIATE_TEST_SUITE_P(Pairs, MatcherNotreDame, ::testing::Values(2, 3, 4, 5, 6),
                         [](const ::testing::TestParamInfo<int>& i) { return "1to" + std::to_string(i.param); });

// ---- determinism ---------------------------------------------------------------

TEST(MatcherRealData, DeterministicEndToEnd) {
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
