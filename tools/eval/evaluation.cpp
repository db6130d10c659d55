#include "tools/eval/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <unordered_map>

#include "common/error.h"

namespace mavloc {

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - lo) * (v[hi] - v[lo]);
}

const char* ToString(TrackPhase phase) {
  static const char* const kNames[kNumTrackPhases] = {"global fix", "tracked, <= 1 s after a global fix",
                                                      "tracked, 1-5 s after", "tracked, 5-20 s after",
                                                      "tracked, > 20 s after (or none)"};
  return kNames[static_cast<int>(phase)];
}

TrackPhase PhaseOf(PoseSource source, double since_s) {
  if (source == PoseSource::kGlobal) return TrackPhase::kGlobalFix;
  if (since_s <= 1.0) return TrackPhase::kUpTo1s;
  if (since_s <= 5.0) return TrackPhase::kUpTo5s;
  if (since_s <= 20.0) return TrackPhase::kUpTo20s;
  return TrackPhase::kBeyond20s;
}

FlightMetrics EvaluateFlight(const std::vector<FrameTruth>& truth, const std::vector<PoseRecord>& poses,
                             const std::string& poses_path, const EvaluationOptions& options) {
  FlightMetrics m;
  m.frames = static_cast<int>(truth.size());
  std::unordered_map<long long, size_t> truth_index;
  for (size_t i = 0; i < truth.size(); ++i) truth_index[truth[i].frame_id] = i;
  std::vector<char> seen(truth.size(), 0);
  std::vector<double> ms;
  std::array<int, 4> hits{};
  int gross = 0, consistent = 0;
  // Each row's frame in the truth; unknown, repeated and (in flight order)
  // reversed rows are refused before gaps, so that a reversed table is
  // called reversed.
  std::vector<size_t> index(poses.size());
  const auto where = [&](size_t row) {
    return "row " + std::to_string(row + 1) + " (frame_id " + std::to_string(poses[row].frame_id) + "): ";
  };
  for (size_t row = 0; row < poses.size(); ++row) {
    auto it = truth_index.find(poses[row].frame_id);
    if (it == truth_index.end()) throw InputError(poses_path, where(row) + "the frame is not in the ground truth");
    if (seen[it->second]) throw InputError(poses_path, where(row) + "the frame appears twice");
    seen[it->second] = 1;
    index[row] = it->second;
    if (options.rows_in_flight_order && row > 0 && index[row] < index[row - 1])
      throw InputError(poses_path, where(row) + "out of the flight's order (after frame_id " +
                                       std::to_string(poses[row - 1].frame_id) + ")");
  }
  for (size_t row = 0; options.rows_in_flight_order && row < poses.size(); ++row) {
    const size_t expected = row == 0 ? 0 : index[row - 1] + 1;
    if (index[row] != expected)
      throw InputError(poses_path, where(row) + std::to_string(index[row] - expected) +
                                       " frame(s) before it have no row (from frame_id " +
                                       std::to_string(truth[expected].frame_id) + ")");
  }
  // A tracked pose before any global fix (a prior-only start) counts as
  // beyond 20 s: nothing bounds it.
  double last_global_s = -std::numeric_limits<double>::infinity();
  for (size_t row = 0; row < poses.size(); ++row) {
    const PoseRecord& p = poses[row];
    const auto it = truth_index.find(p.frame_id);
    ++m.rows;
    ++m.status_counts[static_cast<int>(p.status)];
    ms.push_back(p.ms);
    if (p.status != PoseStatus::kOk || !p.has_pose) continue;
    ++m.ok;
    if (p.source == PoseSource::kGlobal) ++m.ok_global;
    if (p.source == PoseSource::kTracked) ++m.ok_tracked;
    const Pose& t = truth[it->second].world_from_cam;
    const Vec3 err = p.world_from_cam.position - t.position;
    const double dp = err.norm();
    const double da = RotationAngleDeg(t.world_from_cam, p.world_from_cam.world_from_cam);
    for (size_t k = 0; k < kRecallThresholds.size(); ++k)
      if (dp <= kRecallThresholds[k].position_m && da <= kRecallThresholds[k].rotation_deg) ++hits[k];
    if (dp > 5.0 || da > 10.0) ++gross;
    // Inside the 95% ellipsoid of the reported (E, N, U) covariance? A
    // singular or non-positive covariance claims certainty it cannot have:
    // it counts as outside.
    const Eigen::Matrix3d cov = p.covariance.topLeftCorner<3, 3>();
    Eigen::LLT<Eigen::Matrix3d> llt(cov);
    double d2 = std::numeric_limits<double>::infinity();
    if (llt.info() == Eigen::Success && cov.allFinite()) d2 = err.dot(llt.solve(err));
    if (d2 <= kChi2_3dof_95) ++consistent;
    const double t_s = truth[it->second].t_s;
    if (p.source == PoseSource::kGlobal) last_global_s = t_s;
    PhaseConsistency& phase = m.consistency_by_phase[static_cast<int>(PhaseOf(p.source, t_s - last_global_s))];
    ++phase.frames;
    phase.inside += d2 <= kChi2_3dof_95;
    m.ok_frame_ids.push_back(p.frame_id);
    m.position_errors_m.push_back(dp);
    m.rotation_errors_deg.push_back(da);
    m.mahalanobis_sq.push_back(d2);
  }
  for (char s : seen) m.missing_rows += s ? 0 : 1;
  if (options.rows_in_flight_order && !options.partial && m.missing_rows > 0)
    throw InputError(poses_path, std::to_string(m.missing_rows) + " frame(s) after the last row (frame_id " +
                                     (poses.empty() ? std::string("none") : std::to_string(poses.back().frame_id)) +
                                     ") have no row: a run that ended early (score it with --partial)");
  for (size_t k = 0; k < hits.size(); ++k) m.recall[k] = m.frames ? double(hits[k]) / m.frames : 0;
  m.gross_error_rate = m.ok ? double(gross) / m.ok : 0;
  m.covariance_consistency = m.ok ? double(consistent) / m.ok : 0;
  m.median_position_m = Quantile(m.position_errors_m, 0.5);
  m.p95_position_m = Quantile(m.position_errors_m, 0.95);
  m.median_rotation_deg = Quantile(m.rotation_errors_deg, 0.5);
  m.p95_rotation_deg = Quantile(m.rotation_errors_deg, 0.95);
  m.median_ms = Quantile(ms, 0.5);
  m.p99_ms = Quantile(ms, 0.99);
  return m;
}

