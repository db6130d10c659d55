// The on-disk layout of a mavloc tile database (.mavdb): a fixed header, zero
// padding up to a 4096-byte boundary, then the FlatBuffer payload of
// schemas/tile.fbs. Shared by the writer (builder/tile_writer.h) and the
// reader (common/tile_reader.h); docs/tile_format.md explains the choices.
//
//   offset 0     TileHeader (64 bytes, little endian)
//   64 .. 4095   zero bytes (checked at load: a flipped bit there is refused)
//   4096 ..      payload: FlatBuffer, payload_size bytes, then end of file
//
// The payload starts on a page boundary, so the 64-byte alignment that the
// FlatBuffer keeps for descriptor and centroid blocks (relative to its own
// start) holds in the mmap too: the matcher reads descriptors in place.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <string>

#include "schemas/tile_generated.h"

namespace mavloc {

static_assert(std::endian::native == std::endian::little,
              "the tile format is little endian and read in place");

// "MAVDB", NUL, CR, LF: a text-mode transfer that mangles line ends breaks it.
inline constexpr char kTileMagic[8] = {'M', 'A', 'V', 'D', 'B', '\0', '\r', '\n'};
// Version of the header/padding layout around the payload.
inline constexpr uint32_t kTileFormatVersion = 1;
// Version of schemas/tile.fbs; the schema itself is the source of truth.
inline constexpr uint32_t kTileSchemaVersion = static_cast<uint32_t>(fb::SchemaVersion::Current);
inline constexpr uint64_t kTilePayloadOffset = 4096;
// Alignment of the descriptor and centroid blocks in the payload.
inline constexpr size_t kTileBlockAlignment = 64;
// FlatBuffers uses 32-bit offsets: a payload must stay below this (2 GiB - 1).
inline constexpr uint64_t kTileMaxPayloadBytes = (uint64_t{1} << 31) - 1;

// Checksum algorithms known to this reader (TileHeader::checksum_algorithm).
enum class TileChecksumAlgorithm : uint32_t { kXxh64 = 1 };

// The 64-byte header. Field offsets are part of the format: magic, the two
// versions and the header checksum never move, so any future reader can
// tell "other version" from "not a tile".
struct TileHeader {
  char magic[8];                // kTileMagic
  uint32_t format_version;      // kTileFormatVersion
  uint32_t schema_version;      // kTileSchemaVersion
  uint32_t flags;               // 0; reserved for future use
  uint32_t checksum_algorithm;  // TileChecksumAlgorithm
  uint64_t payload_offset;      // kTilePayloadOffset
  uint64_t payload_size;        // bytes; file size = payload_offset + payload_size
  uint64_t payload_checksum;    // XXH64 (seed 0) of the payload bytes
  uint64_t reserved;             // zero
  uint64_t header_checksum;     // XXH64 (seed 0) of the 56 bytes before it
};
static_assert(sizeof(TileHeader) == 64, "TileHeader is 64 bytes on disk");
static_assert(offsetof(TileHeader, header_checksum) == 56);

// XXH64 of Yann Collet (xxHash, BSD-2, public specification
// github.com/Cyan4973/xxHash/blob/dev/doc/xxhash_spec.md), written from the
// specification: about 10 GB/s on one core, so a 1 GB tile verifies in a
// fraction of a second, and any single-bit error changes the value.
uint64_t Xxh64(const void* data, size_t size, uint64_t seed = 0);

// The same hash over data given in pieces: Xxh64Stream s; s.Update(a, n);
// s.Update(b, m); s.Digest() == Xxh64(a followed by b). The reader streams
// the file through it with pread, 3-4x faster than faulting in the mapping.
class Xxh64Stream {
 public:
  explicit Xxh64Stream(uint64_t seed = 0);
  void Update(const void* data, size_t size);
  uint64_t Digest() const;

 private:
  uint64_t seed_;
  uint64_t lanes_[4];
  uint64_t total_ = 0;
  unsigned char pending_[32];
  size_t pending_size_ = 0;
};

// Checksum of the header bytes before header_checksum.
uint64_t TileHeaderChecksum(const TileHeader& header);

// Plain mirrors of the schema's structs, read in place from the payload
// (same size, alignment and field order as the generated fb:: structs, which
// the static_asserts below and the tile tests pin down).
struct TileKeypoint {
  float x = 0, y = 0;     // pixels
  float size = 0;         // diameter, pixels
  float angle = -1;       // degrees
  float response = 0;
  int16_t octave = 0;
  uint16_t view_id = 0;   // simulated view that produced it, 0: the cutout
};
struct TilePoint3f {
  float x = 0, y = 0, z = 0;  // metres, relative to the tile origin
};
// Tile.feature_preprocessing as plain values (schemas/tile.fbs); the
// defaults are what a tile without the table means.
struct TileFeaturePreprocessing {
  float contrast_clip = 0;
  uint32_t contrast_tile_px = 64;
  float presmooth_sigma_px = 0;
  bool upright = false;
  float local_norm_sigma_px = 0;
  float local_norm_floor = 8;
};
// Empty if the values are in range (what the writer may write and the
// reader accepts), else the reason.
std::string CheckFeaturePreprocessing(const TileFeaturePreprocessing& p);
struct TilePosting {
  uint32_t cutout = 0;
  float weight = 0;
};
static_assert(sizeof(TileKeypoint) == sizeof(fb::Keypoint) && alignof(TileKeypoint) == alignof(fb::Keypoint));
static_assert(sizeof(TilePoint3f) == sizeof(fb::Vec3f) && alignof(TilePoint3f) == alignof(fb::Vec3f));
static_assert(sizeof(TilePosting) == sizeof(fb::Posting) && alignof(TilePosting) == alignof(fb::Posting));

// Short name of a descriptor type ("orb", "akaze", "brisk", "sift_u8", "float32", "none").
const char* DescriptorTypeName(fb::DescriptorType type);

}  // namespace mavloc
