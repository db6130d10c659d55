// End to end on the tiny synthetic world: synthesize (seed 1, the README's
// sample seed), build the tile with the product's default options, localize
// the flight with mavloc-localize exactly as a user runs it, and score it
// against the ground truth with the evaluator of mavloc-eval.
//
// Global fixes alone (tracking off) reach 23 of tiny's 30 frames within
// (0.5 m, 5 deg) with no gross error; the bounds below sit a few frames under
// that, so that a regression fails while small differences between OpenCV
// versions do not. The accuracy the system is held to is measured on the
// larger small and zurich worlds (docs/status.md). With tracking on (the
// default profile) the fused path is held to the tracking accuracy: position
// RMSE <= 1 m, worst <= 3 m, yaw RMSE <= 2 deg (measured 0.19 m, 0.48 m,
// 1.01 deg).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "builder/pipeline.h"
#include "common/dataset_io.h"
#include "tests/support/alloc_counter.h"
#include "tests/test_util.h"
#include "tests/tiny_world.h"
#include "tools/eval/eval_plots.h"
#include "tools/eval/evaluation.h"
#include "tools/synth/generator.h"

namespace fs = std::filesystem;

namespace mavloc {
namespace {

using testing::TinyWorld;
using testing::World;

// Runs mavloc-localize on the flight; returns the scored metrics (and the
// rows, if poses is given).
FlightMetrics LocalizeAndScore(const World& world, const std::string& profile_text, const std::string& tag,
                               std::vector<PoseRecord>* poses_out = nullptr) {
  testing::ScratchDir scratch("e2e_" + tag);
  const std::string profile = scratch.File("profile.yaml");
  testing::WriteText(profile, "%YAML:1.0\n---\n" + profile_text);
  const std::string poses = scratch.File("poses.csv");
  const std::string cmd = (fs::path(MAVLOC_BIN_DIR) / "mavloc-localize").string() + " --db " + world.tile +
                          " --flight " + world.dataset + "/flights/flight_00 --out " + poses + " --profile " +
                          profile + " --deterministic > " + scratch.File("log.txt") + " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << testing::ReadText(scratch.File("log.txt"));
  const auto truth = ReadFrameTruth(world.dataset + "/groundtruth/flights/flight_00.csv");
  const std::vector<PoseRecord> rows = ReadPoses(poses);
  const FlightMetrics m = EvaluateFlight(truth, rows, poses);
  std::cerr << FormatMetricsTable(m, tag);
  if (poses_out) *poses_out = rows;
  return m;
}

TEST(EndToEnd, TinyGlobalFixesWithTheGpsPrior) {
  const World& world = TinyWorld();
  const FlightMetrics m = LocalizeAndScore(world, "tracking: 0\n", "global_fixes_gps_prior");
  EXPECT_EQ(m.missing_rows, 0);
  EXPECT_EQ(m.rows, m.frames);
  // A guard against regressions (see the header): at least 17 of the 30
  // frames within (0.5 m, 5 deg) (recall[1]) and 19 within (5 m, 10 deg)
  // (recall[3]), at most 2 gross errors.
  EXPECT_GE(m.recall[1], 17.0 / 30 - 1e-9);
  EXPECT_GE(m.recall[3], 19.0 / 30 - 1e-9);
  EXPECT_GE(m.ok, 19);
  EXPECT_LE(m.gross_error_rate * m.ok, 2.0 + 1e-9);
  // Consistent only with the tile's model error in the covariance (profile
  // model_position_sigma_m): the PnP covariance alone cannot contain it.
  EXPECT_GE(m.covariance_consistency, 0.7);
}

// With the product's default profile (tracking on), every frame after the
// first pose has one, the fused path is within the tracking accuracy
// (position RMSE <= 1 m, worst <= 3 m, yaw RMSE <= 2 deg), and no
// fused position is inside a building's footprint where the drone is not.
// The first two frames come before any fix. Covariance consistency is not
// asserted on tiny: each of its 28 tracked frames moves it by 3.6 points.
TEST(EndToEnd, TinyTrackingGivesEveryFrameAPose) {
  const World& world = TinyWorld();
  std::vector<PoseRecord> rows;
  const FlightMetrics m = LocalizeAndScore(world, "tracking: 1\n", "tracking", &rows);
  ASSERT_EQ(m.rows, m.frames);
  const auto truth = ReadFrameTruth(world.dataset + "/groundtruth/flights/flight_00.csv");
  ASSERT_EQ(truth.size(), rows.size());
  const auto footprints = ReadBuildingFootprints(world.dataset + "/model/cadastral.obj");
  ASSERT_FALSE(footprints.empty());
  auto in_building = [&](const Vec3& p) { return InsideAnyTriangle(p.head<2>(), footprints); };
  size_t first = rows.size();
  for (size_t i = 0; i < rows.size(); ++i)
    if (rows[i].status == PoseStatus::kOk) {
      first = i;
      break;
    }
  ASSERT_LT(first, size_t{5}) << "no pose in the first five frames";
  double sum_sq = 0, worst = 0, sum_sq_yaw = 0;
  int n = 0, inside_wrongly = 0;
  for (size_t i = first; i < rows.size(); ++i) {
    const PoseRecord& r = rows[i];
    EXPECT_EQ(r.status, PoseStatus::kOk) << "frame " << r.frame_id << " after the first pose has none";
    if (r.status != PoseStatus::kOk) continue;
    const Vec3 e = r.world_from_cam.position - truth[i].world_from_cam.position;
    sum_sq += e.squaredNorm();
    worst = std::max(worst, e.norm());
    const double ey = WrapDeg180(r.yaw_deg - truth[i].body.yaw_deg);
    sum_sq_yaw += ey * ey;
    ++n;
    if (in_building(r.world_from_cam.position) && !in_building(truth[i].world_from_cam.position)) ++inside_wrongly;
  }
  // The footprint test itself: the flight is in the streets, a building's
  // roof triangle's centre is inside.
  int truth_inside = 0;
  for (const FrameTruth& t : truth) truth_inside += in_building(t.world_from_cam.position) ? 1 : 0;
  EXPECT_EQ(truth_inside, 0);
  auto area = [](const std::array<Vec2, 3>& t) {
    return std::abs((t[1] - t[0]).x() * (t[2] - t[0]).y() - (t[1] - t[0]).y() * (t[2] - t[0]).x()) / 2;
  };
  const auto& f0 = *std::max_element(footprints.begin(), footprints.end(),
                                     [&](const auto& a, const auto& b) { return area(a) < area(b); });
  ASSERT_GT(area(f0), 1.0);
  EXPECT_TRUE(in_building(Vec3((f0[0].x() + f0[1].x() + f0[2].x()) / 3, (f0[0].y() + f0[1].y() + f0[2].y()) / 3, 0)));
  ASSERT_GT(n, 0);
  const double rmse = std::sqrt(sum_sq / n), yaw_rmse = std::sqrt(sum_sq_yaw / n);
  std::printf("tiny, tracking: %d frames with a pose from frame %zu, RMSE %.2f m, worst %.2f m, yaw RMSE %.2f deg\n", n,
              first, rmse, worst, yaw_rmse);
  EXPECT_LE(rmse, 1.0);
  EXPECT_LE(worst, 3.0);
  EXPECT_LE(yaw_rmse, 2.0);
  EXPECT_EQ(inside_wrongly, 0);
  EXPECT_EQ(m.gross_error_rate, 0.0);
}

// Issue 19 on tiny: the whole mavloc-localize process, counted from outside
// (the allocation counter preloaded, tests/support/alloc_counter.h), with
// the product's default profile (tracking on; --deterministic, so that no
// frame is cut short by a loaded machine) on the flight folder of
// 640 x 360 JPEG frames, one and two threads: after a warm-up of
// kWarmupFrames frames, no frame allocates on the heap outside the JPEG
// decoder. The decoder's own allocations are counted apart and printed
// (docs/runtime.md has them).
TEST(EndToEnd, TinyFlightAllocatesNothingPerSteadyStateFrame) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  constexpr int kWarmupFrames = 10;
  const World& world = TinyWorld();
  for (int threads : {1, 2}) {
    SCOPED_TRACE("--threads " + std::to_string(threads));
    testing::ScratchDir scratch("e2e_alloc");
    const std::string counts = scratch.File("counts.txt");
    const std::string cmd = "MAVLOC_ALLOC_COUNTS=" + counts + " LD_PRELOAD=" + MAVLOC_ALLOC_COUNTER_LIB + " " +
                            (fs::path(MAVLOC_BIN_DIR) / "mavloc-localize").string() + " --db " + world.tile +
                            " --flight " + world.dataset + "/flights/flight_00 --out " + scratch.File("poses.csv") +
                            " --threads " + std::to_string(threads) + " --deterministic > " + scratch.File("log.txt") +
                            " 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << testing::ReadText(scratch.File("log.txt"));
    std::ifstream in(counts);
    std::vector<std::array<long long, 3>> frames;  // frame_id, allocations, decoder allocations
    std::array<long long, 3> f{};
    while (in >> f[0] >> f[1] >> f[2]) frames.push_back(f);
    ASSERT_EQ(frames.size(), ReadFrames(world.dataset + "/flights/flight_00/frames.csv").size());
    // The steady state is the whole chain: most frames end in a pose.
    const std::vector<PoseRecord> rows = ReadPoses(scratch.File("poses.csv"));
    const long ok = std::count_if(rows.begin(), rows.end(), [](const PoseRecord& r) { return r.status == PoseStatus::kOk; });
    EXPECT_GE(ok, static_cast<long>(rows.size()) * 2 / 3);
    // The counter sees the warm-up (so the zeros below are not vacuous).
    EXPECT_GT(frames[0][1], 0);
    long long decoder = 0;
    for (size_t i = kWarmupFrames; i < frames.size(); ++i) {
      EXPECT_EQ(frames[i][1], 0) << "heap allocations in steady-state frame " << frames[i][0];
      decoder += frames[i][2];
    }
    EXPECT_GT(decoder, 0) << "the JPEG decoder's allocations are counted apart";
    std::printf("--threads %d: JPEG decoder %.1f heap allocations per steady-state frame\n", threads,
                static_cast<double>(decoder) / static_cast<double>(frames.size() - kWarmupFrames));
  }
}

}  // namespace
}  // namespace mavloc
