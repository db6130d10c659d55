// Streaming writer of poses.csv (docs/dataset.md#poses): one row per input
// frame, in input order, written as the frames are solved.
//
// The target is checked first (runtime/output_file.h: a regular file or a
// new one, none of the run's inputs; "-" is standard output). Rows go to
// "<target>.tmp-<pid>", each with one write(2) and an fdatasync, so a
// killed process or a power cut keeps every complete row; the sink holds an
// flock on the temp file while it runs so that the next run can tell a dead
// run's file (FinishDeadRunsOutput) from a live one. Close() fsyncs and
// renames the temp file over the target: the target is either the previous
// output or the new table complete up to its last row, never half a row.
//
// A failed write (disk full, file size limit) is found at once: the file is
// cut back to the rows before it, later rows are not written, failed() is
// true, and Close() still puts those rows in place before it throws.
//
// No allocation per row: the row is formatted into a buffer owned by the
// sink (FormatPoseRow of common/dataset_io.h).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/dataset_io.h"
#include "runtime/output_file.h"

namespace mavloc {

class PosesSink {
 public:
  // Checks the target against `inputs` (CheckOutputTarget), creates the temp
  // file and writes the header. Throws OutputError(path, ...) if the target
  // is refused or the temp file cannot be created.
  explicit PosesSink(const std::string& path, const std::vector<RunInput>& inputs = {});
  // Without Close(): the temp file is removed (a run that failed leaves no
  // poses.csv that looks complete).
  ~PosesSink();
  PosesSink(const PosesSink&) = delete;
  PosesSink& operator=(const PosesSink&) = delete;

  // Appends one row. Returns false on an I/O error (the first one is kept in
  // failed()/error_number(); nothing more is written). Never throws, never
  // allocates.
  bool Write(const PoseRecord& record);
  // fsync + rename into place (the rows written before a failed write, if
  // one failed). Throws OutputError on any I/O error, including an earlier
  // failed Write.
  void Close();

  bool failed() const { return error_ != 0; }
  int error_number() const { return error_; }
  size_t rows() const { return rows_; }
  const std::string& path() const { return path_; }
  bool to_standard_output() const { return fd_ == 1; }

 private:
  bool WriteAll(const char* data, size_t size);

  std::string path_, target_, tmp_path_;
  int fd_ = -1;
  std::unique_ptr<char[]> row_buffer_;
  size_t rows_ = 0;
  long long committed_bytes_ = 0;  // ends after the last complete row
  int error_ = 0;
  bool closed_ = false;
};

}  // namespace mavloc
