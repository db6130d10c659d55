// Geodesy: pinned figures of docs/design.md#geodesy, seeded round trips over
// Switzerland, the CHENyx06 grid really used, Ballpark and unknown CRSs
// refused, ECEF/ENU, and the mavloc-geo program.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "common/error.h"
#include "common/geodesy.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

constexpr double kCm = 0.01;
constexpr double kMm = 0.001;
// One millimetre of latitude, and of longitude at 46 deg N, in degrees.
constexpr double kMmLatDeg = 1e-3 / 111132.0;
constexpr double kMmLonDeg = 1e-3 / 77000.0;

double Dms(double deg, double min, double sec) { return deg + min / 60.0 + sec / 3600.0; }

// Uniform in [lo, hi) from raw 64-bit output (no std::*_distribution, whose
// output differs between standard libraries), so seeds replay everywhere.
double Uniform(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0);
}

// Random LV03 points over Switzerland's bounding box, with heights.
std::vector<Vec3> RandomLv03(uint64_t seed, int n) {
  std::mt19937_64 rng(seed);
  std::vector<Vec3> pts;
  for (int i = 0; i < n; ++i) {
    pts.emplace_back(Uniform(rng, 485000, 835000), Uniform(rng, 75000, 295000), Uniform(rng, 190, 4600));
  }
  return pts;
}

template <typename F>
std::string ErrorOf(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// ---- pinned figures (docs/design.md#geodesy) --------------------------------

TEST(Geodesy, SwisstopoExampleToLv03) {
  // swisstopo's documented point, with its ellipsoidal height 650.60 m:
  // PROJ gives LV03 700000.01, 100000.02 (docs/design.md#geodesy).
  const Geodesy lv03(kCrsLv03);
  const Vec3 p = lv03.WorldFromWgs84(Dms(46, 2, 38.87), Dms(8, 43, 49.79), 650.60);
  EXPECT_NEAR(p.x(), 700000.01, kCm);
  EXPECT_NEAR(p.y(), 100000.02, kCm);
  EXPECT_DOUBLE_EQ(p.z(), 650.60);  // heights pass through
  // Pinned to the tenth of a millimetre against what PROJ 9.1 gives.
  EXPECT_NEAR(p.x(), 700000.0096, 1e-4);
  EXPECT_NEAR(p.y(), 100000.0223, 1e-4);
}

TEST(Geodesy, EthZurich) {
  const Geodesy lv95(kCrsLv95), lv03(kCrsLv03);
  const Vec3 p95 = lv95.WorldFromWgs84(47.376645, 8.548712, 0);
  EXPECT_NEAR(p95.x(), 2683833.804, kCm);
  EXPECT_NEAR(p95.y(), 1247904.747, kCm);
  const Vec3 p03 = lv03.WorldFromWgs84(47.376645, 8.548712, 0);
  EXPECT_NEAR(p03.x(), 683833.804, kCm);
  EXPECT_NEAR(p03.y(), 247904.747, kCm);
  EXPECT_EQ(lv95.world_crs(), "EPSG:2056");
  EXPECT_EQ(lv03.world_crs(), "EPSG:21781");
}

TEST(Geodesy, BernOldObservatoryIsTheLv03Origin) {
  const Geodesy lv03(kCrsLv03);
  const Vec3 llh = lv03.Wgs84FromWorld(Vec3(600000, 200000, 0));
  // Plausible: Bern's old observatory is at about 46.951 N, 7.438 E.
  EXPECT_NEAR(llh.x(), 46.951, 0.001);
  EXPECT_NEAR(llh.y(), 7.438, 0.001);
  // Pinned from PROJ 9.1 (CH1903 -> WGS84 3-parameter shift), to ~1 mm:
  // the exact inverse of the forward conversion. (PROJ's own inverse, e.g.
  // cs2cs, gives 46.9510827719, 7.4386324209, 1.3 mm away: geodesy.cpp.)
  EXPECT_NEAR(llh.x(), 46.9510827616, kMmLatDeg);
  EXPECT_NEAR(llh.y(), 7.4386324135, kMmLonDeg);
  EXPECT_LT((lv03.WorldFromWgs84(llh.x(), llh.y(), 0) - Vec3(600000, 200000, 0)).norm(), 1e-6);
  // WGS84 -> LV95 uses the same datum shift parameters, so the LV95 origin
  // 2600000 / 1200000 is the same point.
  const Geodesy lv95(kCrsLv95);
  const Vec3 llh95 = lv95.Wgs84FromWorld(Vec3(2600000, 1200000, 0));
  EXPECT_NEAR(llh95.x(), llh.x(), kMmLatDeg);
  EXPECT_NEAR(llh95.y(), llh.y(), kMmLonDeg);
}

TEST(Geodesy, Lv03ToLv95PinnedAtTheSwisstopoPoint) {
  const SwissGridConverter swiss;
  const Vec3 p = swiss.Lv95FromLv03(Vec3(700000, 100000, 12.5));
  // PROJ 9.1 with CHENyx06a: ~1.05 m south of the pure shift here.
  EXPECT_NEAR(p.x(), 2700000.0398, 1e-3);
  EXPECT_NEAR(p.y(), 1099998.9548, 1e-3);
  EXPECT_DOUBLE_EQ(p.z(), 12.5);
}

// ---- round trips ------------------------------------------------------------

TEST(Geodesy, RoundTripsThroughWgs84ToOneMillimetre) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const Geodesy lv03(kCrsLv03), lv95(kCrsLv95);
  for (const Vec3& w03 : RandomLv03(seed, 400)) {
    // LV03 -> WGS84 -> LV03.
    const Vec3 llh = lv03.Wgs84FromWorld(w03);
    ASSERT_TRUE(llh.allFinite()) << w03.transpose();
    const Vec3 back03 = lv03.WorldFromWgs84(llh.x(), llh.y(), llh.z());
    // Exact inverse: far below the required millimetre (measured ~1e-8 m).
    ASSERT_LT((back03 - w03).norm(), 1e-6) << w03.transpose();
    // WGS84 -> LV95 -> WGS84.
    const Vec3 w95 = lv95.WorldFromWgs84(llh.x(), llh.y(), llh.z());
    const Vec3 llh2 = lv95.Wgs84FromWorld(w95);
    ASSERT_NEAR(llh2.x(), llh.x(), kMmLatDeg) << w03.transpose();
    ASSERT_NEAR(llh2.y(), llh.y(), kMmLonDeg) << w03.transpose();
    ASSERT_NEAR(llh2.z(), llh.z(), kMm);
    // Through WGS84 both CRSs share the datum shift: exactly the pure offset.
    EXPECT_NEAR(w95.x() - w03.x(), 2000000.0, kMm);
    EXPECT_NEAR(w95.y() - w03.y(), 1000000.0, kMm);
  }
}

