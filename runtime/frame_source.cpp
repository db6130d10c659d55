#include "runtime/frame_source.h"

#include <cerrno>
#include <cstring>
#include <filesystem>

#include <fcntl.h>
#include <libv4l2.h>
#include <linux/videodev2.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/select.h>
#include <sys/stat.h>
#include <unistd.h>

#include <opencv2/imgproc.hpp>

#include "common/error.h"

namespace mavloc {
namespace fs = std::filesystem;


// ---- flight folder ------------------------------------------------------------

FlightFolderSource::FlightFolderSource(const std::string& flight_dir) : dir_(flight_dir) {
  const fs::path dir(flight_dir);
  if (!fs::is_directory(dir)) throw InputError(flight_dir, "not a flight folder (no such directory)");
  frames_ = ReadFrames((dir / "frames.csv").string());
  const fs::path camera = dir / "camera.yaml";
  if (fs::exists(camera)) camera_ = ReadCameraYaml(camera.string());
  paths_.reserve(frames_.size());
  for (const FrameRecord& r : frames_) paths_.push_back((dir / "images" / r.image).string());
  if (camera_) {
    expected_.width = camera_->camera.width;
    expected_.height = camera_->camera.height;
  }
  // A compressed frame is smaller than its pixels four times over (a JPEG
  // or PNG of a noisy colour image at the highest quality stays below 3
  // bytes per pixel); without a camera, room for a 4K frame.
  const size_t pixels = camera_ ? static_cast<size_t>(expected_.width) * expected_.height : size_t{3840} * 2160;
  bytes_.resize(4 * pixels + (1 << 16));
}

FrameRead FlightFolderSource::Next(Frame* frame) {
  if (next_ >= frames_.size()) return FrameRead::kEnd;
  const FrameRecord& r = frames_[next_];
  const std::string& path = paths_[next_];
  ++next_;
  const SteadyClock::time_point start = SteadyClock::now();
  frame->frame_id = r.frame_id;
  frame->t_s = r.t_s;
  frame->gps_lat_deg = r.gps_lat_deg;
  frame->gps_lon_deg = r.gps_lon_deg;
  frame->gps_height_m = r.gps_height_m;
  frame->mag_yaw_deg = r.mag_yaw_deg;
  frame->agl_m = r.agl_m;
  frame->message.clear();
  auto bad = [&](const std::string& why) {
    frame->message = path + ": " + why;
    frame->captured = SteadyClock::now();
    frame->capture_ms = MsBetween(start, frame->captured);
    return FrameRead::kBadFrame;
  };
  size_t size = 0;
  if (const char* why = ReadImageFile(path, &size)) return bad(why);
  const char* why = nullptr;
  ImageSize image;
  if (!decoder_.ReadSize(bytes_.data(), size, &image, &why)) return bad(why);
  if (expected_.width == 0) expected_ = image;  // no camera.yaml: the first frame sets the size
  if (image.width != expected_.width || image.height != expected_.height)
    return bad("image is " + std::to_string(image.width) + "x" + std::to_string(image.height) +
               " but the camera is " + std::to_string(expected_.width) + "x" + std::to_string(expected_.height));
  frame->gray.create(image.height, image.width, CV_8UC1);  // allocates on the first frame only
  if (!decoder_.DecodeGray(bytes_.data(), size, frame->gray.data, image.width, image.height, frame->gray.step,
                           &why))
    return bad(why);
  frame->captured = SteadyClock::now();
  frame->capture_ms = MsBetween(start, frame->captured);
  return FrameRead::kFrame;
}

const char* FlightFolderSource::ReadImageFile(const std::string& path, size_t* size) {
  // O_NONBLOCK: a FIFO or device in the folder must not block the run.
  const int fd = open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return errno == ENOENT ? "image missing" : "cannot read the image";
  struct stat st {};
  const char* why = nullptr;
  if (fstat(fd, &st) != 0) {
    why = "cannot read the image";
  } else if (S_ISDIR(st.st_mode)) {
    why = "image is a directory";
  } else if (!S_ISREG(st.st_mode)) {
    why = "image is not a regular file";
  } else if (st.st_size <= 0) {
    why = "image file is empty";
  } else if (static_cast<size_t>(st.st_size) > bytes_.size()) {
    why = "image file is larger than a frame of the camera's size can be";
  } else {
    size_t got = 0;
    const size_t want = static_cast<size_t>(st.st_size);
    while (got < want) {
      const ssize_t n = read(fd, bytes_.data() + got, want - got);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      got += static_cast<size_t>(n);
    }
    if (got != want) why = "cannot read the image (short read)";
    *size = got;
  }
  close(fd);
  return why;
}

std::string FlightFolderSource::Describe() const {
  return "flight folder " + dir_ + " (" + std::to_string(frames_.size()) + " frames)";
}

// ---- V4L2 camera ----------------------------------------------------------------

namespace {
int Xioctl(int fd, unsigned long request, void* arg) {
  int r;
  do {
    r = v4l2_ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}
}  // namespace

V4l2Source::V4l2Source(const std::string& device, int width, int height, long long max_frames, int buffers)
    : device_(device), width_(width), height_(height), max_frames_(max_frames) {
  auto fail = [&](const std::string& why) {
    Close();
    throw InputError(device_, why);
  };
  if (!fs::exists(device)) throw InputError(device, "no such V4L2 device (is the camera connected?)");
  fd_ = v4l2_open(device.c_str(), O_RDWR | O_NONBLOCK, 0);
  if (fd_ < 0) fail(std::string("cannot open the camera: ") + std::strerror(errno));

  v4l2_capability cap{};
  if (Xioctl(fd_, VIDIOC_QUERYCAP, &cap) < 0) fail("not a V4L2 device (VIDIOC_QUERYCAP failed)");
  if (!(cap.capabilities & V4L2_CAP_VIDEO_CAPTURE)) fail("not a video capture device");
  if (!(cap.capabilities & V4L2_CAP_STREAMING)) fail("the device does not support streaming I/O");

  // GREY first (the image itself), YUYV second (Y is the gray image, no
  // decoding), MJPEG third.
  bool format_ok = false;
  for (unsigned fourcc : {V4L2_PIX_FMT_GREY, V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG}) {
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<unsigned>(width);
    fmt.fmt.pix.height = static_cast<unsigned>(height);
    fmt.fmt.pix.pixelformat = fourcc;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (Xioctl(fd_, VIDIOC_S_FMT, &fmt) < 0) continue;
    if (fmt.fmt.pix.pixelformat != fourcc) continue;
    if (static_cast<int>(fmt.fmt.pix.width) != width || static_cast<int>(fmt.fmt.pix.height) != height)
      fail("the camera gives " + std::to_string(fmt.fmt.pix.width) + "x" + std::to_string(fmt.fmt.pix.height) +
           " instead of the calibrated " + std::to_string(width) + "x" + std::to_string(height));
    pixel_format_ = fourcc;
    format_ok = true;
    break;
  }
  if (!format_ok) fail("the camera takes none of GREY, YUYV, MJPEG at this size");

  v4l2_requestbuffers req{};
  req.count = static_cast<unsigned>(buffers);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (Xioctl(fd_, VIDIOC_REQBUFS, &req) < 0 || req.count < 2)
    fail("VIDIOC_REQBUFS with V4L2_MEMORY_MMAP failed (no memory-mapped streaming)");
  buffers_.resize(req.count);
  for (unsigned i = 0; i < req.count; ++i) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = i;
    if (Xioctl(fd_, VIDIOC_QUERYBUF, &buf) < 0) fail("VIDIOC_QUERYBUF failed");
    buffers_[i].length = buf.length;
    buffers_[i].start = v4l2_mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, buf.m.offset);
    if (buffers_[i].start == MAP_FAILED) {
      buffers_[i].start = nullptr;
      fail("mmap of a capture buffer failed");
    }
  }
  for (unsigned i = 0; i < req.count; ++i) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = i;
    if (Xioctl(fd_, VIDIOC_QBUF, &buf) < 0) fail("VIDIOC_QBUF failed");
  }
  v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (Xioctl(fd_, VIDIOC_STREAMON, &type) < 0) fail("VIDIOC_STREAMON failed");
  streaming_ = true;
}

