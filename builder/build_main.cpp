// mavloc-build DATASET --out TILE.mavdb [--work DIR] [options]
// Builds one tile database from a dataset (docs/dataset.md); see builder/pipeline.h
// for the stages and the work-directory cache, docs/builder.md for the choices.
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "builder/pipeline.h"
#include "common/error.h"

namespace {

const char* kUsage =
    "usage: mavloc-build DATASET --out TILE.mavdb [options]\n"
    "  --work DIR             work directory (cache of every stage), default <out>.work\n"
    "  --cutout-yaws LIST     comma-separated yaws in degrees, default 0,45,...,315\n"
    "  --cutout-pitch DEG     default 20\n"
    "  --cutout-hfov DEG      default 90\n"
    "  --cutout-size WxH      default 640x360\n"
    "  --camera-height M      camera above ground where height_m is empty, default 2.5\n"
    "  --threads N            workers, default 2\n"
    "  --no-refine            keep the geotag poses (no refinement against the model)\n"
    "  --max-features N       per cutout, default 2000\n"
    "  --contrast-clip X      CLAHE clip limit before detection, 0 off, default 40\n"
    "  --presmooth SIGMA      Gaussian blur before detection, px, 0 off, default 1\n"
    "  --no-upright           ORB oriented by the intensity centroid (default: upright)\n"
    "  --local-norm SIGMA     local contrast normalisation (Gaussian sigma, px), 0 off, default 8\n"
    "  --plain-features       no CLAHE, no local normalisation, no presmoothing, not upright\n"
    "  --no-air-views         no views re-projected to drone viewpoints (builder/air_views.h)\n"
    "  --air-heights LIST     air view heights above the panorama, metres, default 3.5,8.5,12.5\n"
    "  --air-yaws LIST        air view yaws, degrees, default 0,60,90,120,180,240,270,300\n"
    "  --air-max-features N   per air view, default 1500\n"
    "  --air-standoff M       air views stand this far from the facade they look at, default 10\n"
    "  --air-pitch DEG        air view pitch (negative: down), default -6\n"
    "  --quiet                no progress output\n"
    "Exit status: 0 built (panoramas that failed are reported and left out), 1 the dataset is\n"
    "invalid or nothing usable remains, 2 bad command line.\n";

bool ParseDouble(const std::string& s, double* v) {
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return !s.empty() && end && *end == '\0';
}
bool ParseInt(const std::string& s, int* v) {
  char* end = nullptr;
  const long x = std::strtol(s.c_str(), &end, 10);
  *v = static_cast<int>(x);
  return !s.empty() && end && *end == '\0';
}

int Usage(const std::string& why) {
  std::cerr << "mavloc-build: " << why << "\n" << kUsage;
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  mavloc::BuildOptions options;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string* out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    std::string v;
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--out") {
      if (!value(&options.out_path)) return Usage("--out needs a path");
    } else if (a == "--work") {
      if (!value(&options.work_dir)) return Usage("--work needs a directory");
    } else if (a == "--cutout-yaws") {
      if (!value(&v)) return Usage("--cutout-yaws needs a list");
      options.cutouts.yaws_deg.clear();
      std::stringstream ss(v);
      std::string item;
      while (std::getline(ss, item, ',')) {
        double y;
        if (!ParseDouble(item, &y)) return Usage("bad yaw '" + item + "' in --cutout-yaws");
        options.cutouts.yaws_deg.push_back(y);
      }
    } else if (a == "--cutout-pitch") {
      if (!value(&v) || !ParseDouble(v, &options.cutouts.pitch_deg)) return Usage("--cutout-pitch needs degrees");
    } else if (a == "--cutout-hfov") {
      if (!value(&v) || !ParseDouble(v, &options.cutouts.hfov_deg)) return Usage("--cutout-hfov needs degrees");
    } else if (a == "--cutout-size") {
      if (!value(&v)) return Usage("--cutout-size needs WxH");
      const size_t x = v.find('x');
      if (x == std::string::npos || !ParseInt(v.substr(0, x), &options.cutouts.width) ||
          !ParseInt(v.substr(x + 1), &options.cutouts.height))
        return Usage("--cutout-size needs WxH, e.g. 640x360");
    } else if (a == "--camera-height") {
      if (!value(&v) || !ParseDouble(v, &options.geotags.camera_height_m)) return Usage("--camera-height needs metres");
    } else if (a == "--threads") {
      if (!value(&v) || !ParseInt(v, &options.threads)) return Usage("--threads needs a count");
    } else if (a == "--no-air-views") {
      options.air_views.enabled = false;
    } else if (a == "--air-heights" || a == "--air-yaws") {
      if (!value(&v)) return Usage(a + " needs a list");
      std::vector<double>& list = a == "--air-heights" ? options.air_views.heights_m : options.air_views.yaws_deg;
      list.clear();
      std::stringstream ss(v);
      std::string item;
      while (std::getline(ss, item, ',')) {
        double x;
        if (!ParseDouble(item, &x)) return Usage("bad value '" + item + "' in " + a);
        list.push_back(x);
      }
    } else if (a == "--air-standoff") {
      if (!value(&v) || !ParseDouble(v, &options.air_views.standoff_m)) return Usage("--air-standoff needs metres");
    } else if (a == "--air-pitch") {
      if (!value(&v) || !ParseDouble(v, &options.air_views.pitch_deg)) return Usage("--air-pitch needs degrees");
    } else if (a == "--air-max-features") {
      if (!value(&v) || !ParseInt(v, &options.max_features_per_air_view))
        return Usage("--air-max-features needs a count");
    } else if (a == "--no-refine") {
      options.refine = false;
    } else if (a == "--max-features") {
      if (!value(&v) || !ParseInt(v, &options.features.max_features_per_cutout))
        return Usage("--max-features needs a count");
    } else if (a == "--contrast-clip") {
      double x = 0;
      if (!value(&v) || !ParseDouble(v, &x)) return Usage("--contrast-clip needs a number");
      options.features.features.contrast_clip = static_cast<float>(x);
    } else if (a == "--presmooth") {
      double x = 0;
      if (!value(&v) || !ParseDouble(v, &x)) return Usage("--presmooth needs pixels");
      options.features.features.presmooth_sigma_px = static_cast<float>(x);
    } else if (a == "--local-norm") {
      double x = 0;
      if (!value(&v) || !ParseDouble(v, &x)) return Usage("--local-norm needs pixels");
      options.features.features.local_norm_sigma_px = static_cast<float>(x);
    } else if (a == "--no-upright") {
      options.features.features.upright = false;
    } else if (a == "--plain-features") {
      options.features.features.contrast_clip = 0;
      options.features.features.presmooth_sigma_px = 0;
      options.features.features.local_norm_sigma_px = 0;
      options.features.features.upright = false;
    } else if (a == "--quiet") {
      options.progress = false;
    } else if (!a.empty() && a[0] == '-') {
      return Usage("unknown option " + a);
    } else {
      positional.push_back(a);
    }
  }
  if (positional.size() != 1) return Usage("one DATASET directory expected");
  // Upright steering is an ORB option; AKAZE keeps its own orientation.
  if (options.features.features.type != mavloc::FeatureType::kOrb) options.features.features.upright = false;
  options.dataset_dir = positional[0];
  if (options.out_path.empty()) return Usage("--out is required");
  const std::string why = options.Check();
  if (!why.empty()) return Usage(why);
  try {
    const mavloc::BuildReport r = mavloc::RunBuild(options);
    for (const auto& [id, message] : r.failed_panoramas)
      std::cerr << "mavloc-build: panorama " << id << " left out: " << message << "\n";
    std::fprintf(stderr,
                 "mavloc-build: %s: %d of %d panoramas (%d refined), %d cutouts, %zu features, %zu words, "
                 "%.1f MB in %.1f s (%.1f s CPU)\n",
                 options.out_path.c_str(), r.panoramas_built, r.panoramas_total, r.panoramas_refined, r.cutouts,
                 r.features, r.words, r.tile_bytes / 1e6, r.seconds, r.cpu_seconds);
    return 0;
  } catch (const mavloc::InputError& e) {
    std::cerr << "mavloc-build: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "mavloc-build: " << e.what() << "\n";
    return 1;
  }
}
