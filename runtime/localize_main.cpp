// mavloc-localize: maps a tile, turns camera frames into global poses with
// uncertainty under a time budget, writes poses.csv (docs/dataset.md#poses)
// and prints the per-stage timing table at the end. See docs/runtime.md.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>

#include "common/error.h"
#include "common/tile_reader.h"
#include "runtime/frame_source.h"
#include "runtime/localizer.h"
#include "runtime/mavlink/autopilot_link.h"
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
    "  --threads, --budget-ms, --seed override the profile\n"
    "  --max-frames N   stop after N frames (live camera)\n"
    "  --mavlink LINK   send every pose to the autopilot and take its GPS, attitude and rangefinder as the\n"
    "                   frames' priors (docs/companion.md); --mavlink-out: ODOMETRY (default),\n"
    "                   VISION_POSITION_ESTIMATE or GPS_INPUT; ids default to the autopilot's system, component 197\n"
    "exit status: 0 done, 1 output could not be written, 2 refused to start (bad arguments, tile, camera, profile)\n";

int Refuse(const std::string& what) {
  std::fprintf(stderr, "mavloc-localize: %s\n", what.c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mavloc;
  std::string db, flight, v4l2, out, camera_path, profile_path;
  bool deterministic = false, verbose = false;
  int threads = -1;
  double budget_ms = -1;
  long long seed = -1, max_frames = 0;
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
    auto number = [&](const std::string& text) -> double {
      char* end = nullptr;
      const double v = std::strtod(text.c_str(), &end);
      if (text.empty() || *end != '\0') {
        std::fprintf(stderr, "mavloc-localize: %s needs a number, not '%s'\n", a.c_str(), text.c_str());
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
    else if (a == "--threads") threads = static_cast<int>(number(value()));
    else if (a == "--budget-ms") budget_ms = number(value());
    else if (a == "--seed") seed = static_cast<long long>(number(value()));
    else if (a == "--max-frames") max_frames = static_cast<long long>(number(value()));
    else if (a == "--mavlink") mavlink_args.spec = value();
    else if (a == "--mavlink-out") mavlink_args.output = value();
    else if (a == "--mavlink-sysid") mavlink_args.system_id = static_cast<int>(number(value()));
    else if (a == "--mavlink-compid") mavlink_args.component_id = static_cast<int>(number(value()));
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

  try {
    // ---- profile ----
    RuntimeProfile profile;
    if (!profile_path.empty()) profile = RuntimeProfile::Load(profile_path);
    if (threads >= 0) profile.threads = threads;
    if (budget_ms >= 0) profile.budget_ms = budget_ms;
    if (seed >= 0) profile.seed = static_cast<uint64_t>(seed);
    if (deterministic) profile.budget_ms = 0;
    const std::string why = profile.Check();
    if (!why.empty()) return Refuse("profile: " + why);

    // ---- tile: verified before anything else; a foreign one refuses to start ----
    std::unique_ptr<TileReader> tile = TileReader::Open(db);

    // ---- source and camera ----
    std::optional<CameraInfo> camera;
    if (!camera_path.empty()) camera = ReadCameraYaml(camera_path);
    std::unique_ptr<FrameSource> source;
    if (!flight.empty()) {
      source = std::make_unique<FlightFolderSource>(flight);
      if (!camera && source->camera()) camera = *source->camera();
      if (!camera) return Refuse(flight + ": no camera.yaml in the flight folder; pass --camera");
    } else {
      if (!camera) return Refuse("--v4l2 needs --camera camera.yaml");
      source = std::make_unique<V4l2Source>(v4l2, camera->camera.width, camera->camera.height, max_frames);
    }

    Localizer localizer(*tile, *camera, profile);
    FrontEnd front(*camera, profile, QueryFeatureOptionsForTile(*tile));
    PosesSink sink(out);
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
    TimingCounters counters;
    std::unique_ptr<TrackingStage> tracking;
    if (profile.tracking)
      tracking = std::make_unique<TrackingStage>(profile, *camera, localizer.undistorted(), localizer.geo_transform());
    const PipelineStats stats = RunPipeline(*source, front, localizer, sink, profile, po, &counters, tracking.get());
    sink.Close();
    if (autopilot) autopilot->Finish();

    std::fprintf(stderr, "mavloc-localize: %lld frames in %.2f s ->", stats.frames, stats.wall_s);
    for (int s = 0; s < 8; ++s)
      if (stats.by_status[s] > 0)
        std::fprintf(stderr, " %s %lld", ToString(static_cast<PoseStatus>(s)), stats.by_status[s]);
    if (tracking)
      std::fprintf(stderr, " (source global %lld, tracked %lld)", stats.by_source[1], stats.by_source[2]);
    std::fprintf(stderr, "\n");
    if (tracking) std::fprintf(stderr, "mavloc-localize: tracker: %s\n", tracking->Summary().c_str());
    std::fprintf(stderr, "mavloc-localize: wrote %s (%zu rows)\n", out.c_str(), sink.rows());
    std::printf("%s", counters.Table().c_str());
    return 0;
  } catch (const InputError& e) {
    return Refuse(e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-localize: %s\n", e.what());
    return 1;
  }
}
