// Decodes a JPEG (libjpeg-turbo's TurboJPEG API) or PNG (libpng's simplified
// API) held in memory straight into a caller's 8-bit gray buffer, without
// OpenCV's codecs. The size is read from the header first, so a frame of
// another size is refused before any pixel is decoded and the buffer is
// never reallocated. Any codec warning (truncated data, corrupt entropy
// segments, extraneous bytes) fails the decode: such a frame is a bad frame,
// never a good one.
//
// The codec libraries allocate their own working memory on every decode
// (libjpeg's per-image pools, libpng's read structs); docs/runtime.md gives
// the count per frame. Nothing else here allocates per frame.
#pragma once

#include <cstddef>
#include <cstdint>

namespace mavloc {

enum class ImageFormat : uint8_t { kUnknown, kJpeg, kPng };

// From the first bytes (JPEG SOI FF D8 FF, the PNG signature).
ImageFormat SniffImageFormat(const uint8_t* data, size_t size);

struct ImageSize {
  int width = 0, height = 0;
};

class ImageDecoder {
 public:
  ImageDecoder();
  ~ImageDecoder();
  ImageDecoder(const ImageDecoder&) = delete;
  ImageDecoder& operator=(const ImageDecoder&) = delete;

  // Reads the image's size from its header into *size. False (and *why set
  // to a static description) if the data is not a readable JPEG/PNG header.
  bool ReadSize(const uint8_t* data, size_t bytes, ImageSize* size, const char** why);

  // Decodes into gray (width x height 8-bit, rows `stride` bytes apart),
  // which must be the size ReadSize gave. False with *why on any error or
  // codec warning; the buffer's contents are then unspecified.
  bool DecodeGray(const uint8_t* data, size_t bytes, uint8_t* gray, int width, int height, size_t stride,
                  const char** why);

 private:
  void* jpeg_ = nullptr;  // tjhandle
};

}  // namespace mavloc
