#include "runtime/frame_source.h"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <fcntl.h>
#include <libv4l2.h>
#include <linux/videodev2.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/select.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/error.h"

namespace mavloc {
namespace fs = std::filesystem;

namespace {

// To 8-bit single channel, into out (reused when the size allows).
void ToGray(const cv::Mat& image, cv::Mat* out) {
  if (image.channels() == 1 && image.depth() == CV_8U) {
    image.copyTo(*out);
    return;
  }
  cv::Mat eight = image;
  if (image.depth() != CV_8U) image.convertTo(eight, CV_8U, image.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
  if (eight.channels() == 3)
    cv::cvtColor(eight, *out, cv::COLOR_BGR2GRAY);
  else if (eight.channels() == 4)
    cv::cvtColor(eight, *out, cv::COLOR_BGRA2GRAY);
  else
    eight.copyTo(*out);
}

bool EndsWithJpegEoi(const std::vector<unsigned char>& b) {
  // A JPEG ends with the EOI marker FF D9, possibly followed by padding
  // zeros; libjpeg decodes a truncated file with a grey tail and a warning,
  // so truncation is checked here.
  size_t n = b.size();
  while (n > 2 && b[n - 1] == 0) --n;
  return n >= 4 && b[n - 2] == 0xFF && b[n - 1] == 0xD9;
}

bool IsJpeg(const std::vector<unsigned char>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }

}  // namespace

// ---- flight folder ------------------------------------------------------------

FlightFolderSource::FlightFolderSource(const std::string& flight_dir) : dir_(flight_dir) {
  const fs::path dir(flight_dir);
  if (!fs::is_directory(dir)) throw InputError(flight_dir, "not a flight folder (no such directory)");
  frames_ = ReadFrames((dir / "frames.csv").string());
  const fs::path camera = dir / "camera.yaml";
  if (fs::exists(camera)) camera_ = ReadCameraYaml(camera.string());
}

FrameRead FlightFolderSource::Next(Frame* frame) {
  if (next_ >= frames_.size()) return FrameRead::kEnd;
  const FrameRecord& r = frames_[next_++];
  const SteadyClock::time_point start = SteadyClock::now();
  frame->frame_id = r.frame_id;
  frame->t_s = r.t_s;
  frame->gps_lat_deg = r.gps_lat_deg;
  frame->gps_lon_deg = r.gps_lon_deg;
  frame->gps_height_m = r.gps_height_m;
  frame->mag_yaw_deg = r.mag_yaw_deg;
  frame->agl_m = r.agl_m;
  frame->message.clear();
  const std::string path = (fs::path(dir_) / "images" / r.image).string();
  auto bad = [&](const std::string& why) {
    frame->message = path + ": " + why;
    frame->captured = SteadyClock::now();
    frame->capture_ms = MsBetween(start, frame->captured);
    return FrameRead::kBadFrame;
  };
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return bad(fs::exists(path) ? "cannot read the image" : "image missing");
  const std::streamsize size = in.tellg();
  if (size <= 0) return bad("image file is empty");
  bytes_.resize(static_cast<size_t>(size));
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(bytes_.data()), size)) return bad("cannot read the image");
  if (IsJpeg(bytes_) && !EndsWithJpegEoi(bytes_)) return bad("truncated JPEG (no end-of-image marker)");
  cv::Mat decoded;
  try {
    decoded = cv::imdecode(bytes_, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return bad(std::string("corrupt image: ") + e.err);
  }
  if (decoded.empty()) return bad("corrupt image (cannot decode as JPEG or PNG)");
  ToGray(decoded, &frame->gray);
  frame->captured = SteadyClock::now();
  frame->capture_ms = MsBetween(start, frame->captured);
  return FrameRead::kFrame;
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

  // YUYV first (Y is the gray image, no decoding), MJPEG second.
  bool format_ok = false;
  for (unsigned fourcc : {V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG}) {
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
  if (!format_ok) fail("the camera takes neither YUYV nor MJPEG at this size");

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
  } else if (pixel_format_ == V4L2_PIX_FMT_YUYV) {
    if (buf.bytesused < static_cast<unsigned>(width_ * height_ * 2)) {
      result = bad("short YUYV frame");
    } else {
      frame->gray.create(height_, width_, CV_8UC1);
      for (int y = 0; y < height_; ++y) {
        const uint8_t* src = data + static_cast<size_t>(y) * width_ * 2;
        uint8_t* dst = frame->gray.ptr<uint8_t>(y);
        for (int x = 0; x < width_; ++x) dst[x] = src[2 * x];  // Y0 U Y1 V
      }
    }
  } else {
    const cv::Mat raw(1, static_cast<int>(buf.bytesused), CV_8UC1, const_cast<uint8_t*>(data));
    cv::Mat decoded = cv::imdecode(raw, cv::IMREAD_GRAYSCALE);
    if (decoded.empty())
      result = bad("corrupt MJPEG frame");
    else
      decoded.copyTo(frame->gray);
  }
  Xioctl(fd_, VIDIOC_QBUF, &buf);  // give the buffer back whatever happened
  if (result == FrameRead::kFrame) {
    frame->captured = SteadyClock::now();
    frame->capture_ms = MsBetween(start, frame->captured);
  }
  return result;
}

std::string V4l2Source::Describe() const {
  return "V4L2 camera " + device_ + " " + std::to_string(width_) + "x" + std::to_string(height_) +
         (pixel_format_ == V4L2_PIX_FMT_YUYV ? " YUYV" : " MJPEG");
}

}  // namespace mavloc
