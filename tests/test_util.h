// Helpers shared by the tests: seeded randomness that prints its seed on
// failure, and scratch directories under the system temp dir.
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

namespace mavloc::testing {

// Seed from MAVLOC_TEST_SEED if set, else a fixed default; the seed is
// recorded as a test property and printed with any failure.
inline uint64_t TestSeed(uint64_t fallback = 20131213) {
  const char* env = std::getenv("MAVLOC_TEST_SEED");
  const uint64_t seed = env ? std::strtoull(env, nullptr, 10) : fallback;
  ::testing::Test::RecordProperty("seed", std::to_string(seed));
  return seed;
}
#define MAVLOC_SEED_TRACE(seed) SCOPED_TRACE("replay with MAVLOC_TEST_SEED=" + std::to_string(seed))

// A fresh directory removed at destruction.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag) {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("mavloc_" + tag + "_" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string File(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

inline std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// An exclusive lock on a file for the scope (flock): ctest runs every test
// in its own process, and data shared by the tests is made by the first
// process that takes the lock.
class FileLock {
 public:
  explicit FileLock(const std::string& path) : fd_(::open(path.c_str(), O_RDWR | O_CREAT, 0644)) {
    if (fd_ >= 0) ::flock(fd_, LOCK_EX);
  }
  ~FileLock() {
    if (fd_ >= 0) {
      ::flock(fd_, LOCK_UN);
      ::close(fd_);
    }
  }
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_;
};

}  // namespace mavloc::testing
