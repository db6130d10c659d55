#include "runtime/poses_sink.h"

#include <cerrno>
#include <cstring>

#include <unistd.h>

#include "common/error.h"

namespace mavloc {
namespace {
constexpr size_t kRowCapacity = 2048;
constexpr size_t kFileBufferBytes = 1 << 16;
}  // namespace

PosesSink::PosesSink(const std::string& path)
    : path_(path), tmp_path_(path + ".tmp-" + std::to_string(::getpid())) {
  file_ = std::fopen(tmp_path_.c_str(), "wb");
  if (!file_) throw InputError(path_, std::string("cannot create the output: ") + std::strerror(errno));
  file_buffer_ = std::make_unique<char[]>(kFileBufferBytes);
  row_buffer_ = std::make_unique<char[]>(kRowCapacity);
  std::setvbuf(file_, file_buffer_.get(), _IOFBF, kFileBufferBytes);
  const std::string header = PosesHeader() + "\n";
  if (std::fwrite(header.data(), 1, header.size(), file_) != header.size() || std::fflush(file_) != 0)
    failed_ = true;
}

PosesSink::~PosesSink() {
  if (!closed_ && file_) {
    std::fclose(file_);
    std::remove(tmp_path_.c_str());
  }
}

bool PosesSink::Write(const PoseRecord& record) {
  if (closed_ || !file_) return false;
  size_t n = FormatPoseRow(record, row_buffer_.get(), kRowCapacity - 1);
  if (n == 0) {
    failed_ = true;
    return false;
  }
  row_buffer_[n++] = '\n';
  ++rows_;
  // fflush per row: the row reaches the kernel even if the process dies
  // next; a write(2) per frame is cheap next to a frame's budget.
  if (std::fwrite(row_buffer_.get(), 1, n, file_) != n || std::fflush(file_) != 0) {
    failed_ = true;
    return false;
  }
  return true;
}

void PosesSink::Close() {
  if (closed_) return;
  closed_ = true;
  bool ok = !failed_ && file_ && std::fflush(file_) == 0 && ::fsync(::fileno(file_)) == 0;
  const int err = errno;
  if (file_ && std::fclose(file_) != 0) ok = false;
  file_ = nullptr;
  if (!ok) {
    std::remove(tmp_path_.c_str());
    throw InputError(path_, std::string("write failed: ") + std::strerror(err ? err : EIO));
  }
  if (std::rename(tmp_path_.c_str(), path_.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp_path_.c_str());
    throw InputError(path_, std::string("cannot rename the output into place: ") + std::strerror(e));
  }
}

}  // namespace mavloc
