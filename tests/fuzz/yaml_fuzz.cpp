// Fuzz target: the YAML readers, camera.yaml (common/dataset_io.h) and the
// runtime profile (runtime/profile.h). The first byte picks the reader, the
// rest is the file. Every input either reads into checked values or is one
// InputError.
#include <cstdlib>

#include "common/dataset_io.h"
#include "common/error.h"
#include "runtime/profile.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string& path = mavloc::fuzz::WriteScratch(data + 1, size - 1, ".yaml");
  try {
    if (data[0] % 2 == 0) {
      const mavloc::CameraInfo c = mavloc::ReadCameraYaml(path);
      if (c.camera.width < 16 || c.camera.width > 8192 || !(c.camera.fx > 0)) std::abort();
    } else {
      const mavloc::RuntimeProfile p = mavloc::RuntimeProfile::Load(path);
      if (!p.Check().empty()) std::abort();  // Load returned a profile its own check refuses
    }
  } catch (const mavloc::InputError&) {
  }
  return 0;
}
