// The tiny synthetic world (seed 1, the README's sample seed) and its tile
// built with the product's default options, made once per build of the
// programs and shared by the tests that run mavloc-localize on it
// (end_to_end_test, mavlink_link_test).
#pragma once

#include <filesystem>
#include <string>

#include "builder/pipeline.h"
#include "tests/test_util.h"
#include "tools/synth/generator.h"

namespace mavloc::testing {

// The tiny world and its tile, made once per build of the programs (the
// marker names the mavloc-synth and mavloc-build binaries' size and time, so
// a rebuilt generator or builder makes them anew).
struct World {
  std::string dataset, tile;
};

inline const World& TinyWorld() {
  static World world;
  if (!world.tile.empty()) return world;
  const std::filesystem::path dir = std::filesystem::path(MAVLOC_BIN_DIR).parent_path() / "test_data" / "end_to_end";
  std::filesystem::create_directories(dir);
  FileLock lock((dir / "lock").string());
  std::string key;
  for (const char* program : {"mavloc-synth", "mavloc-build"}) {
    const std::filesystem::path bin = std::filesystem::path(MAVLOC_BIN_DIR) / program;
    std::error_code ec;
    key += std::to_string(std::filesystem::file_size(bin, ec)) + "_" +
           std::to_string(std::filesystem::last_write_time(bin, ec).time_since_epoch().count()) + "\n";
  }
  world.dataset = (dir / "tiny").string();
  world.tile = (dir / "tiny.mavdb").string();
  const std::filesystem::path marker = dir / "complete";
  if (!std::filesystem::exists(marker) || ReadText(marker.string()) != key) {
    std::filesystem::remove(marker);
    std::filesystem::remove_all(world.dataset);
    synth::GenerateDataset(synth::PresetByName("tiny"), 1, world.dataset, false);
    BuildOptions options;  // the product's defaults
    options.dataset_dir = world.dataset;
    options.out_path = world.tile;
    options.work_dir = (dir / "tiny.work").string();
    options.progress = false;
    RunBuild(options);
    WriteText(marker.string(), key);
  }
  return world;
}

}  // namespace mavloc::testing