TEST(Geodesy, Lv03Lv95RoundTripAndNotAPureShift) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const SwissGridConverter swiss;
  double max_off_shift_m = 0;
  for (const Vec3& w03 : RandomLv03(seed, 400)) {
    const Vec3 w95 = swiss.Lv95FromLv03(w03);
    ASSERT_TRUE(w95.allFinite()) << w03.transpose();
    const Vec3 back = swiss.Lv03FromLv95(w95);
    ASSERT_LT((back - w03).norm(), kMm) << w03.transpose();  // measured ~1e-8 m
    const Vec3 shift(2000000, 1000000, 0);
    const double off = (w95 - (w03 + shift)).norm();
    max_off_shift_m = std::max(max_off_shift_m, off);
    // CHENyx06 differs from the shift by up to ~1.6 m inside Switzerland,
    // 1.99 m at the worst corner of this bounding box (measured).
    EXPECT_LT(off, 2.5) << w03.transpose();
  }
  // The grid is used: somewhere the difference is far beyond rounding.
  EXPECT_GT(max_off_shift_m, 0.5);
  RecordProperty("max_off_pure_shift_m", std::to_string(max_off_shift_m));
}

TEST(Geodesy, BatchEqualsSinglePoint) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const Geodesy lv03(kCrsLv03);
  const SwissGridConverter swiss;
  const std::vector<Vec3> world = RandomLv03(seed, 50);
  std::vector<Vec3> llh(world.size()), lv95(world.size());
  lv03.Wgs84FromWorld(world.data(), world.size(), llh.data());
  swiss.Lv95FromLv03(world.data(), world.size(), lv95.data());
  std::vector<double> lat, lon, h;
  for (const Vec3& p : llh) lat.push_back(p.x()), lon.push_back(p.y()), h.push_back(p.z());
  std::vector<Vec3> again(world.size());
  lv03.WorldFromWgs84(lat.data(), lon.data(), h.data(), world.size(), again.data());
  for (size_t i = 0; i < world.size(); ++i) {
    EXPECT_EQ(llh[i], lv03.Wgs84FromWorld(world[i]));
    EXPECT_EQ(lv95[i], swiss.Lv95FromLv03(world[i]));
    EXPECT_EQ(again[i], lv03.WorldFromWgs84(lat[i], lon[i], h[i]));
    EXPECT_LT((again[i] - world[i]).norm(), kMm);
  }
  std::vector<Vec3> back(world.size());
  swiss.Lv03FromLv95(lv95.data(), lv95.size(), back.data());
  for (size_t i = 0; i < world.size(); ++i) EXPECT_LT((back[i] - world[i]).norm(), kMm);
}

