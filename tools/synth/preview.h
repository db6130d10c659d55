// Pictures of a generated dataset for docs/synthetic_world.md: a top view
// of the city (footprints by roof type, streets, the panorama path and the
// flight paths), a downscaled panorama, a cutout-sized perspective view cut
// from it (docs/dataset.md#frames-and-conventions) and a few flight frames.
#pragma once

#include <cstdint>
#include <string>

#include "tools/synth/generator.h"

namespace mavloc::synth {

// Reads the dataset in dataset_dir (made with preset and seed) and writes
// synth_topview.png, synth_panorama.jpg, synth_cutout.jpg, synth_frames.jpg
// into out_dir.
void WritePreviews(const Preset& preset, uint64_t seed, const std::string& dataset_dir, const std::string& out_dir);

}  // namespace mavloc::synth
