#include "runtime/image_decoder.h"

#include <cstring>
#include <limits>

#include <png.h>
#include <turbojpeg.h>

namespace mavloc {
namespace {

constexpr uint8_t kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};

// A JPEG ends with the EOI marker FF D9 (possibly followed by padding
// zeros). libjpeg decodes a truncated file with a grey tail and a warning;
// the check here refuses it without starting the decoder.
bool EndsWithJpegEoi(const uint8_t* data, size_t n) {
  while (n > 2 && data[n - 1] == 0) --n;
  return n >= 4 && data[n - 2] == 0xFF && data[n - 1] == 0xD9;
}

bool PngSize(const uint8_t* data, size_t bytes, ImageSize* size, const char** why) {
  // The IHDR chunk is first: signature (8), length (4), "IHDR" (4), width, height (big endian).
  if (bytes < 24 || std::memcmp(data + 12, "IHDR", 4) != 0) {
    *why = "corrupt PNG (no IHDR header)";
    return false;
  }
  auto be32 = [&](size_t at) {
    return (uint32_t{data[at]} << 24) | (uint32_t{data[at + 1]} << 16) | (uint32_t{data[at + 2]} << 8) | data[at + 3];
  };
  const uint32_t w = be32(16), h = be32(20);
  if (w == 0 || h == 0 || w > (1u << 16) || h > (1u << 16)) {
    *why = "corrupt PNG (impossible size in IHDR)";
    return false;
  }
  size->width = static_cast<int>(w);
  size->height = static_cast<int>(h);
  return true;
}

}  // namespace

ImageFormat SniffImageFormat(const uint8_t* data, size_t size) {
  if (size >= 3 && data[0] == 0xFF && data[1] == 0xD8 && data[2] == 0xFF) return ImageFormat::kJpeg;
  if (size >= 8 && std::memcmp(data, kPngSignature, 8) == 0) return ImageFormat::kPng;
  return ImageFormat::kUnknown;
}

ImageDecoder::ImageDecoder() : jpeg_(tjInitDecompress()) {}

ImageDecoder::~ImageDecoder() {
  if (jpeg_) tjDestroy(static_cast<tjhandle>(jpeg_));
}

bool ImageDecoder::ReadSize(const uint8_t* data, size_t bytes, ImageSize* size, const char** why) {
  switch (SniffImageFormat(data, bytes)) {
    case ImageFormat::kPng:
      return PngSize(data, bytes, size, why);
    case ImageFormat::kJpeg: {
      if (!jpeg_) {
        *why = "the JPEG decoder could not be initialised";
        return false;
      }
      if (!EndsWithJpegEoi(data, bytes)) {
        *why = "truncated JPEG (no end-of-image marker)";
        return false;
      }
      if (bytes > std::numeric_limits<unsigned long>::max()) {
        *why = "JPEG too large";
        return false;
      }
      int w = 0, h = 0, subsampling = 0, colorspace = 0;
      if (tjDecompressHeader3(static_cast<tjhandle>(jpeg_), data, static_cast<unsigned long>(bytes), &w, &h,
                              &subsampling, &colorspace) != 0) {
        *why = "corrupt JPEG (unreadable header)";
        return false;
      }
      size->width = w;
      size->height = h;
      return true;
    }
    case ImageFormat::kUnknown:
      break;
  }
  *why = "not a JPEG or PNG image";
  return false;
}

bool ImageDecoder::DecodeGray(const uint8_t* data, size_t bytes, uint8_t* gray, int width, int height,
                              size_t stride, const char** why) {
  const ImageFormat format = SniffImageFormat(data, bytes);
  if (format == ImageFormat::kJpeg) {
    // STOPONWARNING: a warning (premature end, corrupt data) ends the decode
    // with an error; LIMITSCANS bounds the work a hostile progressive file can cause.
    const int flags = TJFLAG_STOPONWARNING | TJFLAG_LIMITSCANS;
    if (tjDecompress2(static_cast<tjhandle>(jpeg_), data, static_cast<unsigned long>(bytes), gray, width,
                      static_cast<int>(stride), height, TJPF_GRAY, flags) != 0) {
      *why = tjGetErrorCode(static_cast<tjhandle>(jpeg_)) == TJERR_WARNING ? "corrupt JPEG (decoder warning)"
                                                                           : "corrupt JPEG (decoder error)";
      return false;
    }
    return true;
  }
  if (format == ImageFormat::kPng) {
    png_image image;
    std::memset(&image, 0, sizeof image);
    image.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_memory(&image, data, bytes)) {
      png_image_free(&image);
      *why = "corrupt PNG (unreadable header)";
      return false;
    }
    if (static_cast<int>(image.width) != width || static_cast<int>(image.height) != height) {
      png_image_free(&image);
      *why = "PNG size differs from its header check";
      return false;
    }
    image.format = PNG_FORMAT_GRAY;
    const bool ok = png_image_finish_read(&image, nullptr, gray, static_cast<png_int_32>(stride), nullptr) != 0;
    const bool warned = (image.warning_or_error & PNG_IMAGE_WARNING) != 0;
    png_image_free(&image);
    if (!ok || warned) {
      *why = ok ? "corrupt PNG (decoder warning)" : "corrupt PNG (decoder error)";
      return false;
    }
    return true;
  }
  *why = "not a JPEG or PNG image";
  return false;
}

}  // namespace mavloc