TEST(Geodesy, FailedPointsAreNaNNotExceptions) {
  const Geodesy lv03(kCrsLv03);
  EXPECT_FALSE(lv03.WorldFromWgs84(std::nan(""), 8.5, 0).allFinite());
  EXPECT_FALSE(lv03.Wgs84FromWorld(Vec3(INFINITY, 200000, 0)).allFinite());
  // The object still works afterwards.
  EXPECT_NEAR(lv03.WorldFromWgs84(47.376645, 8.548712, 0).x(), 683833.804, kCm);
}

TEST(Geodesy, SameResultsFromSeveralThreads) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const Geodesy lv95(kCrsLv95);
  const std::vector<Vec3> world = RandomLv03(seed, 200);
  std::vector<Vec3> serial;
  for (const Vec3& p : world) serial.push_back(lv95.Wgs84FromWorld(p + Vec3(2e6, 1e6, 0)));
  std::vector<std::vector<Vec3>> parallel(3, std::vector<Vec3>(world.size()));
  std::vector<std::thread> threads;
  for (auto& out : parallel) {
    threads.emplace_back([&, o = &out] {
      for (size_t i = 0; i < world.size(); ++i) (*o)[i] = lv95.Wgs84FromWorld(world[i] + Vec3(2e6, 1e6, 0));
    });
  }
  for (auto& t : threads) t.join();
  for (const auto& out : parallel) EXPECT_EQ(out, serial);
}

// ---- refusals ---------------------------------------------------------------

TEST(Geodesy, RefusesUnsupportedCrs) {
  for (const char* crs : {"EPSG:3857", "EPSG:4326", "EPSG:32632", "LV03", ""}) {
    const std::string msg = ErrorOf([&] { Geodesy g(crs); });
    EXPECT_NE(msg.find("unsupported world CRS"), std::string::npos) << crs << ": " << msg;
  }
  // Case and spaces do not matter.
  EXPECT_EQ(Geodesy(" epsg:21781 ").world_crs(), "EPSG:21781");
  const std::string unknown = ErrorOf([] { CrsTransform t("EPSG:99999", kCrsLv95); });
  EXPECT_NE(unknown.find("EPSG:99999"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("does not know"), std::string::npos) << unknown;
}

TEST(Geodesy, RefusesBallparkOperations) {
  // A compound CRS with LN02 heights from 3D WGS84: PROJ's only usable
  // candidates here are "Ballpark" (~160 m off in height, docs/design.md#geodesy).
  const std::string msg = ErrorOf([] { CrsTransform t("EPSG:4979", "EPSG:21781+5728"); });
  EXPECT_NE(msg.find("no acceptable operation"), std::string::npos) << msg;
  EXPECT_NE(msg.find("Ballpark"), std::string::npos) << msg;
  // The chosen operations of the supported conversions are never Ballpark.
  const Geodesy lv03(kCrsLv03);
  const SwissGridConverter swiss;
  EXPECT_EQ(lv03.transform().operation_name().find("Ballpark"), std::string::npos);
  EXPECT_EQ(swiss.transform().operation_name().find("Ballpark"), std::string::npos);
}

TEST(Geodesy, SwissConverterUsesTheChenyx06Grid) {
  const SwissGridConverter swiss;
  const CrsTransform& t = swiss.transform();
  EXPECT_NE(t.operation_definition().find("hgridshift"), std::string::npos) << t.operation_definition();
  EXPECT_NE(t.grids_used().find("CHENyx06"), std::string::npos) << t.grids_used();
  EXPECT_NEAR(t.accuracy_m(), 0.2, 1e-9);
}

// Scoped environment variable (tests are single-threaded here).
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old, had_ = true;
    setenv(name, value.c_str(), 1);
  }
  ~ScopedEnv() { had_ ? setenv(name_, old_.c_str(), 1) : unsetenv(name_); }

 private:
  const char* name_;
  std::string old_;
  bool had_ = false;
};

