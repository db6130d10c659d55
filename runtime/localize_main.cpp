// mavloc-localize: maps a tile, turns camera frames into global poses with
// uncertainty under a time budget, writes poses.csv (docs/dataset.md#poses)
// and prints the per-stage timing table at the end. See docs/runtime.md.
#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/tile_reader.h"
#include "runtime/frame_source.h"
#include "runtime/interrupt.h"
#include "runtime/localizer.h"
#include "runtime/mavlink/autopilot_link.h"
#include "runtime/output_file.h"
#include "runtime/pipeline.h"
#include "runtime/poses_sink.h"
#include "runtime/profile.h"

namespace {

constexpr const char* kUsage =
    "usage: mavloc-localize --db TILE.mavdb (--flight DIR | --v4l2 /dev/videoN)\n"
    "                       --out poses.csv [--camera camera.yaml] [--profile FILE]\n"
    "                       [--deterministic] [--threads 1|2] [--budget-ms MS] [--seed N]\n"
    "                       [--max-frames N] [--verbose]\n"
    "                       [--mavlink udp:HOST:PORT|serial:DEV:BAUD [--mavlink-out odometry|vision|gps]\n"
    "                        [--mavlink-sysid N] [--mavlink-compid N]]\n"
    "  --flight DIR     flight folder of docs/dataset.md (frames.csv, images/, camera.yaml)\n"
    "  --v4l2 DEV       a V4L2 camera, memory-mapped streaming (needs --camera)\n"
    "  --camera FILE    camera.yaml; overrides the flight folder's\n"
    "  --profile FILE   runtime profile (firmware_cfg/profiles/default.yaml documents the default)\n"
    "  --deterministic  budget 0 (unlimited): identical output for a fixed seed whatever the timing\n"
    "  --threads, --budget-ms, --seed override the profile (whole numbers of the field's type, in its range)\n"
    "  --max-frames N   stop after N frames (live camera)\n"
    "  --mavlink LINK   send every pose to the autopilot and take its GPS, attitude and rangefinder as the\n"
    "                   frames' priors (docs/companion.md); --mavlink-out: ODOMETRY (default),\n"
    "                   VISION_POSITION_ESTIMATE or GPS_INPUT; ids default to the autopilot's system, component 197\n"
    "  --out FILE       poses.csv, finished into place at the end; - for standard output (the timing table then\n"
    "                   goes to stderr). Refused: a directory, device or other non-regular file, or one of the inputs\n"
    "exit status: 0 done, 1 output refused or could not be written, 2 refused to start (bad arguments, tile,\n"
    "camera, profile); ended by SIGINT, SIGTERM or SIGHUP: poses.csv finished with the rows so far, then the\n"
    "program ends by that signal\n";

int Refuse(const std::string& what) {
  std::fprintf(stderr, "mavloc-localize: %s\n", what.c_str());
  return 2;
}

// The command-line option of a profile field: budget_ms -> budget-ms.
std::string OptionName(std::string key) {
  for (char& c : key)
    if (c == '_') c = '-';
  return key;
}

// Every file the run reads, which the output must not be.
std::vector<mavloc::RunInput> RunInputs(const std::string& db, const std::string& flight, const std::string& camera,
                                        const std::string& profile) {
  std::vector<mavloc::RunInput> inputs = {{db, "the tile (--db)"}};
  if (!camera.empty()) inputs.push_back({camera, "the camera (--camera)"});
  if (!profile.empty()) inputs.push_back({profile, "the profile (--profile)"});
  if (!flight.empty()) {
    inputs.push_back({flight + "/frames.csv", "the flight's frames.csv (--flight)"});
    inputs.push_back({flight + "/camera.yaml", "the flight's camera.yaml (--flight)"});
    inputs.push_back({flight + "/images", "an image of the flight (--flight)"});
  }
  return inputs;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mavloc;
  std::string db, flight, v4l2, out, camera_path, profile_path;
  bool deterministic = false, verbose = false;
  std::vector<std::pair<std::string, std::string>> overrides;  // profile field, text
  long long max_frames = 0;
  mavlink::AutopilotLinkArgs mavlink_args;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "mavloc-localize: %s needs a value\n%s", a.c_str(), kUsage);
        std::exit(2);
      }
      return argv[++i];
    };
    // A whole decimal integer in [lo, hi], else a refusal naming the option.
    auto integer = [&](const std::string& text, long long lo, long long hi) -> long long {
      long long v = 0;
      const char* end = text.data() + text.size();
      const auto [ptr, ec] = std::from_chars(text.data(), end, v);
      if (text.empty() || ec != std::errc() || ptr != end || v < lo || v > hi) {
        std::fprintf(stderr, "mavloc-localize: %s needs an integer in [%lld, %lld], not '%s'\n", a.c_str(), lo, hi,
                     text.c_str());
        std::exit(2);
      }
      return v;
    };
    if (a == "--db") db = value();
    else if (a == "--flight") flight = value();
    else if (a == "--v4l2") v4l2 = value();
    else if (a == "--out") out = value();
    else if (a == "--camera") camera_path = value();
    else if (a == "--profile") profile_path = value();
    else if (a == "--deterministic") deterministic = true;
    else if (a == "--verbose") verbose = true;
    else if (a == "--threads") overrides.emplace_back("threads", value());
    else if (a == "--budget-ms") overrides.emplace_back("budget_ms", value());
    else if (a == "--seed") overrides.emplace_back("seed", value());
    else if (a == "--max-frames") max_frames = integer(value(), 1, std::numeric_limits<long long>::max());
    else if (a == "--mavlink") mavlink_args.spec = value();
    else if (a == "--mavlink-out") mavlink_args.output = value();
    else if (a == "--mavlink-sysid") mavlink_args.system_id = static_cast<int>(integer(value(), 1, 255));
    else if (a == "--mavlink-compid") mavlink_args.component_id = static_cast<int>(integer(value(), 1, 255));
    else if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else {
      std::fprintf(stderr, "mavloc-localize: unknown option %s\n%s", a.c_str(), kUsage);
      return 2;
    }
  }
  const int sources = !flight.empty() + !v4l2.empty();
  if (db.empty() || out.empty() || sources != 1) {
    std::fprintf(stderr, "mavloc-localize: need --db, --out and exactly one of --flight, --v4l2\n%s", kUsage);
    return 2;
  }

  InterruptFlag::Install();
  std::unique_ptr<PosesSink> sink;
  try {
    // ---- output: checked (and a dead run's rows finished) before anything is read ----
    const std::vector<RunInput> inputs = RunInputs(db, flight, camera_path, profile_path);
    const DeadRunOutput dead = FinishDeadRunsOutput(CheckOutputTarget(out, inputs));
    if (!dead.finished_from.empty())
      std::fprintf(stderr, "mavloc-localize: %s: finished the %lld rows of an interrupted run (%s) into it\n",
                   out.c_str(), dead.finished_rows, dead.finished_from.c_str());
    if (dead.removed > 0)
      std::fprintf(stderr, "mavloc-localize: %s: removed %d temp file%s of older interrupted runs\n", out.c_str(),
                   dead.removed, dead.removed == 1 ? "" : "s");
    sink = std::make_unique<PosesSink>(out, inputs);

    // ---- profile ----
    RuntimeProfile profile;
    if (!profile_path.empty()) profile = RuntimeProfile::Load(profile_path);
    for (const auto& [key, text] : overrides) {
      const std::string why = profile.Set(key, text);
      if (!why.empty()) return Refuse("--" + OptionName(key) + ": " + why);
    }
    if (deterministic) profile.budget_ms = 0;
    const std::string why = profile.Check();
    if (!why.empty()) return Refuse("profile: " + why);

    // ---- tile: verified before anything else; a foreign one refuses to start ----
    std::unique_ptr<TileReader> tile = TileReader::Open(db);

    // ---- source and camera ----
    std::optional<CameraInfo> camera;
    if (!camera_path.empty()) camera = ReadCameraYaml(camera_path);
    // The buffers the maxima need for this camera, before any is allocated.
    const auto memory_refusal = [&]() {
      const std::string why = CheckProfileMemory(profile, camera->camera.width, camera->camera.height);
      return why.empty() ? why : (profile_path.empty() ? std::string("the profile") : profile_path) + ": " + why;
    };
    std::unique_ptr<FrameSource> source;
    if (!flight.empty()) {
      source = std::make_unique<FlightFolderSource>(flight);
      if (!camera && source->camera()) camera = *source->camera();
      if (!camera) return Refuse(flight + ": no camera.yaml in the flight folder; pass --camera");
      if (const std::string why = memory_refusal(); !why.empty()) return Refuse(why);
    } else {
      if (!camera) return Refuse("--v4l2 needs --camera camera.yaml");
      if (const std::string why = memory_refusal(); !why.empty()) return Refuse(why);
      source = std::make_unique<V4l2Source>(v4l2, camera->camera.width, camera->camera.height, max_frames);
    }

    Localizer localizer(*tile, *camera, profile);
    FrontEnd front(*camera, profile, QueryFeatureOptionsForTile(*tile));
    std::unique_ptr<mavlink::AutopilotLink> autopilot;
    if (mavlink_args.enabled()) {
      autopilot = std::make_unique<mavlink::AutopilotLink>(mavlink_args, localizer.geo_transform(),
                                                           profile.max_position_sigma_m, *camera);
      source = autopilot->WrapSource(std::move(source));
    }
    std::fprintf(stderr,
                 "mavloc-localize: tile %s (%zu cutouts, %zu features, opened in %.1f ms), %s, "
                 "budget %s, %d thread%s, seed %llu\n",
                 db.c_str(), tile->num_cutouts(), tile->num_features(), tile->open_ms(), source->Describe().c_str(),
                 profile.budget_ms > 0 ? (std::to_string(profile.budget_ms) + " ms").c_str() : "unlimited",
                 profile.threads, profile.threads == 1 ? "" : "s", static_cast<unsigned long long>(profile.seed));

    PipelineOptions po;
    po.threads = profile.threads;
    po.ring_slots = profile.ring_slots;
    po.verbose = verbose;
    po.output = autopilot ? autopilot->output() : nullptr;
    po.interrupt = &InterruptFlag::received();
    po.keep_going_without_output = autopilot != nullptr;
    TimingCounters counters;
    std::unique_ptr<TrackingStage> tracking;
    if (profile.tracking)
      tracking = std::make_unique<TrackingStage>(profile, *camera, localizer.undistorted(), localizer.geo_transform());
    const PipelineStats stats = RunPipeline(*source, front, localizer, *sink, profile, po, &counters, tracking.get());
    if (autopilot) autopilot->Finish();

    std::fprintf(stderr, "mavloc-localize: %lld frames in %.2f s ->", stats.frames, stats.wall_s);
    for (int s = 0; s < 8; ++s)
      if (stats.by_status[s] > 0)
        std::fprintf(stderr, " %s %lld", ToString(static_cast<PoseStatus>(s)), stats.by_status[s]);
    if (tracking)
      std::fprintf(stderr, " (source global %lld, tracked %lld)", stats.by_source[1], stats.by_source[2]);
    std::fprintf(stderr, "\n");
    if (tracking) std::fprintf(stderr, "mavloc-localize: tracker: %s\n", tracking->Summary().c_str());
    sink->Close();
    std::fprintf(stderr, "mavloc-localize: wrote %s (%zu rows)\n",
                 sink->to_standard_output() ? "standard output" : out.c_str(), sink->rows());
    std::fputs(counters.Table().c_str(), sink->to_standard_output() ? stderr : stdout);
    if (stats.interrupted_by != 0) {
      std::fprintf(stderr, "mavloc-localize: ended by signal %d (%s) after %lld frames\n", stats.interrupted_by,
                   strsignal(stats.interrupted_by), stats.frames);
      std::fflush(stdout);
      InterruptFlag::RaiseAgain();
    }
    return 0;
  } catch (const OutputError& e) {
    std::fprintf(stderr, "mavloc-localize: %s\n", e.what());
    return 1;
  } catch (const InputError& e) {
    return Refuse(e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-localize: %s\n", e.what());
    return 1;
  }
}
