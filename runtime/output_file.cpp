#include "runtime/output_file.h"

#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

namespace mavloc {
namespace {

namespace fs = std::filesystem;

std::string KindOf(const struct stat& st) {
  if (S_ISDIR(st.st_mode)) return "a directory";
  if (S_ISCHR(st.st_mode)) return "a character device";
  if (S_ISBLK(st.st_mode)) return "a block device";
  if (S_ISFIFO(st.st_mode)) return "a FIFO";
  if (S_ISSOCK(st.st_mode)) return "a socket";
  return "not a regular file";
}

bool SameFile(const struct stat& a, const struct stat& b) { return a.st_dev == b.st_dev && a.st_ino == b.st_ino; }

// The file of `input` that is `out` (the input itself, or a regular file
// under it when it is a folder); "" if none.
std::string InputFileThatIs(const struct stat& out, const RunInput& input) {
  struct stat st;
  if (::stat(input.path.c_str(), &st) != 0) return "";
  if (SameFile(st, out)) return input.path;
  if (!S_ISDIR(st.st_mode)) return "";
  std::error_code ec;
  for (fs::recursive_directory_iterator it(input.path, ec), end; !ec && it != end; it.increment(ec)) {
    struct stat entry;
    if (::stat(it->path().c_str(), &entry) == 0 && S_ISREG(entry.st_mode) && SameFile(entry, out))
      return it->path().string();
  }
  return "";
}

// A temp file of a dead run, opened and locked (the lock is ours until close).
struct DeadTemp {
  std::string path;
  int fd = -1;
  time_t mtime = 0;
  off_t complete_bytes = 0;  // up to and including the last '\n'
  long long lines = 0;
};

// Scans the file for its complete lines.
void MeasureCompleteLines(DeadTemp* t) {
  char buffer[1 << 16];
  off_t offset = 0;
  for (;;) {
    const ssize_t n = ::pread(t->fd, buffer, sizeof buffer, offset);
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i)
      if (buffer[i] == '\n') {
        ++t->lines;
        t->complete_bytes = offset + i + 1;
      }
    offset += n;
  }
}

bool IsTempOf(const std::string& name, const std::string& prefix) {
  if (name.size() <= prefix.size() || name.size() > prefix.size() + 10 || name.compare(0, prefix.size(), prefix) != 0)
    return false;
  for (size_t i = prefix.size(); i < name.size(); ++i)
    if (name[i] < '0' || name[i] > '9') return false;
  return true;
}

}  // namespace

std::string CheckOutputTarget(const std::string& path, const std::vector<RunInput>& inputs) {
  if (path.empty()) throw OutputError("--out", "the output path is empty");
  if (path == kStandardOutput) return path;
  struct stat link;
  if (::lstat(path.c_str(), &link) != 0) {
    if (errno != ENOENT) throw OutputError(path, std::string("cannot be checked as the output: ") + std::strerror(errno));
    const std::string folder = FolderOfPath(path);
    struct stat dir;
    if (::stat(folder.c_str(), &dir) != 0 || !S_ISDIR(dir.st_mode))
      throw OutputError(path, "its folder " + folder + " does not exist");
    if (::access(folder.c_str(), W_OK) != 0)
      throw OutputError(path, "its folder " + folder + " is not writable: " + std::strerror(errno));
    return path;
  }
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) throw OutputError(path, "is a dangling symbolic link; refused as the output");
  if (!S_ISREG(st.st_mode)) throw OutputError(path, "is " + KindOf(st) + ", not a regular file; refused as the output");
  for (const RunInput& input : inputs) {
    const std::string same = InputFileThatIs(st, input);
    if (same.empty()) continue;
    throw OutputError(path, "is " + input.role + (same != input.path ? " (" + same + ")" : "") +
                                "; refused as the output");
  }
  if (::access(path.c_str(), W_OK) != 0)
    throw OutputError(path, std::string("is not writable: ") + std::strerror(errno));
  if (!S_ISLNK(link.st_mode)) return path;
  char resolved[PATH_MAX];
  if (!::realpath(path.c_str(), resolved))
    throw OutputError(path, std::string("cannot resolve the symbolic link: ") + std::strerror(errno));
  const std::string target = resolved;
  if (::access(FolderOfPath(target).c_str(), W_OK) != 0)
    throw OutputError(path, "the folder of its target " + target + " is not writable");
  return target;
}

std::string FolderOfPath(const std::string& path) {
  const std::string parent = fs::path(path).parent_path().string();
  return parent.empty() ? std::string(".") : parent;
}

std::string TempOutputPath(const std::string& target) { return target + ".tmp-" + std::to_string(::getpid()); }

DeadRunOutput FinishDeadRunsOutput(const std::string& target) {
  DeadRunOutput result;
  if (target == kStandardOutput) return result;
  const std::string folder = FolderOfPath(target);
  const std::string prefix = fs::path(target).filename().string() + ".tmp-";
  const std::string own = fs::path(TempOutputPath(target)).filename().string();
  std::vector<DeadTemp> dead;
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name == own || !IsTempOf(name, prefix)) continue;
    DeadTemp t;
    t.path = it->path().string();
    t.fd = ::open(t.path.c_str(), O_RDWR | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC);
    if (t.fd < 0) continue;
    struct stat st;
    // A live run holds its lock; a file that is empty and new may be a run
    // between creating its temp file and locking it.
    const bool usable = ::fstat(t.fd, &st) == 0 && S_ISREG(st.st_mode) &&
                        !(st.st_size == 0 && std::time(nullptr) - st.st_mtime < 60) &&
                        ::flock(t.fd, LOCK_EX | LOCK_NB) == 0;
    if (!usable) {
      ::close(t.fd);
      continue;
    }
    t.mtime = st.st_mtime;
    MeasureCompleteLines(&t);
    dead.push_back(t);
  }
  // The newest one with at least its header line is the last run's output.
  int newest = -1;
  for (size_t i = 0; i < dead.size(); ++i)
    if (dead[i].lines > 0 && (newest < 0 || dead[i].mtime > dead[static_cast<size_t>(newest)].mtime))
      newest = static_cast<int>(i);
  struct stat current;
  if (newest >= 0 && ::stat(target.c_str(), &current) == 0 && current.st_mtime > dead[static_cast<size_t>(newest)].mtime)
    newest = -1;
  for (size_t i = 0; i < dead.size(); ++i) {
    DeadTemp& t = dead[i];
    if (static_cast<int>(i) != newest) {
      if (::unlink(t.path.c_str()) == 0) ++result.removed;
    } else if (::ftruncate(t.fd, t.complete_bytes) == 0 && ::fsync(t.fd) == 0 &&
               std::rename(t.path.c_str(), target.c_str()) == 0) {
      result.finished_from = t.path;
      result.finished_rows = t.lines - 1;
    }  // else left as it is: its rows are not thrown away
    ::close(t.fd);
  }
  return result;
}

}  // namespace mavloc