TEST(Geodesy, WithoutTheGridLinksLv03Lv95IsRefusedNotShifted) {
  // Point MAVLOC_PROJ_DIR at an empty directory: PROJ's own data dir holds
  // the grids only under Debian's names, so no CHENyx06 is found and the
  // converter must refuse rather than fall back to the pure shift.
  const testing::ScratchDir empty("geo_nogrid");
  const ScopedEnv env("MAVLOC_PROJ_DIR", empty.path().string());
  EXPECT_EQ(ProjGridDirectory(), empty.path().string());
  const std::string msg = ErrorOf([] { SwissGridConverter s; });
  if (msg.empty()) {
    GTEST_SKIP() << "PROJ finds a CHENyx06 grid under its own name on this machine";
  }
  EXPECT_NE(msg.find("grid not found"), std::string::npos) << msg;
  EXPECT_NE(msg.find("CHENyx06a"), std::string::npos) << msg;
  EXPECT_NE(msg.find("MAVLOC_PROJ_DIR"), std::string::npos) << msg;
}

// ---- ECEF and ENU ---------------------------------------------------------------

TEST(Geodesy, EcefKnownPointsAndRoundTrip) {
  const Vec3 equator = EcefFromWgs84(0, 0, 0);
  EXPECT_NEAR(equator.x(), 6378137.0, 1e-6);
  EXPECT_NEAR(equator.y(), 0, 1e-6);
  const Vec3 pole = EcefFromWgs84(90, 0, 0);
  EXPECT_NEAR(pole.z(), 6356752.314245, 1e-5);
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  for (int i = 0; i < 500; ++i) {
    const double lat = Uniform(rng, -89.9, 89.9), lon = Uniform(rng, -180, 180), h = Uniform(rng, -100, 9000);
    const Vec3 llh = Wgs84FromEcef(EcefFromWgs84(lat, lon, h));
    ASSERT_NEAR(llh.x(), lat, 1e-10);
    ASSERT_NEAR(llh.y(), lon, 1e-10);
    ASSERT_NEAR(llh.z(), h, 1e-6);
  }
}

TEST(Geodesy, LocalEnuAxesAndRoundTrip) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  const LocalEnuFrame enu(47.376645, 8.548712, 480.0);
  EXPECT_LT(enu.EnuFromWgs84(47.376645, 8.548712, 480.0).norm(), 1e-6);
  // 0.001 deg north is ~111 m North; up is up.
  const Vec3 north = enu.EnuFromWgs84(47.377645, 8.548712, 480.0);
  EXPECT_NEAR(north.x(), 0, 1e-6);
  EXPECT_NEAR(north.y(), 111.2, 0.3);
  EXPECT_LT(north.z(), 0);  // the Earth curves away below the tangent plane
  EXPECT_GT(enu.EnuFromWgs84(47.376645, 8.549712, 480.0).x(), 70);  // east
  EXPECT_NEAR(enu.EnuFromWgs84(47.376645, 8.548712, 490.0).z(), 10, 1e-6);
  EXPECT_TRUE((enu.ecef_from_enu().transpose() * enu.ecef_from_enu()).isIdentity(1e-12));
  EXPECT_NEAR(enu.ecef_from_enu().determinant(), 1.0, 1e-12);
  std::mt19937_64 rng(seed);
  for (int i = 0; i < 500; ++i) {
    const Vec3 p(Uniform(rng, -5000, 5000), Uniform(rng, -5000, 5000), Uniform(rng, -200, 1000));
    const Vec3 llh = enu.Wgs84FromEnu(p);
    ASSERT_LT((enu.EnuFromWgs84(llh.x(), llh.y(), llh.z()) - p).norm(), 1e-6) << p.transpose();
    ASSERT_LT((enu.EnuFromEcef(enu.EcefFromEnu(p)) - p).norm(), 1e-6);
  }
  EXPECT_NE(ErrorOf([] { LocalEnuFrame bad(95, 0, 0); }), "");
}