V4l2Source::~V4l2Source() { Close(); }

void V4l2Source::Close() {
  if (fd_ < 0) return;
  if (streaming_) {
    v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    Xioctl(fd_, VIDIOC_STREAMOFF, &type);
    streaming_ = false;
  }
  for (Buffer& b : buffers_)
    if (b.start) v4l2_munmap(b.start, b.length);
  buffers_.clear();
  v4l2_close(fd_);
  fd_ = -1;
}

FrameRead V4l2Source::Next(Frame* frame) {
  if (fd_ < 0 || (max_frames_ > 0 && next_id_ >= max_frames_)) return FrameRead::kEnd;
  const SteadyClock::time_point start = SteadyClock::now();
  frame->frame_id = next_id_++;
  frame->gps_lat_deg.reset();
  frame->gps_lon_deg.reset();
  frame->gps_height_m.reset();
  frame->mag_yaw_deg.reset();
  frame->agl_m.reset();
  frame->message.clear();
  auto bad = [&](const std::string& why) {
    frame->message = device_ + ": " + why;
    frame->captured = SteadyClock::now();
    frame->capture_ms = MsBetween(start, frame->captured);
    return FrameRead::kBadFrame;
  };
  // Wait up to 2 s for a frame; a camera that stops delivering ends the run.
  fd_set fds;
  FD_ZERO(&fds);
  FD_SET(fd_, &fds);
  timeval tv{2, 0};
  const int r = select(fd_ + 1, &fds, nullptr, nullptr, &tv);
  if (r <= 0) {
    if (r < 0 && errno == EINTR) return bad("interrupted while waiting for a frame");
    return FrameRead::kEnd;
  }
  v4l2_buffer buf{};
  buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  buf.memory = V4L2_MEMORY_MMAP;
  if (Xioctl(fd_, VIDIOC_DQBUF, &buf) < 0) return bad(std::string("VIDIOC_DQBUF failed: ") + std::strerror(errno));
  const double t_s = static_cast<double>(buf.timestamp.tv_sec) + 1e-6 * static_cast<double>(buf.timestamp.tv_usec);
  if (t0_s_ < 0) t0_s_ = t_s;
  frame->t_s = t_s - t0_s_;
  FrameRead result = FrameRead::kFrame;
  const uint8_t* data = static_cast<const uint8_t*>(buffers_[buf.index].start);
  if (buf.flags & V4L2_BUF_FLAG_ERROR) {
    result = bad("the driver flagged the frame as corrupt");
  } else {
    frame->gray.create(height_, width_, CV_8UC1);  // allocates on the first frame only
    if (const char* why = ConvertToGray(data, buf.bytesused, &frame->gray)) result = bad(why);
  }
  Xioctl(fd_, VIDIOC_QBUF, &buf);  // give the buffer back whatever happened
  if (result == FrameRead::kFrame) {
    frame->captured = SteadyClock::now();
    frame->capture_ms = MsBetween(start, frame->captured);
  }
  return result;
}

