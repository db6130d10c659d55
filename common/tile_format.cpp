// XXH64 and the small helpers of the tile file layout (common/tile_format.h).
#include "common/tile_format.h"

#include <algorithm>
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

// 32-byte stripes into the four lanes; returns the bytes consumed.
size_t Stripes(uint64_t lanes[4], const unsigned char* p, size_t size) {
  // Four independent lanes: their multiplications overlap in the pipeline,
  // which is where the speed comes from.
  uint64_t v1 = lanes[0], v2 = lanes[1], v3 = lanes[2], v4 = lanes[3];
  size_t done = 0;
  for (; done + 32 <= size; done += 32) {
    v1 = Round(v1, Load64(p + done));
    v2 = Round(v2, Load64(p + done + 8));
    v3 = Round(v3, Load64(p + done + 16));
    v4 = Round(v4, Load64(p + done + 24));
  }
  lanes[0] = v1;
  lanes[1] = v2;
  lanes[2] = v3;
  lanes[3] = v4;
  return done;
}

void InitLanes(uint64_t lanes[4], uint64_t seed) {
  lanes[0] = seed + kP1 + kP2;
  lanes[1] = seed + kP2;
  lanes[2] = seed;
  lanes[3] = seed - kP1;
}

// The lanes (if any stripe was consumed), the total length, the last < 32
// bytes, and the final avalanche.
uint64_t Finish(const uint64_t lanes[4], uint64_t seed, uint64_t total, const unsigned char* p, size_t rest) {
  uint64_t acc;
  if (total >= 32) {
    acc = std::rotl(lanes[0], 1) + std::rotl(lanes[1], 7) + std::rotl(lanes[2], 12) + std::rotl(lanes[3], 18);
    for (int i = 0; i < 4; ++i) acc = Merge(acc, lanes[i]);
  } else {
    acc = seed + kP5;
  }
  acc += total;
  const unsigned char* const end = p + rest;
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

}  // namespace

uint64_t Xxh64(const void* data, size_t size, uint64_t seed) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  uint64_t lanes[4];
  InitLanes(lanes, seed);
  const size_t done = Stripes(lanes, p, size);
  return Finish(lanes, seed, size, p + done, size - done);
}

Xxh64Stream::Xxh64Stream(uint64_t seed) : seed_(seed) { InitLanes(lanes_, seed); }

void Xxh64Stream::Update(const void* data, size_t size) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  total_ += size;
  if (pending_size_ > 0) {
    const size_t take = std::min(size, sizeof pending_ - pending_size_);
    std::memcpy(pending_ + pending_size_, p, take);
    pending_size_ += take;
    p += take;
    size -= take;
    if (pending_size_ < sizeof pending_) return;
    Stripes(lanes_, pending_, sizeof pending_);
    pending_size_ = 0;
  }
  const size_t done = Stripes(lanes_, p, size);
  pending_size_ = size - done;
  std::memcpy(pending_, p + done, pending_size_);
}

uint64_t Xxh64Stream::Digest() const { return Finish(lanes_, seed_, total_, pending_, pending_size_); }

uint64_t TileHeaderChecksum(const TileHeader& header) {
  return Xxh64(&header, offsetof(TileHeader, header_checksum), 0);
}

std::string CheckFeaturePreprocessing(const TileFeaturePreprocessing& p) {
  if (!(p.contrast_clip >= 0 && p.contrast_clip <= 256)) return "contrast_clip outside [0, 256]";
  if (p.contrast_tile_px < 8) return "contrast_tile_px below 8";
  if (!(p.presmooth_sigma_px >= 0 && p.presmooth_sigma_px <= 5)) return "presmooth_sigma_px outside [0, 5]";
  if (!(p.local_norm_sigma_px >= 0 && p.local_norm_sigma_px <= 100)) return "local_norm_sigma_px outside [0, 100]";
  if (!(p.local_norm_floor >= 0.5f && p.local_norm_floor <= 128)) return "local_norm_floor outside [0.5, 128]";
  return {};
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
