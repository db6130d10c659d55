// mavloc-synth --preset NAME --seed N --out DIR [--changes SHARE] [--zoom Z] [--stitched] [--threads T]
//              [--quiet] [--preview DIR]
// Writes one synthetic dataset (docs/dataset.md) with ground truth; see
// docs/synthetic_world.md.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>

#include "common/error.h"
#include "tools/synth/generator.h"
#include "tools/synth/preview.h"

namespace {

void Usage() {
  std::fprintf(stderr,
               "usage: mavloc-synth --preset tiny|small|zurich[-changed] --seed N --out DIR [--changes SHARE]\n"
               "                    [--zoom Z] [--stitched] [--threads T] [--quiet] [--preview DIR]\n"
               "  --changes SHARE: that share of the buildings (0..1) changed between the panoramas and the\n"
               "                   flights: repainted, renovated, a new shop front, scaffolding (ground truth in\n"
               "                   groundtruth/changes.csv and groundtruth/changes/<flight>.csv)\n"
               "  --preview DIR: also write the pictures of docs/synthetic_world.md into DIR\n"
               "  --preview-only: only the pictures, of an existing dataset in --out (same preset and seed)\n");
}

}  // namespace

int main(int argc, char** argv) {
  std::string preset_name, out, preview;
  long long seed = -1;
  int zoom = -1, threads = -1;
  std::optional<double> changes;
  bool stitched = false, quiet = false, preview_only = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "mavloc-synth: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    try {
      if (a == "--preset") preset_name = value();
      else if (a == "--seed") seed = std::stoll(value());
      else if (a == "--out") out = value();
      else if (a == "--zoom") zoom = std::stoi(value());
      else if (a == "--changes") changes = std::stod(value());
      else if (a == "--threads") threads = std::stoi(value());
      else if (a == "--stitched") stitched = true;
      else if (a == "--preview") preview = value();
      else if (a == "--preview-only") preview_only = true;
      else if (a == "--quiet") quiet = true;
      else if (a == "--help" || a == "-h") {
        Usage();
        return 0;
      } else {
        std::fprintf(stderr, "mavloc-synth: unknown argument '%s'\n", a.c_str());
        Usage();
        return 2;
      }
    } catch (const std::exception&) {
      std::fprintf(stderr, "mavloc-synth: bad value for %s\n", a.c_str());
      return 2;
    }
  }
  if (preset_name.empty() || out.empty() || seed < 0) {
    Usage();
    return 2;
  }
  try {
    mavloc::synth::Preset preset = mavloc::synth::PresetByName(preset_name);
    if (zoom >= 0) preset.zoom = zoom;
    if (changes) preset.city.changes = *changes;  // checked with the preset: a share in [0, 1]
    if (threads > 0) preset.threads = threads;
    preset.stitched = stitched;
    if (preview_only) {
      if (preview.empty()) {
        std::fprintf(stderr, "mavloc-synth: --preview-only needs --preview DIR\n");
        return 2;
      }
      mavloc::synth::WritePreviews(preset, static_cast<uint64_t>(seed), out, preview);
      return 0;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const auto r = mavloc::synth::GenerateDataset(preset, static_cast<uint64_t>(seed), out, !quiet);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr,
                 "[mavloc-synth] done: %d buildings (%zu model triangles, %zu rendered), %d panoramas along %.0f m, "
                 "%d frames over %.0f m, %.1f s\n",
                 r.buildings, r.cadastral_triangles, r.world_triangles, r.panoramas, r.route_length_m, r.frames,
                 r.flight_length_m, s);
    if (!preview.empty()) mavloc::synth::WritePreviews(preset, static_cast<uint64_t>(seed), out, preview);
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-synth: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-synth: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
