// Fuzz target: the CSV readers of docs/dataset.md (common/csv.h,
// common/dataset_io.h). The first byte picks the reader, the rest is the
// file. Every input either reads or is one InputError.
#include "common/csv.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t reader = data[0] % 5;
  const std::string& path = mavloc::fuzz::WriteScratch(data + 1, size - 1, ".csv");
  try {
    switch (reader) {
      case 0: {
        const mavloc::CsvTable t = mavloc::CsvTable::Read(path);
        for (size_t r = 0; r < t.rows(); ++r)
          for (int c = 0; c < static_cast<int>(t.header().size()); ++c) (void)t.OptionalDouble(r, c);
        break;
      }
      case 1: (void)mavloc::ReadPoses(path); break;
      case 2: (void)mavloc::ReadFrames(path); break;
      case 3: (void)mavloc::ReadPanoramaIndex(path); break;
      case 4: (void)mavloc::ReadFrameTruth(path); break;
    }
  } catch (const mavloc::InputError&) {
  }
  return 0;
}
