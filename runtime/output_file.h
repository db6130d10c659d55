// What an output path of mavloc-localize may be, and what a run that died
// left behind it.
//
// The output is written to "<path>.tmp-<pid>" beside <path> and renamed over
// it at the end (runtime/poses_sink.h). Before a byte is written the target
// is checked: "-" (standard output), an absent file in an existing folder,
// or a writable regular file that is none of the run's inputs (same device
// and inode: hard links and symbolic links count). A symbolic link to a
// regular file is written through (the link stays, its target is replaced).
// Anything else (a directory, a device, a FIFO, a socket, a dangling link,
// one of the inputs) is refused with an OutputError naming the path.
//
// A run that died (power cut, SIGKILL) leaves its temp file with every row
// it completed. The next run writing the same path finishes it: a temp file
// whose lock is free (the sink holds an flock on its temp file while it
// runs, released by the kernel when the process dies) is cut after its last
// complete row and renamed over <path> if it is newer than <path>, removed
// otherwise. Temp files of runs still alive are left alone.
#pragma once

#include <string>
#include <vector>

#include "common/error.h"

namespace mavloc {

// An output that cannot be written: mavloc-localize exits with status 1.
class OutputError : public InputError {
 public:
  using InputError::InputError;
};

// One file or folder the run reads, and what it is ("the tile (--db)").
// A folder stands for every regular file under it.
struct RunInput {
  std::string path;
  std::string role;
};

// "-": the output goes to standard output.
constexpr const char* kStandardOutput = "-";

// The path to write the output to (the target of a symbolic link, else
// `path` itself). Throws OutputError(path, why) for a refused target.
std::string CheckOutputTarget(const std::string& path, const std::vector<RunInput>& inputs);

// The temp file name of this process for `target`.
std::string TempOutputPath(const std::string& target);
// The folder a path is in ("." for a bare name).
std::string FolderOfPath(const std::string& path);

// What FinishDeadRunsOutput did.
struct DeadRunOutput {
  std::string finished_from;  // temp file renamed over the target ("" if none)
  long long finished_rows = 0;  // its complete rows below the header
  int removed = 0;              // older temp files removed
};

// Finishes or removes the temp files of dead runs for `target` (see top).
// Never throws; files it cannot handle are left.
DeadRunOutput FinishDeadRunsOutput(const std::string& target);

}  // namespace mavloc
