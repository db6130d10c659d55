// Fuzz target: TileReader::Open on any bytes (common/tile_reader.h). A
// tile that opens must be safe to read through every accessor, with only
// finite numbers; anything else must be an InputError.
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "common/error.h"
#include "common/tile_format.h"
#include "common/tile_reader.h"
#include "tests/fuzz/fuzz_input.h"

namespace {

void Require(bool ok) {
  if (!ok) std::abort();  // a tile the reader let through holds a bad value
}

void ReadEverything(const mavloc::TileReader& tile) {
  for (size_t i = 0; i < tile.num_panoramas(); ++i) Require(tile.panorama(i).world_from_pano.position.allFinite());
  for (size_t i = 0; i < tile.num_cutouts(); ++i) {
    const mavloc::TileCutoutView c = tile.cutout(i);
    Require(c.world_from_cam.position.allFinite() && std::isfinite(c.fx) && c.fx > 0);
    for (const mavloc::TileKeypoint& k : tile.cutout_keypoints(i)) Require(std::isfinite(k.x) && std::isfinite(k.y));
    for (const mavloc::TilePoint3f& p : tile.cutout_points3d(i)) Require(std::isfinite(p.x + p.y + p.z));
    Require(tile.cutout_descriptors(i).size() == size_t{c.feature_count} * tile.descriptor_bytes());
  }
}

// Inputs of even length get both checksums recomputed over their bytes, so
// that mutations reach the FlatBuffers verifier and the content checks
// behind the checksum (a forger's tile); odd ones are read as they are.
std::vector<uint8_t> WithForgedChecksums(const uint8_t* data, size_t size) {
  std::vector<uint8_t> bytes(data, data + size);
  mavloc::TileHeader h;
  if (size % 2 != 0 || size < sizeof h) return bytes;
  std::memcpy(&h, bytes.data(), sizeof h);
  if (h.payload_offset <= size && h.payload_size <= size - h.payload_offset)
    h.payload_checksum = mavloc::Xxh64(bytes.data() + h.payload_offset, h.payload_size);
  h.header_checksum = mavloc::TileHeaderChecksum(h);
  std::memcpy(bytes.data(), &h, sizeof h);
  return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::vector<uint8_t> bytes = WithForgedChecksums(data, size);
  const std::string& path = mavloc::fuzz::WriteScratch(bytes.data(), bytes.size(), ".mavdb");
  try {
    ReadEverything(*mavloc::TileReader::Open(path));
  } catch (const mavloc::InputError&) {
  }
  return 0;
}
