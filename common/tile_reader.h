// The tile database as the runtime sees it: the .mavdb file mapped read-only
// (mmap, MAP_PRIVATE) and verified once at Open, then read in place through
// typed, zero-copy accessors. Nothing here allocates after Open, and no
// accessor copies descriptors or points: spans point into the mapping, which
// lives as long as the TileReader.
//
// Verification at Open, in this order (each failure throws InputError naming
// the file and the problem): size >= header, magic, format and schema version
// (a message naming both versions), header checksum, zero padding, payload
// offset/size against the file size (truncated or appended-to files),
// XXH64 checksum of the payload (bit flips), the FlatBuffers Verifier
// (foreign or corrupt structure), then the cross references (feature ranges,
// panorama indices, grid and inverted-file CSR arrays, 64-byte alignment).
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>

#include "common/camera.h"
#include "common/geo_transform.h"
#include "common/rotation.h"
#include "common/tile_format.h"

namespace mavloc {

struct TileOpenOptions {
  // The full payload checksum reads every byte once (about 0.5 s per GB from
  // the page cache on the loaded 2-core build machine). Skip it only on a hot start path that verified the same
  // file before; the structural checks always run.
  bool verify_checksum = true;
  // Pre-fault the whole mapping (MAP_POPULATE) so that the first frames do
  // not pay page faults; costs load time and resident memory.
  bool populate = false;
};

// A panorama as stored: poses are absolute (origin added back, doubles).
struct TilePanoramaView {
  std::string_view id;
  Pose world_from_pano;         // refined
  Pose geotag_world_from_pano;  // before refinement
  bool refined = false;
  double score_before = 0, score_after = 0;
};

struct TileCutoutView {
  std::string_view id;
  uint32_t panorama = 0;
  double yaw_deg = 0, pitch_deg = 0, hfov_deg = 0;
  uint32_t width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Pose world_from_cam;  // absolute camera position
  uint32_t feature_begin = 0, feature_count = 0;
  bool air_view = false;  // builder/air_views.h: a virtual drone view, not a panorama cutout

  // The cutout's undistorted pinhole.
  PinholeCamera Camera() const {
    PinholeCamera cam;
    cam.width = static_cast<int>(width);
    cam.height = static_cast<int>(height);
    cam.fx = fx;
    cam.fy = fy;
    cam.cx = cx;
    cam.cy = cy;
    return cam;
  }
};

struct TileStageTiming {
  std::string_view name;
  double seconds = 0;
};

struct TileProvenanceView {
  std::string_view builder_version, git_describe, dataset_name, dataset_path, options_text, created_utc;
  size_t num_stage_timings = 0;
};

class TileReader {
 public:
  // Maps and verifies the tile. Throws InputError(path, problem).
  static std::unique_ptr<TileReader> Open(const std::string& path, const TileOpenOptions& options = {});
  ~TileReader();
  TileReader(const TileReader&) = delete;
  TileReader& operator=(const TileReader&) = delete;

  // ---- file ------------------------------------------------------------------
  const std::string& path() const { return path_; }
  uint64_t file_bytes() const { return file_bytes_; }
  const TileHeader& header() const { return *reinterpret_cast<const TileHeader*>(map_); }
  bool checksum_verified() const { return checksum_verified_; }
  double open_ms() const { return open_ms_; }  // mmap + verification, wall time

  // ---- frame -----------------------------------------------------------------
  uint32_t schema_version() const { return header().schema_version; }
  std::string_view crs() const;
  // Absolute E, N, U of the local origin; every stored position is relative to it.
  Vec3 origin() const { return origin_; }
  // WGS84 <-> world over the tile's extent (common/geo_transform.h).
  const TileGeoTransform& geo_transform() const { return geo_transform_; }

  // ---- panoramas and cutouts -------------------------------------------------
  size_t num_panoramas() const;
  TilePanoramaView panorama(size_t index) const;
  size_t num_cutouts() const;
  TileCutoutView cutout(size_t index) const;
  // Camera centre of a cutout relative to the origin, without building a Pose.
  Vec3 cutout_position_rel(size_t index) const;
  // Index of the panorama a cutout was made from.
  uint32_t cutout_panorama(size_t index) const;
  // Panorama centre relative to the origin, without building a Pose.
  Vec3 panorama_position_rel(size_t index) const;