namespace {
std::string Line(const char* fmt, double a, double b = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, fmt, a, b);
  return buf;
}
}  // namespace

std::string FormatMetricsTable(const FlightMetrics& m, const std::string& title) {
  std::string s = "| " + title + " | value |\n|---|---|\n";
  s += "| frames (rows, missing) | " + std::to_string(m.frames) + " (" + std::to_string(m.rows) + ", " +
       std::to_string(m.missing_rows) + ") |\n";
  s += "| status ok (global, tracked) | " + std::to_string(m.ok) + " (" + std::to_string(m.ok_global) + ", " +
       std::to_string(m.ok_tracked) + ") |\n";
  for (size_t k = 0; k < kRecallThresholds.size(); ++k)
    s += Line("| recall@(%.2f m, ", kRecallThresholds[k].position_m) +
         Line("%.0f deg) | ", kRecallThresholds[k].rotation_deg) + Line("%.1f%% |\n", 100 * m.recall[k]);
  s += Line("| gross error rate (> 5 m or > 10 deg) | %.2f%% |\n", 100 * m.gross_error_rate);
  s += Line("| position error median / p95 | %.3f / %.3f m |\n", m.median_position_m, m.p95_position_m);
  s += Line("| rotation error median / p95 | %.3f / %.3f deg |\n", m.median_rotation_deg, m.p95_rotation_deg);
  s += Line("| covariance consistency (95%% ellipsoid) | %.1f%% |\n", 100 * m.covariance_consistency);
  for (int k = 0; k < kNumTrackPhases; ++k) {
    const PhaseConsistency& c = m.consistency_by_phase[k];
    if (c.frames == 0) continue;
    s += std::string("| consistency, ") + ToString(static_cast<TrackPhase>(k)) + Line(" | %.1f%%", 100 * c.share()) +
         " of " + std::to_string(c.frames) + " |\n";
  }
  s += Line("| time per frame median / p99 | %.1f / %.1f ms |\n", m.median_ms, m.p99_ms);
  std::string st;
  for (int i = 0; i < 8; ++i)
    if (m.status_counts[i]) {
      if (!st.empty()) st += ", ";
      st += std::string(ToString(static_cast<PoseStatus>(i))) + " " + std::to_string(m.status_counts[i]);
    }
  s += "| statuses | " + (st.empty() ? std::string("-") : st) + " |\n";
  return s;
}

std::string FormatMetricsJson(const FlightMetrics& m, const std::string& name) {
  char buf[2048];
  std::snprintf(buf, sizeof buf,
                "{\n  \"flight\": \"%s\",\n  \"frames\": %d,\n  \"rows\": %d,\n  \"missing_rows\": %d,\n"
                "  \"ok\": %d,\n  \"ok_global\": %d,\n  \"ok_tracked\": %d,\n"
                "  \"recall_0.25m_2deg\": %.6f,\n  \"recall_0.5m_5deg\": %.6f,\n  \"recall_1m_5deg\": %.6f,\n"
                "  \"recall_5m_10deg\": %.6f,\n  \"gross_error_rate\": %.6f,\n"
                "  \"median_position_m\": %.6f,\n  \"p95_position_m\": %.6f,\n"
                "  \"median_rotation_deg\": %.6f,\n  \"p95_rotation_deg\": %.6f,\n"
                "  \"covariance_consistency\": %.6f,\n  \"median_ms\": %.3f,\n  \"p99_ms\": %.3f\n}\n",
                name.c_str(), m.frames, m.rows, m.missing_rows, m.ok, m.ok_global, m.ok_tracked, m.recall[0],
                m.recall[1], m.recall[2], m.recall[3], m.gross_error_rate, m.median_position_m, m.p95_position_m,
                m.median_rotation_deg, m.p95_rotation_deg, m.covariance_consistency, m.median_ms, m.p99_ms);
  // The per-phase consistency, appended before the closing brace.
  std::string json(buf);
  json.erase(json.rfind("\n}"));
  static const char* const kKeys[kNumTrackPhases] = {"global_fix", "tracked_1s", "tracked_5s", "tracked_20s",
                                                     "tracked_beyond_20s"};
  for (int k = 0; k < kNumTrackPhases; ++k) {
    const PhaseConsistency& c = m.consistency_by_phase[k];
    std::snprintf(buf, sizeof buf, ",\n  \"consistency_%s\": %.6f,\n  \"frames_%s\": %d", kKeys[k], c.share(),
                  kKeys[k], c.frames);
    json += buf;
  }
  return json + "\n}\n";
}

}  // namespace mavloc
