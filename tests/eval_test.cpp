// The evaluator's metrics against hand-computed cases and a statistical check
// of the covariance-consistency measure.
#include <gtest/gtest.h>

#include <array>
#include <cstdlib>
#include <random>

#include "common/error.h"
#include "tests/test_util.h"
#include "tools/eval/evaluation.h"

namespace mavloc {
namespace {

std::vector<FrameTruth> MakeTruth(int n) {
  std::vector<FrameTruth> t(n);
  for (int i = 0; i < n; ++i) {
    t[i].frame_id = i;
    t[i].t_s = 0.5 * i;
    t[i].world_from_cam.position = Vec3(683800 + i, 247900, 470);
    t[i].world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody({10.0 * i, -5, 0}));
  }
  return t;
}

PoseRecord OkRow(const FrameTruth& t, const Vec3& offset, double rot_deg) {
  PoseRecord p;
  p.frame_id = t.frame_id;
  p.t_s = t.t_s;
  p.status = PoseStatus::kOk;
  p.source = PoseSource::kGlobal;
  p.has_pose = true;
  p.world_from_cam.position = t.world_from_cam.position + offset;
  p.world_from_cam.world_from_cam = t.world_from_cam.world_from_cam * RotZ(DegToRad(rot_deg));
  p.covariance.setIdentity();
  return p;
}

TEST(Evaluation, RecallGrossAndMissingRows) {
  const auto truth = MakeTruth(10);
  std::vector<PoseRecord> poses;
  poses.push_back(OkRow(truth[0], Vec3(0.1, 0, 0), 1));    // inside every threshold
  poses.push_back(OkRow(truth[1], Vec3(0.4, 0, 0), 4));    // (0.5, 5) and up
  poses.push_back(OkRow(truth[2], Vec3(0, 0.9, 0), 4.5));  // (1, 5) and up
  poses.push_back(OkRow(truth[3], Vec3(0, 0, 4), 9));      // (5, 10)
  poses.push_back(OkRow(truth[4], Vec3(6, 0, 0), 1));      // gross
  PoseRecord failed;
  failed.frame_id = 5;
  failed.status = PoseStatus::kNoMatch;
  poses.push_back(failed);
  // Frames 6..9 have no row at all: a run that ended early, scored as partial.
  EvaluationOptions partial;
  partial.partial = true;
  const FlightMetrics m = EvaluateFlight(truth, poses, "poses.csv", partial);
  EXPECT_EQ(m.frames, 10);
  EXPECT_EQ(m.rows, 6);
  EXPECT_EQ(m.missing_rows, 4);
  EXPECT_EQ(m.ok, 5);
  EXPECT_DOUBLE_EQ(m.recall[0], 0.1);
  EXPECT_DOUBLE_EQ(m.recall[1], 0.2);
  EXPECT_DOUBLE_EQ(m.recall[2], 0.3);
  EXPECT_DOUBLE_EQ(m.recall[3], 0.4);
  EXPECT_DOUBLE_EQ(m.gross_error_rate, 0.2);
  EXPECT_EQ(m.status_counts[static_cast<int>(PoseStatus::kNoMatch)], 1);
  EXPECT_NEAR(m.median_position_m, 0.9, 1e-9);
  EXPECT_NEAR(m.rotation_errors_deg[3], 9, 1e-9);
}

TEST(Evaluation, RefusesUnknownAndRepeatedFrames) {
  const auto truth = MakeTruth(3);
  std::vector<PoseRecord> poses{OkRow(truth[0], Vec3::Zero(), 0)};
  poses.push_back(poses[0]);
  EXPECT_THROW(EvaluateFlight(truth, poses, "p.csv"), InputError);
  poses.pop_back();
  poses.push_back(OkRow(truth[1], Vec3::Zero(), 0));
  poses.back().frame_id = 99;
  try {
    EvaluateFlight(truth, poses, "p.csv");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("(frame_id 99): the frame is not in the ground truth"), std::string::npos);
  }
}

TEST(Evaluation, ConsistencyOfGaussianErrorsIsNinetyFivePercent) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  const int n = 4000;
  const auto truth = MakeTruth(n);
  Eigen::Matrix3d l;
  l << 1.2, 0, 0, 0.5, 1.5, 0, 0.3, -0.2, 2.2;  // a correlated covariance L L^T
  std::vector<PoseRecord> honest, overconfident;
  for (int i = 0; i < n; ++i) {
    const Vec3 e = l * Vec3(g(rng), g(rng), g(rng));
    PoseRecord p = OkRow(truth[i], e, 0);
    p.covariance.topLeftCorner<3, 3>() = l * l.transpose();
    honest.push_back(p);
    p.covariance.topLeftCorner<3, 3>() = 0.25 * l * l.transpose();
    overconfident.push_back(p);
  }
  const double c = EvaluateFlight(truth, honest).covariance_consistency;
  EXPECT_NEAR(c, 0.95, 0.015);
  EXPECT_LT(EvaluateFlight(truth, overconfident).covariance_consistency, 0.6);
}

