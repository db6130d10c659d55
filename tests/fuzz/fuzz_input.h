// Helpers of the fuzz targets (tests/fuzz/*_fuzz.cpp): the readers under
// test take a path, so an input is written to one scratch file of this
// process first.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include <unistd.h>

namespace mavloc::fuzz {

// Writes the bytes to this process's scratch file (same name every call, so
// a fuzzing run does not fill the disk) and returns its path.
inline const std::string& WriteScratch(const uint8_t* data, size_t size, const char* suffix) {
  static std::string path;
  path = "/tmp/mavloc_fuzz_" + std::to_string(::getpid()) + suffix;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f) {
    if (size > 0) std::fwrite(data, 1, size, f);
    std::fclose(f);
  }
  return path;
}

}  // namespace mavloc::fuzz
