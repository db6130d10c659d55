#include "runtime/poses_sink.h"

#include <cerrno>
#include <cstdio>
#include <cstring>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include "common/error.h"

namespace mavloc {
namespace {
constexpr size_t kRowCapacity = 2048;

// Makes the rename itself durable (the folder's entry).
void SyncFolderOf(const std::string& path) {
  const int fd = ::open(FolderOfPath(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}
}  // namespace

PosesSink::PosesSink(const std::string& path, const std::vector<RunInput>& inputs)
    : path_(path), target_(CheckOutputTarget(path, inputs)) {
  row_buffer_ = std::make_unique<char[]>(kRowCapacity);
  if (target_ == kStandardOutput) {
    fd_ = 1;
  } else {
    tmp_path_ = TempOutputPath(target_);
    fd_ = ::open(tmp_path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd_ < 0) throw OutputError(path_, std::string("cannot create ") + tmp_path_ + ": " + std::strerror(errno));
    ::flock(fd_, LOCK_EX | LOCK_NB);
  }
  const std::string header = PosesHeader() + "\n";
  if (!WriteAll(header.data(), header.size())) {
    const int e = error_;
    if (!tmp_path_.empty()) {
      ::close(fd_);
      ::unlink(tmp_path_.c_str());
    }
    throw OutputError(path_, std::string("cannot write the output: ") + std::strerror(e));
  }
}

PosesSink::~PosesSink() {
  if (closed_ || tmp_path_.empty()) return;
  ::close(fd_);
  ::unlink(tmp_path_.c_str());
}

bool PosesSink::WriteAll(const char* data, size_t size) {
  if (error_ != 0) return false;
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd_, data + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      error_ = n < 0 ? errno : ENOSPC;
      break;
    }
    done += static_cast<size_t>(n);
  }
  // A regular file's row reaches the disk before the next frame (a power
  // cut keeps it); pipes and terminals have nothing to sync.
  if (error_ == 0 && !tmp_path_.empty() && ::fdatasync(fd_) != 0) error_ = errno;
  if (error_ != 0) {
    // Back to the last complete row (truncating needs no space).
    if (!tmp_path_.empty()) ::ftruncate(fd_, static_cast<off_t>(committed_bytes_));
    return false;
  }
  committed_bytes_ += static_cast<long long>(size);
  return true;
}

bool PosesSink::Write(const PoseRecord& record) {
  if (closed_ || error_ != 0) return false;
  size_t n = FormatPoseRow(record, row_buffer_.get(), kRowCapacity - 1);
  if (n == 0) {
    error_ = EOVERFLOW;
    return false;
  }
  row_buffer_[n++] = '\n';
  if (!WriteAll(row_buffer_.get(), n)) return false;
  ++rows_;
  return true;
}

void PosesSink::Close() {
  if (closed_) return;
  closed_ = true;
  const int write_error = error_;
  if (tmp_path_.empty()) {
    if (write_error != 0)
      throw OutputError(path_, std::string("write failed after ") + std::to_string(rows_) +
                                   " rows: " + std::strerror(write_error));
    return;
  }
  int err = ::fsync(fd_) == 0 ? 0 : errno;
  if (::close(fd_) != 0 && err == 0) err = errno;
  if (err == 0 && std::rename(tmp_path_.c_str(), target_.c_str()) != 0) err = errno;
  if (err != 0) {
    ::unlink(tmp_path_.c_str());
    throw OutputError(path_, std::string("cannot finish the output: ") + std::strerror(err));
  }
  SyncFolderOf(target_);
  if (write_error != 0)
    throw OutputError(path_, std::string("write failed after ") + std::to_string(rows_) + " rows (" +
                                 std::strerror(write_error) + "); it holds those rows");
}

}  // namespace mavloc
