// The builder pipeline behind mavloc-build: dataset (docs/dataset.md) -> tile
// database (.mavdb). Stages, in order:
//
//   model      load cadastral.obj (+ terrain.obj), choose the tile origin
//   stitch     panorama tiles -> equirectangular (builder/stitch.h)
//   pose       geotag -> world (builder/geotags.h), then refinement against
//              the model (builder/refine.h) unless disabled
//   cutouts    perspective cutouts (builder/cutouts.h), PNG
//   coordmaps  per-pixel E, N, U, depth by ray casting (builder/coordinate_map.h), EXR
//   features   simulated views + features with valid 3D points (builder/database_features.h)
//   airviews   the panorama re-projected to where drones fly, + features (builder/air_views.h)
//   index      vocabulary tree + inverted file (builder/global_index.h)
//   tile       the .mavdb (builder/tile_writer.h)
//
// Work-directory cache: every stage writes its outputs and then a small
// stamp file holding a hash of everything its outputs depend on (input file
// contents, options, the stamps of the stages it reads from, the builder's
// stage version) and the XXH64 of each output as written. A stage whose
// stamp matches and whose outputs still have those checksums is skipped; an
// output changed since (a flipped byte, a truncated or edited file) is
// rebuilt (BuildReport::changed_outputs); a stage interrupted midway has no
// stamp and is redone. So a rerun
// redoes only what changed: a new --cutout-hfov redoes cutouts, coordinate
// maps, features, index and tile, but neither stitching nor poses.
//
// Failures: a panorama whose stitching or pose fails (missing or wrongly
// sized tile, no ground under it, ...) is reported by name and left out; the
// build goes on. RunBuild throws InputError only if the dataset itself is
// invalid (dataset.json, index.csv, the model) or no panorama survives.
//
// Parallelism: each per-panorama stage runs over the panoramas on
// `threads` workers. Output is deterministic: every panorama's results go to
// its own files and are gathered in index order.
#pragma once

#include <iosfwd>
#include <map>
#include <string>
#include <vector>

#include "builder/air_views.h"
#include "builder/coordinate_map.h"
#include "builder/cutouts.h"
#include "builder/database_features.h"
#include "builder/geotags.h"
#include "builder/global_index.h"
#include "builder/refine.h"

namespace mavloc {

struct BuildOptions {
  std::string dataset_dir;
  std::string out_path;                 // the .mavdb
  std::string work_dir;                 // empty: <out_path>.work
  CutoutSetOptions cutouts;
  GeotagOptions geotags;
  bool refine = true;
  RefineOptions refine_options;
  CoordinateMapOptions coordinate_maps;
  DatabaseFeatureOptions features;
  AirViewOptions air_views;
  int max_features_per_air_view = 1500;  // strongest kept per air view
  GlobalIndexOptions global_index;
  int threads = 2;                      // workers for the per-panorama stages
  bool progress = true;                 // per-stage progress on the progress stream
  std::ostream* progress_stream = nullptr;  // nullptr: std::cerr
  // Empty if valid, else the reason.
  std::string Check() const;
  // The options that shape the output, as text (stored in the tile).
  std::string Text() const;
};

struct StageCounts {
  int done = 0;     // items (panoramas, or 1 for whole-tile stages) computed in this run
  int cached = 0;   // items whose stamp matched
  int failed = 0;
  double seconds = 0;      // wall time
  double cpu_seconds = 0;  // CPU time of the process (user + system) during the stage
};

struct BuildReport {
  std::vector<std::string> stage_order;
  std::map<std::string, StageCounts> stages;
  std::vector<std::pair<std::string, std::string>> failed_panoramas;  // (pano_id, message), index order
  std::vector<std::string> changed_outputs;  // cached outputs whose bytes changed since written: rebuilt
  int panoramas_total = 0;
  int panoramas_built = 0;
  int panoramas_refined = 0;
  int cutouts = 0;
  size_t features = 0;
  size_t words = 0;
  uint64_t tile_bytes = 0;
  double seconds = 0;
  double cpu_seconds = 0;
  std::string work_dir;
};

BuildReport RunBuild(const BuildOptions& options);

// Work-directory helpers, also for tests and tools.
// A tiled panorama's stitched image (PNG); a stitched <pano_id>.jpg is read in place.
std::string StitchedPanoramaPath(const std::string& work_dir, const std::string& pano_id);
std::string CutoutImagePath(const std::string& work_dir, const std::string& pano_id, const std::string& cutout_id);
std::string CoordinateMapPath(const std::string& work_dir, const std::string& pano_id, const std::string& cutout_id);

}  // namespace mavloc