  // ---- features (all cutouts, cutout after cutout) ----------------------------
  size_t num_features() const { return keypoints_.size(); }
  fb::DescriptorType descriptor_type() const { return descriptor_type_; }
  uint32_t descriptor_bytes() const { return descriptor_bytes_; }  // stride
  // How the descriptors were computed; the runtime must do the same.
  const TileFeaturePreprocessing& feature_preprocessing() const { return feature_preprocessing_; }
  std::span<const TileKeypoint> keypoints() const { return keypoints_; }
  std::span<const uint8_t> descriptors() const { return descriptors_; }  // 64-byte aligned
  std::span<const TilePoint3f> points3d() const { return points3d_; }    // relative to origin()
  std::span<const float> feature_quality() const { return feature_quality_; }  // may be empty
  // The same, restricted to one cutout.
  std::span<const TileKeypoint> cutout_keypoints(size_t cutout) const;
  std::span<const uint8_t> cutout_descriptors(size_t cutout) const;
  std::span<const TilePoint3f> cutout_points3d(size_t cutout) const;
  const uint8_t* descriptor(size_t feature) const { return descriptors_.data() + feature * descriptor_bytes_; }

  // ---- spatial index ---------------------------------------------------------
  // Cutouts whose camera centre lies within radius_m of (e, n) (absolute
  // world coordinates, horizontal distance). Writes up to `capacity` cutout
  // indices into `out` (grid order, not sorted by distance) and returns how
  // many there are in total: a result > capacity means `out` is incomplete.
  // No allocation.
  size_t CutoutsWithin(double e, double n, double radius_m, uint32_t* out, size_t capacity) const;
  double grid_cell_m() const;
  uint32_t grid_cols() const;
  uint32_t grid_rows() const;

  // ---- global index (empty spans if the tile has none) ------------------------
  fb::DescriptorType vocabulary_descriptor_type() const;
  uint32_t vocabulary_descriptor_bytes() const;
  std::span<const uint32_t> vocabulary_level_sizes() const { return level_sizes_; }
  std::span<const uint8_t> vocabulary_centroids() const { return centroids_; }  // 64-byte aligned
  size_t num_words() const { return level_sizes_.empty() ? 0 : level_sizes_.back(); }
  // First node of each level in vocabulary_centroids() (in nodes).
  size_t vocabulary_level_begin(size_t level) const;
  std::span<const uint32_t> word_begin() const { return word_begin_; }  // num_words() + 1, CSR
  std::span<const TilePosting> postings() const { return postings_; }
  std::span<const TilePosting> word_postings(size_t word) const;
  std::span<const float> word_idf() const { return word_idf_; }
  std::span<const float> cutout_norms() const { return cutout_norms_; }
  std::string_view scoring() const;

  // ---- provenance ------------------------------------------------------------
  TileProvenanceView provenance() const;
  TileStageTiming stage_timing(size_t index) const;

  // Raw FlatBuffer root, for tools.
  const fb::Tile* root() const { return root_; }

 private:
  TileReader() = default;
  void Verify(const TileOpenOptions& options, int fd);
  void VerifyContent();
  void ReadGeoTransform();

  std::string path_;
  const uint8_t* map_ = nullptr;
  size_t map_bytes_ = 0;
  uint64_t file_bytes_ = 0;
  bool checksum_verified_ = false;
  double open_ms_ = 0;
  const fb::Tile* root_ = nullptr;
  Vec3 origin_ = Vec3::Zero();
  TileGeoTransform geo_transform_;
  fb::DescriptorType descriptor_type_ = fb::DescriptorType::None;
  TileFeaturePreprocessing feature_preprocessing_;
  uint32_t descriptor_bytes_ = 0;
  std::span<const TileKeypoint> keypoints_;
  std::span<const uint8_t> descriptors_;
  std::span<const TilePoint3f> points3d_;
  std::span<const float> feature_quality_;
  std::span<const uint32_t> cell_begin_, cell_items_;
  std::span<const uint32_t> level_sizes_;
  std::span<const uint8_t> centroids_;
  std::span<const uint32_t> word_begin_;
  std::span<const TilePosting> postings_;
  std::span<const float> word_idf_, cutout_norms_;
};

}  // namespace mavloc