// A track that is honest right after its fixes and overconfident while it
// dead-reckons: the overall share hides it, the phases show it.
TEST(Evaluation, ConsistencyByPhaseSinceTheLastGlobalFix) {
  const uint64_t seed = testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  const int n = 6000;
  const auto truth = MakeTruth(n);  // 2 frames per second
  std::vector<PoseRecord> poses;
  std::array<int, kNumTrackPhases> expected_frames{};
  for (int i = 0; i < n; ++i) {
    // A global fix every 30 s (60 frames); the track between them.
    const int k = i % 60;
    const double since = 0.5 * k;
    PoseRecord p = OkRow(truth[i], Vec3(g(rng), g(rng), g(rng)), 0);
    if (k > 0) p.source = PoseSource::kTracked;
    // Overconfident (a quarter of the true variance) only beyond 5 s.
    if (since > 5.0) p.covariance.topLeftCorner<3, 3>() *= 0.25;
    poses.push_back(p);
    ++expected_frames[static_cast<int>(PhaseOf(p.source, since))];
  }
  const FlightMetrics m = EvaluateFlight(truth, poses);
  for (int k = 0; k < kNumTrackPhases; ++k)
    EXPECT_EQ(m.consistency_by_phase[k].frames, expected_frames[k]) << ToString(static_cast<TrackPhase>(k));
  EXPECT_EQ(expected_frames[0], n / 60);
  EXPECT_EQ(expected_frames[1], 2 * n / 60);     // 0.5 and 1.0 s
  EXPECT_EQ(expected_frames[4], 19 * n / 60);    // 20.5 .. 29.5 s
  EXPECT_NEAR(m.consistency_by_phase[0].share(), 0.95, 0.07);
  EXPECT_NEAR(m.consistency_by_phase[1].share(), 0.95, 0.05);
  EXPECT_NEAR(m.consistency_by_phase[2].share(), 0.95, 0.025);
  EXPECT_LT(m.consistency_by_phase[3].share(), 0.6);
  EXPECT_LT(m.consistency_by_phase[4].share(), 0.6);
  const std::string table = FormatMetricsTable(m, "flight");
  EXPECT_NE(table.find("consistency, tracked, 5-20 s after"), std::string::npos) << table;
  const std::string json = FormatMetricsJson(m, "flight");
  EXPECT_NE(json.find("\"frames_tracked_beyond_20s\": " + std::to_string(expected_frames[4])), std::string::npos)
      << json;
  EXPECT_EQ(json.back(), '\n');
}

TEST(Evaluation, SingularCovarianceCountsAsInconsistent) {
  const auto truth = MakeTruth(1);
  PoseRecord p = OkRow(truth[0], Vec3(0.01, 0, 0), 0);
  p.covariance.setZero();
  EXPECT_EQ(EvaluateFlight(truth, {p}).covariance_consistency, 0.0);
}

TEST(Evaluation, QuantileInterpolates) {
  EXPECT_DOUBLE_EQ(Quantile({3, 1, 2}, 0.5), 2);
  EXPECT_DOUBLE_EQ(Quantile({0, 10}, 0.95), 9.5);
  EXPECT_DOUBLE_EQ(Quantile({}, 0.5), 0);
}

TEST(Evaluation, CommandLineToolPrintsTheTable) {
  testing::ScratchDir dir("eval");
  std::filesystem::create_directories(dir.path() / "groundtruth" / "flights");
  const auto truth = MakeTruth(4);
  WriteFrameTruth(dir.File("groundtruth/flights/f1.csv"), truth);
  WritePoses(dir.File("poses.csv"), {OkRow(truth[0], Vec3(0.1, 0, 0), 1)});
  const std::string cmd = std::string(MAVLOC_BIN_DIR) + "/mavloc-eval --dataset " + dir.path().string() +
                          " --flight f1 --poses " + dir.File("poses.csv") + " --partial --json " + dir.File("m.json") +
                          " > " + dir.File("out.txt") + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const std::string out = testing::ReadText(dir.File("out.txt"));
  EXPECT_NE(out.find("recall@(0.25 m, 2 deg) | 25.0%"), std::string::npos) << out;
  EXPECT_NE(testing::ReadText(dir.File("m.json")).find("\"recall_0.25m_2deg\": 0.250000"), std::string::npos);
  // A flight without ground truth: one clear message, exit 1.
  const std::string bad = std::string(MAVLOC_BIN_DIR) + "/mavloc-eval --dataset " + dir.path().string() +
                          " --flight nope --poses " + dir.File("poses.csv") + " > " + dir.File("err.txt") + " 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  EXPECT_NE(testing::ReadText(dir.File("err.txt")).find("no ground truth for flight 'nope'"), std::string::npos);
}

}  // namespace
}  // namespace mavloc
