// Streaming writer of poses.csv (docs/dataset.md#poses): one row per input
// frame, in input order, written as the frames are solved.
//
// Crash safety: rows go to "<path>.tmp-<pid>" and are flushed to the kernel
// after every row (a killed process loses at most the frame in flight, and
// the partial file is there to inspect); Close() fsyncs and renames the
// temp file over <path>, so <path> is either absent/the previous run or the
// complete new table, never half-written.
//
// No allocation per row: the row is formatted into a buffer owned by the
// sink (FormatPoseRow of common/dataset_io.h) and the FILE's buffer is
// given by the sink too.
#pragma once

#include <cstdio>
#include <memory>
#include <string>

#include "common/dataset_io.h"

namespace mavloc {

class PosesSink {
 public:
  // Creates the temp file and writes the header. Throws InputError(path, ...)
  // if it cannot be created.
  explicit PosesSink(const std::string& path);
  // Without Close(): the temp file is removed (an aborted run leaves no
  // poses.csv that looks complete).
  ~PosesSink();
  PosesSink(const PosesSink&) = delete;
  PosesSink& operator=(const PosesSink&) = delete;

  // Appends one row. Returns false on an I/O error (disk full...); the
  // error is remembered and reported by Close(). Never throws, never allocates.
  bool Write(const PoseRecord& record);
  // Flush + fsync + rename into place. Throws InputError on any I/O error.
  void Close();

  size_t rows() const { return rows_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_, tmp_path_;
  std::FILE* file_ = nullptr;
  std::unique_ptr<char[]> file_buffer_;
  std::unique_ptr<char[]> row_buffer_;
  size_t rows_ = 0;
  bool failed_ = false;
  bool closed_ = false;
};

}  // namespace mavloc
