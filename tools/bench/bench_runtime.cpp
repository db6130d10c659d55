// mavloc-bench runtime: what mavloc-localize costs on one flight.
//
//  - tile load: TileReader::Open with and without the payload checksum
//    (TileOpenOptions), repeated and alternated; the page cache is warm after
//    the first open, so this is the hot-start cost (a cold start adds the
//    disk read).
//  - the pipeline of runtime/pipeline.h, exactly as mavloc-localize runs it
//    (same profile, same budget), with 1 and 2 threads alternated run by
//    run: per-stage median and p99 from its TimingCounters, throughput in
//    frames/s, statuses; resident memory (VmHWM) after these runs.
//  - heap allocations per frame in steady state, counted with the
//    allocation counter (tests/support/alloc_counter.h): capture (FrameSource::Next), front end
//    (FrontEnd::Prepare: undistort + features) and solver
//    (Localizer::Solve: candidates to output, the zero-allocation
//    set of docs/design.md#hot-loop), after a warm-up pass over the same prepared frames.
//  - with --dataset: the metrics of docs/dataset.md#metrics (tools/eval/evaluation.h).
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "common/dataset_io.h"
#include "common/error.h"
#include "common/tile_reader.h"
#include "runtime/budget.h"
#include "runtime/frame_source.h"
#include "runtime/localizer.h"
#include "runtime/odometry.h"
#include "runtime/pipeline.h"
#include "runtime/poses_sink.h"
#include "runtime/profile.h"
#include "tools/bench/bench_util.h"
#include "tools/eval/evaluation.h"

