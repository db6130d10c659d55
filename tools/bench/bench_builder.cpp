// mavloc-bench builder: the cost of mavloc-build from its work directory's
// timings.csv (stage, done, cached, failed, seconds[, cpu_seconds]: written
// by every run of builder/pipeline.cpp) and the size of the tile it wrote.
// A stage served from the cache (cached > 0, done = 0) costs ~0 s: the table
// says so, and the per-panorama time is only meaningful for a fresh build.
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>

#include "common/csv.h"
#include "common/error.h"
#include "common/tile_reader.h"
#include "tools/bench/bench_util.h"

namespace mavloc::bench {

int RunBuilder(const Args& args) {
  namespace fs = std::filesystem;
  const std::string work = args.Require("work");
  const std::string timings_path = (fs::path(work) / "timings.csv").string();
  if (!fs::exists(timings_path)) throw InputError(timings_path, "no timings.csv: run mavloc-build with this --work first");
  const CsvTable t = CsvTable::Read(timings_path);
  const int c_stage = t.Column("stage"), c_done = t.Column("done"), c_cached = t.Column("cached"),
            c_failed = t.Column("failed"), c_seconds = t.Column("seconds");
  const int c_cpu = t.HasColumn("cpu_seconds") ? t.Column("cpu_seconds") : -1;

  std::unique_ptr<TileReader> tile;
  std::string db = args.Get("db");
  if (!db.empty()) tile = TileReader::Open(db);
  // Panoramas: the tile's count, else the largest per-stage count.
  long long panoramas = tile ? static_cast<long long>(tile->num_panoramas()) : 0;
  if (!tile)
    for (size_t r = 0; r < t.rows(); ++r)
      panoramas = std::max(panoramas, t.Int(r, c_done) + t.Int(r, c_cached) + t.Int(r, c_failed));

  Table stages;
  stages.header = {"stage", "done", "cached", "failed", "wall s", "cpu s", "wall s per panorama",
                   "cpu s per panorama"};
  double total_s = 0, total_cpu = 0;
  bool any_cached = false;
  for (size_t r = 0; r < t.rows(); ++r) {
    const double s = t.Double(r, c_seconds);
    const double cpu = c_cpu >= 0 ? t.Double(r, c_cpu) : 0;
    total_s += s;
    total_cpu += cpu;
    any_cached = any_cached || t.Int(r, c_cached) > 0;
    stages.rows.push_back({t.Text(r, c_stage), t.Text(r, c_done), t.Text(r, c_cached), t.Text(r, c_failed),
                           Fmt("%.2f", s), c_cpu >= 0 ? Fmt("%.2f", cpu) : std::string("-"),
                           panoramas > 0 ? Fmt("%.2f", s / panoramas) : std::string("-"),
                           panoramas > 0 && c_cpu >= 0 ? Fmt("%.2f", cpu / panoramas) : std::string("-")});
  }
  stages.rows.push_back({"**total**", "", "", "", Fmt("%.2f", total_s), c_cpu >= 0 ? Fmt("%.2f", total_cpu) : "-",
                         panoramas > 0 ? Fmt("%.2f", total_s / panoramas) : std::string("-"),
                         panoramas > 0 && c_cpu >= 0 ? Fmt("%.2f", total_cpu / panoramas) : std::string("-")});

  std::ostringstream text;
  text << "### Builder: mavloc-build\n\n"
       << Fmt("%lld panoramas; stage times from timings.csv of the work directory (wall: elapsed, with the "
              "builder's worker threads; cpu: process CPU time)%s.\n\n",
              panoramas,
              any_cached ? " (some stages were served from the cache: their time is not a build time)" : "")
       << stages.Markdown() << "\n";
  if (tile) {
    size_t air = 0;
    for (size_t c = 0; c < tile->num_cutouts(); ++c)
      if (tile->cutout(c).id.find("_a") != std::string_view::npos) ++air;
    const double bytes = static_cast<double>(tile->file_bytes());
    const size_t cutouts = tile->num_cutouts();
    Table size;
    size.header = {"quantity", "value"};
    size.rows.push_back({"tile size (MB)", Fmt("%.2f", bytes / 1e6)});
    size.rows.push_back({"cutouts (regular + air views)", Fmt("%zu (%zu + %zu)", cutouts, cutouts - air, air)});
    size.rows.push_back({"features", Fmt("%zu", tile->num_features())});
    size.rows.push_back({"tile size per cutout (kB)", Fmt("%.1f", cutouts ? bytes / cutouts / 1e3 : 0.0)});
    size.rows.push_back({"tile size per panorama (MB)", Fmt("%.2f", panoramas ? bytes / panoramas / 1e6 : 0.0)});
    size.rows.push_back({"bytes per feature (descriptor, keypoint, 3D point, index)",
                         Fmt("%.0f", tile->num_features() ? bytes / tile->num_features() : 0.0)});
    text << "Tile\n\n" << size.Markdown() << "\n";
  }
  Publish(args.Get("out"), "builder", text.str());
  return 0;
}

}  // namespace mavloc::bench