const char* V4l2Source::ConvertToGray(const uint8_t* data, size_t bytes, cv::Mat* gray) {
  const size_t w = static_cast<size_t>(width_);
  if (pixel_format_ == V4L2_PIX_FMT_GREY) {
    if (bytes < w * height_) return "short GREY frame";
    for (int y = 0; y < height_; ++y) std::memcpy(gray->ptr<uint8_t>(y), data + y * w, w);
    return nullptr;
  }
  if (pixel_format_ == V4L2_PIX_FMT_YUYV) {
    if (bytes < 2 * w * height_) return "short YUYV frame";
    for (int y = 0; y < height_; ++y) {
      const uint8_t* src = data + y * w * 2;
      uint8_t* dst = gray->ptr<uint8_t>(y);
      for (size_t x = 0; x < w; ++x) dst[x] = src[2 * x];  // Y0 U Y1 V
    }
    return nullptr;
  }
  const char* why = nullptr;
  ImageSize size;
  if (!decoder_.ReadSize(data, bytes, &size, &why)) return why;
  if (size.width != width_ || size.height != height_) return "MJPEG frame of another size than the camera's";
  if (!decoder_.DecodeGray(data, bytes, gray->data, width_, height_, gray->step, &why)) return why;
  return nullptr;
}

std::string V4l2Source::Describe() const {
  return "V4L2 camera " + device_ + " " + std::to_string(width_) + "x" + std::to_string(height_) +
         (pixel_format_ == V4L2_PIX_FMT_GREY ? " GREY" : pixel_format_ == V4L2_PIX_FMT_YUYV ? " YUYV" : " MJPEG");
}

}  // namespace mavloc