// ---- the mavloc-geo program -------------------------------------------------------

struct RunResult {
  int exit_code;
  std::string out, err;
};

RunResult RunGeo(const std::string& args, const std::string* stdin_text = nullptr) {
  const testing::ScratchDir dir("geo_tool");
  std::string cmd = std::string("'") + MAVLOC_BIN_DIR + "/mavloc-geo' " + args;
  if (stdin_text) {
    testing::WriteText(dir.File("in.csv"), *stdin_text);
    cmd += " < '" + dir.File("in.csv") + "'";
  }
  cmd += " > '" + dir.File("out") + "' 2> '" + dir.File("err") + "'";
  const int status = std::system(cmd.c_str());
  RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = testing::ReadText(dir.File("out"));
  r.err = testing::ReadText(dir.File("err"));
  return r;
}

TEST(GeoTool, CommandLine) {
  const RunResult r = RunGeo("--from wgs84 --to lv03 47.376645 8.548712 0");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  double e = 0, n = 0, h = -1;
  ASSERT_EQ(std::sscanf(r.out.c_str(), "%lf %lf %lf", &e, &n, &h), 3) << r.out;
  EXPECT_NEAR(e, 683833.804, kCm);
  EXPECT_NEAR(n, 247904.747, kCm);
  EXPECT_EQ(h, 0.0);
  const RunResult back = RunGeo("--from lv95 --to wgs84 2600000 1200000");
  ASSERT_EQ(back.exit_code, 0) << back.err;
  EXPECT_EQ(back.out, "46.9510827616 7.4386324135 0.0000\n");
  const RunResult swiss = RunGeo("--from lv03 --to lv95 700000 100000");
  EXPECT_EQ(swiss.out, "2700000.0398 1099998.9548 0.0000\n");
}

TEST(GeoTool, CsvOnStdin) {
  const std::string in = "id,lat,lon,h\neth,47.376645,8.548712,0\nnoheight,46.95,7.44,\n";
  const RunResult r = RunGeo("--from wgs84 --to lv95", &in);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.substr(0, r.out.find('\n')), "id,E,N,U");
  EXPECT_NE(r.out.find("eth,2683833.80"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(",\n", r.out.find("noheight")), std::string::npos) << r.out;  // empty height kept
  // And back through LV03 with the grid: round trip to 1 mm in the output.
  const std::string lv95 = "E,N\n2683833.8038,1247904.7468\n";
  const RunResult to03 = RunGeo("--from lv95 --to lv03", &lv95);
  ASSERT_EQ(to03.exit_code, 0) << to03.err;
  const std::string lv03 = to03.out;
  const RunResult again = RunGeo("--from lv03 --to lv95", &lv03);
  EXPECT_EQ(again.out, lv95) << to03.out;
}

TEST(GeoTool, BadInputAndBadUsage) {
  const std::string bad = "lat,lon,h\n47.3,8.5,0\n47.3,abc,0\n";
  const RunResult r = RunGeo("--from wgs84 --to lv03", &bad);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("stdin:3:2"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("'abc' is not a number"), std::string::npos) << r.err;
  EXPECT_EQ(r.out, "");  // nothing half-written
  const std::string range = "lat,lon\n97,8\n";
  EXPECT_NE(RunGeo("--from wgs84 --to lv03", &range).err.find("stdin:2:1"), std::string::npos);
  const std::string missing = "E,N\n1,2\n";
  EXPECT_NE(RunGeo("--from wgs84 --to lv03", &missing).err.find("missing column 'lat'"), std::string::npos);
  const RunResult usage = RunGeo("--from wgs84 47 8");
  EXPECT_EQ(usage.exit_code, 2);
  EXPECT_NE(usage.err.find("--from and --to are required"), std::string::npos) << usage.err;
  EXPECT_EQ(RunGeo("--from mars --to lv03 1 2").exit_code, 2);
  EXPECT_EQ(RunGeo("--from wgs84 --to lv03 1 2 3 4").exit_code, 2);
  const RunResult help = RunGeo("--help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("lat, lon"), std::string::npos);
}

}  // namespace
}  // namespace mavloc
