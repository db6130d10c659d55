// mavloc-bench compare: flights scored side by side. Each --method
// NAME=POSES.csv[@MS_PER_FRAME] is one poses.csv of the same flight (mavloc,
// the stock-OpenCV seed pipeline, COLMAP...), scored by tools/eval/evaluation.h
// against the dataset's ground truth. Time per frame is the median of the
// poses.csv `ms` column, or the given MS_PER_FRAME (COLMAP: total
// registration time / frames). The first method (or --reference NAME) is
// the one the ratios are about; the targets are checked for the
// methods named "seed" (>= 30x faster, recall at least as high) and
// "colmap" (ahead on recall@(5 m, 10 deg) and on time per frame). The seed
// thesis' own figures stand as the historical anchor row.
#include <algorithm>
#include <cmath>
#include <set>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "common/dataset_io.h"
#include "common/error.h"
#include "tools/bench/bench_util.h"
#include "tools/eval/evaluation.h"

namespace mavloc::bench {
namespace {

struct Scored {
  std::string name, path, note;
  FlightMetrics m;
  double ms_per_frame = 0;
  bool ms_given = false;
  double cpu_ms_per_frame = 0;  // 0: unknown
};

}  // namespace

int RunCompare(const Args& args) {
  const std::string dataset = args.Require("dataset");
  const std::string flight = args.Require("flight");
  const std::string truth_path = dataset + "/groundtruth/flights/" + flight + ".csv";
  const auto truth = ReadFrameTruth(truth_path);
  std::vector<Scored> rows;
  for (const std::string& spec : args.All("method")) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos || eq == 0) throw InputError("arguments", "--method wants NAME=POSES.csv[@MS], not '" + spec + "'");
    Scored s;
    s.name = spec.substr(0, eq);
    s.path = spec.substr(eq + 1);
    const size_t at = s.path.rfind('@');
    if (at != std::string::npos) {
      char* end = nullptr;
      const std::string ms = s.path.substr(at + 1);
      s.ms_per_frame = std::strtod(ms.c_str(), &end);
      if (ms.empty() || *end != '\0') throw InputError("arguments", "bad @MS_PER_FRAME in '" + spec + "'");
      s.ms_given = true;
      s.path = s.path.substr(0, at);
    }
    rows.push_back(std::move(s));
  }
  // Read every poses.csv; with --common-frames score only the frames every
  // method has a row for (a peer run on the first N frames only).
  std::vector<std::vector<PoseRecord>> poses;
  for (const Scored& s : rows) poses.push_back(ReadPoses(s.path));
  std::vector<FrameTruth> scored_truth = truth;
  if (args.Has("common-frames")) {
    std::set<long long> common;
    for (const FrameTruth& t : truth) common.insert(t.frame_id);
    for (const auto& p : poses) {
      std::set<long long> here;
      for (const PoseRecord& r : p)
        if (common.count(r.frame_id)) here.insert(r.frame_id);
      common.swap(here);
    }
    scored_truth.clear();
    for (const FrameTruth& t : truth)
      if (common.count(t.frame_id)) scored_truth.push_back(t);
    for (auto& p : poses)
      p.erase(std::remove_if(p.begin(), p.end(), [&](const PoseRecord& r) { return !common.count(r.frame_id); }),
              p.end());
  }
  for (size_t i = 0; i < rows.size(); ++i) {
    EvaluationOptions any_rows;  // a peer's table may hold any subset of the frames
    any_rows.rows_in_flight_order = false;
    rows[i].m = EvaluateFlight(scored_truth, poses[i], rows[i].path, any_rows);
    if (!rows[i].ms_given) rows[i].ms_per_frame = rows[i].m.median_ms;
  }
  for (const std::string& spec : args.All("note")) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos) throw InputError("arguments", "--note wants NAME=TEXT");
    for (Scored& s : rows)
      if (s.name == spec.substr(0, eq)) s.note = spec.substr(eq + 1);
  }
  for (const std::string& spec : args.All("cpu")) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos) throw InputError("arguments", "--cpu wants NAME=MS");
    for (Scored& s : rows)
      if (s.name == spec.substr(0, eq)) s.cpu_ms_per_frame = std::strtod(spec.c_str() + eq + 1, nullptr);
  }
  if (rows.empty()) throw InputError("arguments", "at least one --method NAME=POSES.csv");
  const std::string reference_name = args.Get("reference", rows.front().name);
  const Scored* ref = nullptr;
  for (const Scored& s : rows)
    if (s.name == reference_name) ref = &s;
  if (!ref) throw InputError("arguments", "--reference " + reference_name + " is not one of the methods");

  Table table;
  table.header = {"method", "frames", "ok", "recall@(0.5 m, 5 deg)", "recall@(5 m, 10 deg)", "gross errors",
                  "median pos err m", "wall ms per frame", "wall / " + ref->name, "CPU ms per frame",
                  "CPU / " + ref->name, "note"};
  auto cpu_ratio = [&](const Scored& s) {
    return s.cpu_ms_per_frame > 0 && ref->cpu_ms_per_frame > 0 ? Fmt("%.1fx", s.cpu_ms_per_frame / ref->cpu_ms_per_frame)
                                                                : std::string("-");
  };
  for (const Scored& s : rows) {
    table.rows.push_back({s.name, Fmt("%d", s.m.frames), Fmt("%d", s.m.ok), Fmt("%.1f%%", 100 * s.m.recall[1]),
                          Fmt("%.1f%%", 100 * s.m.recall[3]), Fmt("%.1f%%", 100 * s.m.gross_error_rate),
                          s.m.ok ? Fmt("%.3f", s.m.median_position_m) : std::string("-"),
                          Fmt("%.1f%s", s.ms_per_frame, s.ms_given ? " (total / frames)" : ""),
                          ref->ms_per_frame > 0 ? Fmt("%.1fx", s.ms_per_frame / ref->ms_per_frame) : std::string("-"),
                          s.cpu_ms_per_frame > 0 ? Fmt("%.1f", s.cpu_ms_per_frame) : std::string("-"), cpu_ratio(s),
                          s.note});
  }
  table.rows.push_back({"seed thesis (historical anchor)", "-", "-", "-", "45% recognised", "0% (100% precision)", "-",
                        "3200", ref->ms_per_frame > 0 ? Fmt("%.1fx", 3200.0 / ref->ms_per_frame) : std::string("-"),
                        "-", "-",
                        "8-core laptop, 8 neighbours, ASIFT (docs/design.md#numbers-from-the-seed); not this machine or flight"});

  // The targets.
  Table targets;
  targets.header = {"target", "measured", "verdict"};
  const double ref_r05 = ref->m.recall[1], ref_r5 = ref->m.recall[3];
  for (const Scored& s : rows) {
    if (&s == ref) continue;
    // CPU time per frame where both are known (steady under the shared
    // machine's load), else wall time.
    const bool by_cpu = s.cpu_ms_per_frame > 0 && ref->cpu_ms_per_frame > 0;
    const double speedup = by_cpu ? s.cpu_ms_per_frame / ref->cpu_ms_per_frame
                                  : (ref->ms_per_frame > 0 ? s.ms_per_frame / ref->ms_per_frame : 0);
    const char* basis = by_cpu ? " (CPU)" : " (wall)";
    if (s.name.find("seed") != std::string::npos) {
      targets.rows.push_back({ref->name + " >= 30x faster per frame than " + s.name, Fmt("%.1fx", speedup) + basis,
                              speedup >= 30 ? "met" : Fmt("missed by %.1fx (%.0f%% of the target)", 30 / std::max(speedup, 1e-9), 100 * speedup / 30)});
      const bool recall_ok = ref_r05 >= s.m.recall[1] && ref_r5 >= s.m.recall[3];
      targets.rows.push_back({ref->name + " recall >= " + s.name,
                              Fmt("%.1f%% vs %.1f%% @(0.5 m, 5 deg); %.1f%% vs %.1f%% @(5 m, 10 deg)", 100 * ref_r05,
                                  100 * s.m.recall[1], 100 * ref_r5, 100 * s.m.recall[3]),
                              recall_ok ? "met"
                                        : Fmt("missed by %.1f / %.1f points", 100 * std::max(0.0, s.m.recall[1] - ref_r05),
                                              100 * std::max(0.0, s.m.recall[3] - ref_r5))});
    }
    if (s.name.find("colmap") != std::string::npos) {
      targets.rows.push_back({ref->name + " recall@(5 m, 10 deg) > " + s.name,
                              Fmt("%.1f%% vs %.1f%%", 100 * ref_r5, 100 * s.m.recall[3]),
                              ref_r5 > s.m.recall[3] ? "met"
                                                     : Fmt("missed by %.1f points", 100 * (s.m.recall[3] - ref_r5))});
      targets.rows.push_back({ref->name + " faster per frame than " + s.name, Fmt("%.1fx", speedup) + basis,
                              speedup > 1 ? "met" : Fmt("missed: %.2fx slower", 1 / std::max(speedup, 1e-9))});
    }
  }
  targets.rows.push_back({ref->name + " vs the seed thesis' 3.2 s per frame (other machine: 8 cores)",
                          ref->ms_per_frame > 0 ? Fmt("%.1fx faster", 3200.0 / ref->ms_per_frame) : std::string("-"),
                          "anchor only"});

  std::ostringstream text;
  text << "### Flight " << flight << ": mavloc and its peers on the same frames\n\n"
       << (args.Has("common-frames") ? Fmt("Scored on the %zu frames every method has a row for.\n\n", scored_truth.size()) : std::string())
       << "recall: share of all frames within the threshold (docs/dataset.md#metrics); gross errors: share of ok frames "
          "> 5 m or > 10 deg; wall ms per frame: median of the poses.csv `ms` column unless given; CPU ms per frame: mean process CPU time "
          "per frame (all threads) where the program reports it. Speed targets use CPU time where both sides have it.\n\n"
       << table.Markdown() << "\nTargets (issue 6)\n\n" << targets.Markdown() << "\n";
  Publish(args.Get("out"), "compare_" + flight, text.str());
  return 0;
}

}  // namespace mavloc::bench
