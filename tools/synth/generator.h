// mavloc-synth: one synthetic dataset (docs/dataset.md, ground truth included)
// from a preset and a seed. The same (preset, seed, options) gives the same
// bytes: nothing depends on the clock or on thread order.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/camera.h"
#include "tools/synth/city.h"

namespace mavloc::synth {

struct Preset {
  std::string name = "tiny";
  CityOptions city;
  int route_rows = 1;           // inner row streets the panorama car drives along
  int panoramas = 5;
  double pano_start_m = 30;     // arc length along the route of the first panorama
  double pano_height_m = 2.5;   // camera above the road
  int zoom = 3;
  bool stitched = false;        // write <pano_id>.jpg instead of tiles
  int pano_spp = 2;             // samples per pixel
  int flights = 1;
  int frames_per_flight = 30;
  double frame_rate_hz = 2;
  int frame_spp = 4;            // samples per pixel, spread over the exposure (motion blur)
  int threads = 2;
  std::string Check() const;    // empty if valid, else why not
};

// Share of the buildings changed in the "<preset>-changed" presets.
constexpr double kChangedPresetShare = 0.25;

// "tiny", "small", "zurich", each also as "<name>-changed" (a quarter of the
// buildings changed between panoramas and flights); throws InputError for
// any other name.
Preset PresetByName(const std::string& name);

// The AR.Drone 2.0 front camera of docs/design.md#numbers-from-the-seed (640 x 360, radtan).
PinholeCamera ArDroneCamera();

struct GenerateReport {
  int panoramas = 0;
  int frames = 0;
  int buildings = 0;
  size_t cadastral_triangles = 0, world_triangles = 0;
  double route_length_m = 0, flight_length_m = 0;
};

// Writes the dataset into out_dir (created if needed). progress: one line
// per stage step on stderr.
GenerateReport GenerateDataset(const Preset& preset, uint64_t seed, const std::string& out_dir, bool progress);

}  // namespace mavloc::synth
