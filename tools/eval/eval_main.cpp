// mavloc-eval: scores a flight's poses.csv against the dataset's ground truth
// with the metrics of docs/dataset.md#metrics.
//   mavloc-eval --dataset DIR --flight ID --poses poses.csv [--json FILE]
//               [--plots OUTDIR [--extra-path NAME=FILE.csv ...]]
// --plots also writes the pictures of tools/eval/eval_plots.h (top view, E/N/U over
// time, the fixes' ellipses, GeoJSON); they are written before the metrics, so
// a flight without ground truth or with NaN covariances still gets them.
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "common/dataset_io.h"
#include "common/error.h"
#include "tools/eval/eval_plots.h"
#include "tools/eval/evaluation.h"

namespace {
void Usage() {
  std::fprintf(stderr,
               "usage: mavloc-eval --dataset DIR --flight ID --poses poses.csv [--json FILE] [--partial]\n"
               "                   [--plots OUTDIR [--extra-path NAME=FILE.csv ...]]\n"
               "  prints recall@(0.25 m, 2 deg), (0.5 m, 5 deg), (1 m, 5 deg), (5 m, 10 deg), gross error rate,\n"
               "  median/p95 errors, covariance consistency and time per frame (docs/dataset.md#metrics).\n"
               "  poses.csv must have one row per frame in the flight's order; --partial scores a run that ended\n"
               "  early (the frames after its last row count as failures). Refused (exit 1): rows out of order,\n"
               "  skipped or repeated frames, negative variances.\n"
               "  --plots OUTDIR: OUTDIR/<flight>_topview.png, _enu.png, _ellipses.png, _paths.geojson\n"
               "  --extra-path NAME=FILE.csv: one more path (columns frame_id,E,N[,U]) in the plots, repeatable\n");
}
}  // namespace

int main(int argc, char** argv) {
  std::string dataset, flight, poses_path, json_path, plots_dir;
  mavloc::EvaluationOptions options;
  std::vector<std::pair<std::string, std::string>> extra_paths;
  for (int i = 1; i < argc; ++i) {
    auto next = [&](std::string* out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    bool ok = true;
    if (!std::strcmp(argv[i], "--dataset")) ok = next(&dataset);
    else if (!std::strcmp(argv[i], "--flight")) ok = next(&flight);
    else if (!std::strcmp(argv[i], "--poses")) ok = next(&poses_path);
    else if (!std::strcmp(argv[i], "--json")) ok = next(&json_path);
    else if (!std::strcmp(argv[i], "--plots")) ok = next(&plots_dir);
    else if (!std::strcmp(argv[i], "--partial")) options.partial = true;
    else if (!std::strcmp(argv[i], "--extra-path")) {
      std::string spec;
      ok = next(&spec);
      const size_t eq = spec.find('=');
      if (ok && (eq == std::string::npos || eq == 0 || eq + 1 == spec.size())) {
        std::fprintf(stderr, "mavloc-eval: --extra-path wants NAME=FILE.csv, got '%s'\n", spec.c_str());
        return 2;
      }
      if (ok) extra_paths.emplace_back(spec.substr(0, eq), spec.substr(eq + 1));
    }
    else if (!std::strcmp(argv[i], "-h") || !std::strcmp(argv[i], "--help")) {
      Usage();
      return 0;
    } else {
      std::fprintf(stderr, "mavloc-eval: unknown argument '%s'\n", argv[i]);
      Usage();
      return 2;
    }
    if (!ok) {
      std::fprintf(stderr, "mavloc-eval: %s needs a value\n", argv[i]);
      return 2;
    }
  }
  if (dataset.empty() || flight.empty() || poses_path.empty()) {
    Usage();
    return 2;
  }
  if (!extra_paths.empty() && plots_dir.empty()) {
    std::fprintf(stderr, "mavloc-eval: --extra-path needs --plots\n");
    return 2;
  }
  try {
    if (!plots_dir.empty()) {
      std::vector<std::string> messages;
      const mavloc::PlotInputs in = mavloc::LoadPlotInputs(dataset, flight, poses_path, extra_paths, &messages);
      const mavloc::PlotReport report = mavloc::WriteEvaluationPlots(in, plots_dir);
      for (const auto& m : messages) std::fprintf(stderr, "mavloc-eval: plots: %s\n", m.c_str());
      for (const auto& m : report.messages) std::fprintf(stderr, "mavloc-eval: plots: %s\n", m.c_str());
      for (const auto& f : report.files) std::fprintf(stderr, "mavloc-eval: wrote %s\n", f.c_str());
      if (!in.building_triangles.empty())
        std::fprintf(stderr, "mavloc-eval: poses inside a building footprint where the drone is not: %d\n",
                     mavloc::PosesInsideBuildings(in));
    }
    const std::string truth_path = dataset + "/groundtruth/flights/" + flight + ".csv";
    if (!std::filesystem::exists(truth_path))
      throw mavloc::InputError(truth_path, "no ground truth for flight '" + flight + "' (optional in docs/dataset.md, needed to score)");
    const auto truth = mavloc::ReadFrameTruth(truth_path);
    const auto poses = mavloc::ReadPoses(poses_path);
    const mavloc::FlightMetrics m = mavloc::EvaluateFlight(truth, poses, poses_path, options);
    std::fputs(mavloc::FormatMetricsTable(m, "flight " + flight).c_str(), stdout);
    if (!json_path.empty()) mavloc::WriteFileAtomic(json_path, mavloc::FormatMetricsJson(m, flight));
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-eval: %s\n", e.what());
    return 1;
  }
  return 0;
}
