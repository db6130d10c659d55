// The air-ground matcher run on one image pair, as the builder and runtime
// would run it: A is the query (drone frame: features once, no simulation),
// B is the database image (cutout: ASIFT view simulation as the builder
// applies it). Used by mavloc-match and by the matcher tests.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "builder/view_simulation.h"
#include "common/features/features.h"
#include "runtime/matcher.h"
#include "runtime/verification.h"

namespace mavloc {

struct PairMatchOptions {
  FeatureOptions features = DefaultTileFeatureOptions();  // both sides (the database side: per simulated view)
  ViewSimulationOptions views;      // database side
  bool simulate_views = true;       // false: B is described once, like A
  MatcherOptions matcher;           // descriptor_bytes is set from features.type
  VerificationOptions verification;
  bool verify = true;
};

struct PairMatch {
  float xa = 0, ya = 0, xb = 0, yb = 0;
  float score = 0;   // 1 - distance / second distance: the ratio-test margin, higher is better
  int16_t view_id = 0;  // simulated view of B that produced the database feature
};

struct PairMatchResult {
  std::vector<PairMatch> raw;       // after the ratio test and mutual check
  std::vector<PairMatch> verified;  // after verification (== raw if verify is off)
  VerifyReport verify_report;
  int query_features = 0;
  int database_features = 0;
  int views = 0;
  // Thread CPU time per stage, milliseconds (the machine may be shared).
  double query_features_ms = 0, database_features_ms = 0, match_ms = 0, verify_ms = 0;
};

// a, b: 8-bit grey or BGR images. Throws std::invalid_argument for empty
// images or invalid options.
PairMatchResult MatchImagePair(const cv::Mat& a, const cv::Mat& b, const PairMatchOptions& options);

// CPU time of the calling thread, milliseconds.
double ThreadCpuMs();

}  // namespace mavloc
