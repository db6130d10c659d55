// Where camera frames come from: a flight folder of docs/dataset.md#dataset-layout
// (frames.csv + images/) or a V4L2 camera (libv4l2, memory-mapped
// streaming), the two sources a drone has. Every source hands out 8-bit gray
// frames with their metadata; a frame that cannot be read becomes a
// bad_frame item with a message, never a crash and never a missing row.
//
// Sources are used by one thread only (the capture thread of
// runtime/pipeline.h). The flight folder and the camera decode into buffers
// sized at start-up (runtime/image_decoder.h): after the first frame a
// source allocates nothing per frame of its own; the JPEG/PNG codec
// libraries keep their own per-decode working memory.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/dataset_io.h"
#include "runtime/budget.h"
#include "runtime/image_decoder.h"

namespace mavloc {

// One frame as captured: raw (distorted) 8-bit gray image plus metadata.
struct Frame {
  long long frame_id = 0;
  double t_s = 0;
  std::optional<double> gps_lat_deg, gps_lon_deg, gps_height_m;
  std::optional<double> mag_yaw_deg;
  std::optional<double> agl_m;
  cv::Mat gray;                         // CV_8UC1, reused between frames when the size allows
  SteadyClock::time_point captured{};  // when the source delivered it: the deadline starts here
  double capture_ms = 0;                // time spent reading/decoding
  std::string message;                  // why the frame is bad (kBadFrame only)
};

enum class FrameRead {
  kFrame,     // a frame with an image
  kBadFrame,  // metadata valid, image missing/corrupt: frame->message says why
  kEnd,       // no more frames
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Reads the next frame. Never throws for a bad frame (kBadFrame instead).
  virtual FrameRead Next(Frame* frame) = 0;
  // A short description for logs ("flight folder X, 120 frames").
  virtual std::string Describe() const = 0;
  // The camera the source knows (a flight folder's camera.yaml), if any.
  virtual const CameraInfo* camera() const { return nullptr; }
  // Frames expected in total, or -1 if unknown (live camera).
  virtual long long expected_frames() const { return -1; }
  // A live source (camera) drops nothing but cannot be paused indefinitely.
  virtual bool live() const { return false; }
};

// docs/dataset.md flight folder: frames.csv (required) + images/ (JPEG or
// PNG) + camera.yaml (optional here: --camera can replace it). Throws InputError at
// construction if frames.csv or camera.yaml is malformed (the run refuses to
// start). A missing, unreadable, empty, truncated or corrupt image, one of
// another size than camera.yaml's (or, without it, the first frame's), and
// a directory or FIFO in its place are each a kBadFrame (never waited on).
class FlightFolderSource : public FrameSource {
 public:
  explicit FlightFolderSource(const std::string& flight_dir);
  FrameRead Next(Frame* frame) override;
  std::string Describe() const override;
  const CameraInfo* camera() const override { return camera_ ? &*camera_ : nullptr; }
  long long expected_frames() const override { return static_cast<long long>(frames_.size()); }

 private:
  // Reads the image file into bytes_; nullptr, or why not.
  const char* ReadImageFile(const std::string& path, size_t* size);

  std::string dir_;
  std::vector<FrameRecord> frames_;
  std::vector<std::string> paths_;  // images/<image> of every frame
  std::optional<CameraInfo> camera_;
  ImageSize expected_;              // camera.yaml's size, or the first frame's
  size_t next_ = 0;
  std::vector<uint8_t> bytes_;      // file contents, sized at construction
  ImageDecoder decoder_;
};

// A V4L2 camera through libv4l2: VIDIOC_S_FMT (GREY preferred, then YUYV,
// then MJPEG), VIDIOC_REQBUFS with V4L2_MEMORY_MMAP, v4l2_mmap of every
// buffer, QBUF/DQBUF streaming; GREY is copied, YUYV keeps the Y channel,
// MJPEG is decoded to gray (runtime/image_decoder.h), each into the frame's
// buffer.
// Throws InputError(device, ...) at construction if the device is absent,
// is not a streaming capture device, or takes neither format at that size.
// max_frames > 0 ends the stream after that many frames (tests, replays).
class V4l2Source : public FrameSource {
 public:
  V4l2Source(const std::string& device, int width, int height, long long max_frames = 0,
             int buffers = 4);
  ~V4l2Source() override;
  FrameRead Next(Frame* frame) override;
  std::string Describe() const override;
  bool live() const override { return true; }

 private:
  void Close();
  // The dequeued buffer into *gray (sized width_ x height_); nullptr, or why not.
  const char* ConvertToGray(const uint8_t* data, size_t bytes, cv::Mat* gray);
  std::string device_;
  int fd_ = -1;
  int width_ = 0, height_ = 0;
  unsigned pixel_format_ = 0;
  struct Buffer {
    void* start = nullptr;
    size_t length = 0;
  };
  std::vector<Buffer> buffers_;
  bool streaming_ = false;
  long long max_frames_ = 0;
  long long next_id_ = 0;
  double t0_s_ = -1;
  ImageDecoder decoder_;
};

}  // namespace mavloc
