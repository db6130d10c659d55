// The metrics of docs/dataset.md#metrics: a flight's poses.csv scored against
// its ground truth. Used by mavloc-eval, the end-to-end tests and the
// benchmarks, so that every number in the project is computed one way.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "common/dataset_io.h"

namespace mavloc {

struct RecallThreshold {
  double position_m;
  double rotation_deg;
};
// (0.25 m, 2 deg), (0.5 m, 5 deg), (1 m, 5 deg), (5 m, 10 deg).
constexpr std::array<RecallThreshold, 4> kRecallThresholds{{{0.25, 2}, {0.5, 5}, {1, 5}, {5, 10}}};
// chi-square, 3 degrees of freedom, 95%.
constexpr double kChi2_3dof_95 = 7.815;

// The phases of a track, by the time since its last global fix (truth
// t_s): the fix itself, then dead-reckoning up to 1 s, 1-5 s, 5-20 s and
// beyond. A covariance is honest when each phase holds the truth inside
// its 95% ellipsoid about 95% of the time.
enum class TrackPhase { kGlobalFix, kUpTo1s, kUpTo5s, kUpTo20s, kBeyond20s };
constexpr int kNumTrackPhases = 5;
const char* ToString(TrackPhase phase);
TrackPhase PhaseOf(PoseSource source, double seconds_since_global_fix);

struct PhaseConsistency {
  int frames = 0;  // ok frames in the phase
  int inside = 0;  // of them inside their 95% ellipsoid
  double share() const { return frames ? double(inside) / frames : 0; }
};

struct FlightMetrics {
  int frames = 0;            // frames of the ground truth
  int rows = 0;              // rows in poses.csv that match a ground-truth frame
  int missing_rows = 0;      // ground-truth frames without a row (counted as failures)
  int ok = 0;                // rows with status ok
  int ok_global = 0, ok_tracked = 0;
  std::array<int, 8> status_counts{};  // by PoseStatus
  std::array<double, 4> recall{};      // per kRecallThresholds, share of all frames
  double gross_error_rate = 0;         // share of ok frames > 5 m or > 10 deg
  double median_position_m = 0, p95_position_m = 0;
  double median_rotation_deg = 0, p95_rotation_deg = 0;
  double covariance_consistency = 0;   // share of ok frames inside their 95% ellipsoid
  std::array<PhaseConsistency, kNumTrackPhases> consistency_by_phase{};  // by TrackPhase
  double median_ms = 0, p99_ms = 0;
  // Per ok frame, in input order: frame id and errors (for plots and tests).
  std::vector<long long> ok_frame_ids;
  std::vector<double> position_errors_m, rotation_errors_deg, mahalanobis_sq;
};

struct EvaluationOptions {
  // poses.csv has one row per frame in the flight's order (docs/dataset.md#poses):
  // a row out of that order or a frame skipped between two rows is refused.
  // false: any subset of the frames in any order (a peer's table); the
  // frames without a row count as failures.
  bool rows_in_flight_order = true;
  // With rows_in_flight_order: the frames after the last row (a run ended
  // early) count as failures instead of being refused.
  bool partial = false;
};

// Scores poses against truth. Throws InputError (naming poses_path and the
// row) if a row names a frame the ground truth does not have, if frame ids
// repeat, or if the rows break `options`.
FlightMetrics EvaluateFlight(const std::vector<FrameTruth>& truth, const std::vector<PoseRecord>& poses,
                             const std::string& poses_path = "poses.csv", const EvaluationOptions& options = {});

// q-quantile (0..1) by linear interpolation; 0 for an empty input.
double Quantile(std::vector<double> values, double q);

// The human-readable table and the JSON object of the metrics.
std::string FormatMetricsTable(const FlightMetrics& m, const std::string& title);
std::string FormatMetricsJson(const FlightMetrics& m, const std::string& name);

}  // namespace mavloc
