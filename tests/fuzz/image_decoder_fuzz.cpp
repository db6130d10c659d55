// Fuzz target: the frame decoder (runtime/image_decoder.h) on any bytes:
// the header's size first, then the decode into a buffer of that size.
// Sizes above 4096 x 4096 are not decoded (the runtime refuses a frame of
// another size than the camera's before decoding it).
#include <vector>

#include "runtime/image_decoder.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static mavloc::ImageDecoder decoder;
  static std::vector<uint8_t> gray;
  mavloc::ImageSize image;
  const char* why = nullptr;
  if (!decoder.ReadSize(data, size, &image, &why)) return 0;
  if (image.width <= 0 || image.height <= 0 || image.width > 4096 || image.height > 4096) return 0;
  gray.resize(static_cast<size_t>(image.width) * static_cast<size_t>(image.height));
  decoder.DecodeGray(data, size, gray.data(), image.width, image.height, static_cast<size_t>(image.width), &why);
  return 0;
}
