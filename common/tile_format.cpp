// XXH64 and the small helpers of the tile file layout (common/tile_format.h).
#include "common/tile_format.h"

#include <cstring>

namespace mavloc {
namespace {

constexpr uint64_t kP1 = 0x9E3779B185EBCA87ULL;
constexpr uint64_t kP2 = 0xC2B2AE3D27D4EB4FULL;
constexpr uint64_t kP3 = 0x165667B19E3779F9ULL;
constexpr uint64_t kP4 = 0x85EBCA77C2B2AE63ULL;
constexpr uint64_t kP5 = 0x27D4EB2F165667C5ULL;

inline uint64_t Load64(const unsigned char* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);  // unaligned-safe; little endian (static_assert in the header)
  return v;
}
inline uint32_t Load32(const unsigned char* p) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}
inline uint64_t Round(uint64_t acc, uint64_t lane) {
  acc += lane * kP2;
  acc = std::rotl(acc, 31);
  return acc * kP1;
}
inline uint64_t Merge(uint64_t acc, uint64_t lane_acc) {
  acc ^= Round(0, lane_acc);
  return acc * kP1 + kP4;
}

}  // namespace

uint64_t Xxh64(const void* data, size_t size, uint64_t seed) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  const unsigned char* const end = p + size;
  uint64_t acc;
  if (size >= 32) {
    // Four independent lanes over 32-byte stripes: the multiplications of the
    // lanes overlap in the pipeline, which is where the speed comes from.
    uint64_t v1 = seed + kP1 + kP2, v2 = seed + kP2, v3 = seed, v4 = seed - kP1;
    const unsigned char* const last_stripe = end - 32;
    do {
      v1 = Round(v1, Load64(p));
      v2 = Round(v2, Load64(p + 8));
      v3 = Round(v3, Load64(p + 16));
      v4 = Round(v4, Load64(p + 24));
      p += 32;
    } while (p <= last_stripe);
    acc = std::rotl(v1, 1) + std::rotl(v2, 7) + std::rotl(v3, 12) + std::rotl(v4, 18);
    acc = Merge(acc, v1);
    acc = Merge(acc, v2);
    acc = Merge(acc, v3);
    acc = Merge(acc, v4);
  } else {
    acc = seed + kP5;
  }
  acc += static_cast<uint64_t>(size);
  while (end - p >= 8) {
    acc ^= Round(0, Load64(p));
    acc = std::rotl(acc, 27) * kP1 + kP4;
    p += 8;
  }
  if (end - p >= 4) {
    acc ^= static_cast<uint64_t>(Load32(p)) * kP1;
    acc = std::rotl(acc, 23) * kP2 + kP3;
    p += 4;
  }
  while (p < end) {
    acc ^= static_cast<uint64_t>(*p) * kP5;
    acc = std::rotl(acc, 11) * kP1;
    ++p;
  }
  acc ^= acc >> 33;
  acc *= kP2;
  acc ^= acc >> 29;
  acc *= kP3;
  acc ^= acc >> 32;
  return acc;
}

uint64_t TileHeaderChecksum(const TileHeader& header) {
  return Xxh64(&header, offsetof(TileHeader, header_checksum), 0);
}

const char* DescriptorTypeName(fb::DescriptorType type) {
  switch (type) {
    case fb::DescriptorType::None: return "none";
    case fb::DescriptorType::OrbBinary: return "orb";
    case fb::DescriptorType::AkazeBinary: return "akaze";
    case fb::DescriptorType::BriskBinary: return "brisk";
    case fb::DescriptorType::SiftU8: return "sift_u8";
    case fb::DescriptorType::Float32: return "float32";
  }
  return "unknown";
}

}  // namespace mavloc