namespace mavloc::bench {
namespace {

namespace fs = std::filesystem;

struct PipelineRun {
  int threads = 0;
  double budget_ms = 0;  // 0: unlimited
  std::string label;
  TimingCounters counters;
  long long frames = 0;
  double wall_s = 0;
  double cpu_s = 0;  // process CPU time (all threads)
  long long by_status[8] = {};
  long long by_source[3] = {};
  std::string poses_path;
};

double ProcessCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

CameraInfo FlightCamera(const std::string& flight) {
  FlightFolderSource source(flight);
  if (!source.camera()) throw InputError(flight, "no camera.yaml in the flight folder");
  return *source.camera();
}

}  // namespace

int RunRuntime(const Args& args) {
  const std::string db = args.Require("db");
  const std::string flight = args.Require("flight");
  const std::string dataset = args.Get("dataset");
  std::string out_dir = args.Get("out");
  const int repeats = static_cast<int>(args.Number("repeats", 1));
  const int load_repeats = static_cast<int>(args.Number("load-repeats", 5));
  RuntimeProfile profile;
  if (args.Has("profile")) profile = RuntimeProfile::Load(args.Require("profile"));
  if (args.Has("budget-ms")) profile.budget_ms = args.Number("budget-ms", profile.budget_ms);
  const std::string why = profile.Check();
  if (!why.empty()) throw InputError(args.Get("profile", "profile"), why);
  const std::string flight_id = fs::path(flight).lexically_normal().filename().string() == ""
                                    ? fs::path(flight).parent_path().filename().string()
                                    : fs::path(flight).lexically_normal().filename().string();
  const std::string scratch = out_dir.empty() ? fs::temp_directory_path().string() : out_dir;
  fs::create_directories(scratch);

  // ---- tile load, alternated with / without checksum ----
  std::vector<double> load_verified_ms, load_unverified_ms;
  for (int r = 0; r < 2 * load_repeats; ++r) {
    TileOpenOptions o;
    o.verify_checksum = (r % 2 == 0);
    const auto t0 = std::chrono::steady_clock::now();
    auto t = TileReader::Open(db, o);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    (o.verify_checksum ? load_verified_ms : load_unverified_ms).push_back(ms);
  }
  const ProcessMemory memory_before_tile = ReadProcessMemory();
  std::unique_ptr<TileReader> tile = TileReader::Open(db);
  const CameraInfo camera = FlightCamera(flight);
  const FeatureOptions tile_features = QueryFeatureOptionsForTile(*tile);

  // ---- pipeline runs: 1 and 2 threads at the profile's budget, and 1
  // thread unlimited (mavloc-localize --deterministic: the accuracy the
  // machine's load cannot touch); configurations alternated run by run ----
  std::vector<std::unique_ptr<PipelineRun>> runs;
  auto add_run = [&](int threads, double budget_ms, const std::string& file) {
    runs.push_back(std::make_unique<PipelineRun>());
    PipelineRun& r = *runs.back();
    r.threads = threads;
    r.budget_ms = budget_ms;
    r.label = Fmt("%d thread%s, budget %s", threads, threads == 1 ? "" : "s",
                  budget_ms > 0 ? Fmt("%.0f ms", budget_ms).c_str() : "unlimited");
    r.poses_path = (fs::path(scratch) / file).string();
  };
  add_run(1, profile.budget_ms, "runtime_poses_1t.csv");
  add_run(2, profile.budget_ms, "runtime_poses_2t.csv");
  if (profile.budget_ms > 0) add_run(1, 0, "runtime_poses_1t_unlimited.csv");
  const int num_runs = static_cast<int>(runs.size());
  for (int rep = 0; rep < repeats; ++rep) {
    for (int k = 0; k < num_runs; ++k) {
      PipelineRun& run = *runs[(rep + k) % num_runs];
      RuntimeProfile p = profile;
      p.threads = run.threads;
      p.budget_ms = run.budget_ms;
      FlightFolderSource source(flight);
      Localizer localizer(*tile, camera, p);
      FrontEnd front(camera, p, tile_features);
      PosesSink sink(run.poses_path);
      PipelineOptions po;
      po.threads = run.threads;
      po.ring_slots = p.ring_slots;
      // As mavloc-localize: visual odometry + tracker when the profile says so.
      std::unique_ptr<TrackingStage> tracking;
      if (p.tracking)
        tracking = std::make_unique<TrackingStage>(p, camera, localizer.undistorted(), localizer.geo_transform());
      const double cpu0 = ProcessCpuSeconds();
      const PipelineStats stats =
          RunPipeline(source, front, localizer, sink, p, po, &run.counters, tracking.get());
      run.cpu_s += ProcessCpuSeconds() - cpu0;
      sink.Close();
      run.frames += stats.frames;
      run.wall_s += stats.wall_s;
      for (int s = 0; s < 8; ++s) run.by_status[s] += stats.by_status[s];
      for (int s = 0; s < 3; ++s) run.by_source[s] += stats.by_source[s];
      std::fprintf(stderr, "mavloc-bench runtime: run %d, %s: %lld frames in %.2f s\n", rep, run.label.c_str(),
                   stats.frames, stats.wall_s);
    }
  }
  const ProcessMemory memory_after_runs = ReadProcessMemory();

  // ---- heap allocations per frame in steady state ----
  long long capture_allocs = 0, front_allocs = 0, solve_allocs = 0, tracking_allocs = 0;
  int counted_frames = 0, solve_frames = 0;
  {
    RuntimeProfile p = profile;
    p.threads = 1;
    p.budget_ms = 0;  // the same work on every pass, whatever the machine's load
    FlightFolderSource source(flight);
    Localizer localizer(*tile, camera, p);
    FrontEnd front(camera, p, tile_features);
    Frame frame;
    std::vector<std::unique_ptr<PreparedFrame>> prepared;
    // The front end is counted into one reused PreparedFrame, as the
    // pipeline's ring reuses its slots; each frame is then prepared again,
    // uncounted, into its own for the solver pass below (a fresh
    // PreparedFrame sizes its buffers on first use).
    PreparedFrame reused(p.max_keypoints);
    for (int i = 0;; ++i) {
      StartCountingAllocations();
      const FrameRead read = source.Next(&frame);
      const long long a_capture = StopCountingAllocations();
      if (read == FrameRead::kEnd) break;
      StartCountingAllocations();
      front.Prepare(read, frame, &reused);
      const long long a_front = StopCountingAllocations();
      prepared.push_back(std::make_unique<PreparedFrame>(p.max_keypoints));
      front.Prepare(read, frame, prepared.back().get());
      if (i >= 2) {  // the first frames size the reused buffers
        capture_allocs += a_capture;
        front_allocs += a_front;
        ++counted_frames;
      }
    }
    PoseRecord record;
    Localizer::PrepareRecord(&record);
    StageTimes times;
    std::unique_ptr<TrackingStage> tracking;
    if (p.tracking) tracking = std::make_unique<TrackingStage>(p, camera, localizer.undistorted(), localizer.geo_transform());
    // Pass 0 warms up; pass 1 is counted, solver and tracking apart. The
    // tracker sees the jump from the last frame back to the first (it
    // re-initialises, a path the flight exercises too).
    for (int pass = 0; pass < 2; ++pass) {
      localizer.ResetPrior();
      for (const auto& f : prepared) {
        if (tracking) {
          if (pass == 1) StartCountingAllocations();
          tracking->RunOdometry(*f, &times);
          if (pass == 1) tracking_allocs += StopCountingAllocations();
        }
        if (pass == 1) StartCountingAllocations();
        localizer.Solve(*f, &record, &times);
        if (pass == 1) solve_allocs += StopCountingAllocations();
        if (tracking) {
          if (pass == 1) StartCountingAllocations();
          tracking->Fuse(*f, &record, &times);
          if (pass == 1) tracking_allocs += StopCountingAllocations();
        }
      }
    }
    solve_frames = static_cast<int>(prepared.size());
  }

  // ---- tables ----
  std::ostringstream text;
  text << "### Runtime: mavloc-localize's pipeline on " << flight_id << "\n\n"
       << Fmt("Tile: %zu cutouts, %zu features, %.1f MB. Profile: budget %s, max_keypoints %d, max_candidates %d; "
              "tracking %s; %d run(s) per configuration, alternated.\n\n",
              tile->num_cutouts(), tile->num_features(), tile->file_bytes() / 1e6,
              profile.budget_ms > 0 ? Fmt("%.0f ms", profile.budget_ms).c_str() : "unlimited", profile.max_keypoints,
              profile.max_candidates, profile.tracking ? "on (VO + filter, as mavloc-localize)" : "off", repeats);
  Table stages;
  stages.header = {"stage"};
  for (const auto& r : runs) {
    stages.header.push_back(r->label + ": median ms");
    stages.header.push_back("p99 ms");
  }
  for (int s = 0; s < kStageCount; ++s) {
    std::vector<std::string> row{StageName(static_cast<Stage>(s))};
    size_t samples = 0;
    for (const auto& r : runs) {
      const auto sum = r->counters.Summarise(static_cast<Stage>(s));
      samples += sum.samples;
      row.push_back(Fmt("%.2f", sum.median_ms));
      row.push_back(Fmt("%.2f", sum.p99_ms));
    }
    if (samples > 0) stages.rows.push_back(row);
  }
  text << "Per-stage latency (wall time per frame over the frames that ran the stage; total = capture to row, "
          "a recorded frame's wait in the ring with 2 threads not counted)\n\n"
       << stages.Markdown() << "\n";

  Table throughput;
  throughput.header = {"configuration", "frames", "wall s", "frames/s", "CPU ms per frame", "ok", "ok global / tracked",
                       "statuses"};
  for (const auto& rp : runs) {
    const PipelineRun& r = *rp;
    std::string statuses;
    for (int s = 0; s < 8; ++s)
      if (r.by_status[s] > 0)
        statuses += (statuses.empty() ? "" : ", ") + std::string(ToString(static_cast<PoseStatus>(s))) + " " +
                    std::to_string(r.by_status[s]);
    throughput.rows.push_back({r.label, Fmt("%lld", r.frames), Fmt("%.2f", r.wall_s),
                               Fmt("%.2f", r.wall_s > 0 ? r.frames / r.wall_s : 0.0),
                               Fmt("%.1f", r.frames > 0 ? 1e3 * r.cpu_s / r.frames : 0.0),
                               Fmt("%lld", r.by_status[static_cast<int>(PoseStatus::kOk)]),
                               Fmt("%lld / %lld", r.by_source[1], r.by_source[2]), statuses});
  }
  // Mean CPU per frame for `compare --cpu` (tools/bench.sh reads it).
  if (!out_dir.empty()) {
    std::ofstream cpu(fs::path(out_dir) / "runtime_cpu.txt");
    for (const auto& r : runs)
      cpu << fs::path(r->poses_path).filename().string() << " "
          << Fmt("%.2f", r->frames > 0 ? 1e3 * r->cpu_s / r->frames : 0.0) << "\n";
  }
  text << "Throughput (CPU ms per frame: process CPU time of the run, all threads, / frames)\n\n" << throughput.Markdown() << "\n";

  Table resources;
  resources.header = {"quantity", "value"};
  resources.rows.push_back({"tile load, checksum verified (median ms)", Fmt("%.2f", QuantileOf(load_verified_ms, 0.5))});
  resources.rows.push_back(
      {"tile load, structural checks only (median ms)", Fmt("%.2f", QuantileOf(load_unverified_ms, 0.5))});
  resources.rows.push_back({"heap allocations per frame: capture (decode)",
                            Fmt("%.1f", counted_frames ? double(capture_allocs) / counted_frames : 0.0)});
  resources.rows.push_back({"heap allocations per frame: front end (undistort + features)",
                            Fmt("%.1f", counted_frames ? double(front_allocs) / counted_frames : 0.0)});
  resources.rows.push_back({"heap allocations per frame: solver (candidates to output)",
                            Fmt("%.2f", solve_frames ? double(solve_allocs) / solve_frames : 0.0)});
  resources.rows.push_back({"heap allocations per frame: odometry + tracking",
                            profile.tracking ? Fmt("%.2f", solve_frames ? double(tracking_allocs) / solve_frames : 0.0)
                                             : std::string("- (tracking off)")});
  resources.rows.push_back({"resident memory before the tile (VmRSS MB)", Fmt("%.1f", memory_before_tile.resident_mb)});
  resources.rows.push_back({"peak resident memory after the runs (VmHWM MB)", Fmt("%.1f", memory_after_runs.peak_resident_mb)});
  resources.rows.push_back({"tile file (MB, mapped)", Fmt("%.1f", tile->file_bytes() / 1e6)});
  text << Fmt("Resources (tile load: %d opens each, alternated, warm page cache; allocations: steady state, %d frames "
              "for capture and front end, %d for the solver, budget unlimited)\n\n",
              load_repeats, counted_frames, solve_frames)
       << resources.Markdown() << "\n";

  if (!dataset.empty()) {
    const std::string truth_path = dataset + "/groundtruth/flights/" + flight_id + ".csv";
    const auto truth = ReadFrameTruth(truth_path);
    Table accuracy;
    accuracy.header = {"configuration", "frames", "ok", "recall@(0.5 m, 5 deg)", "recall@(5 m, 10 deg)", "gross errors",
                       "median pos err m", "median ms", "p99 ms"};
    for (const auto& rp : runs) {
      const PipelineRun& r = *rp;
      const FlightMetrics m = EvaluateFlight(truth, ReadPoses(r.poses_path), r.poses_path);
      accuracy.rows.push_back({r.label, Fmt("%d", m.frames), Fmt("%d", m.ok),
                               Fmt("%.1f%%", 100 * m.recall[1]), Fmt("%.1f%%", 100 * m.recall[3]),
                               Fmt("%.1f%%", 100 * m.gross_error_rate),
                               m.ok ? Fmt("%.3f", m.median_position_m) : std::string("-"), Fmt("%.1f", m.median_ms),
                               Fmt("%.1f", m.p99_ms)});
    }
    text << "Accuracy (docs/dataset.md#metrics, last run of each; gross errors: share of ok frames > 5 m or > 10 deg)\n\n"
         << accuracy.Markdown() << "\n";
  }
  Publish(out_dir, "runtime", text.str());
  return 0;
}

}  // namespace mavloc::bench
