// Writes the tile database (.mavdb, layout in common/tile_format.h) from a
// plain in-memory TileContent that the builder fills. The spatial grid of
// cutout positions and the WGS84 <-> world transform over the tile's extent
// (common/geo_transform.h, fitted with PROJ) are derived here, so they
// always agree with the cutouts.
//
// Atomic: the file is written to "<path>.tmp-<pid>", fsynced, renamed over
// <path>, and the directory fsynced. On any failure the temp file is removed
// and InputError is thrown; <path> is then untouched (absent, or the previous
// complete tile). A process killed midway leaves at most its temp file, never
// a partial <path>; the next WriteTile to the same path removes temp files of
// dead processes.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "common/rotation.h"
#include "common/tile_format.h"

namespace mavloc {

struct TileContentPanorama {
  std::string id;
  Pose world_from_pano;         // refined, absolute world coordinates
  Pose geotag_world_from_pano;  // from the geotag, absolute
  bool refined = false;
  double score_before = 0, score_after = 0;
};

struct TileContentCutout {
  std::string id;              // e.g. "<pano_id>_y090_p20"
  uint32_t panorama = 0;       // index into TileContent::panoramas
  double yaw_deg = 0, pitch_deg = 0, hfov_deg = 0;
  uint32_t width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Pose world_from_cam;         // absolute camera centre
  uint32_t feature_begin = 0;  // range in the TileContent feature arrays
  uint32_t feature_count = 0;
  fb::CutoutKind kind = fb::CutoutKind::PanoramaCutout;
};

// Vocabulary tree + inverted file (schemas/tile.fbs, table GlobalIndex).
// All empty is valid: a tile without a global index.
struct TileContentGlobalIndex {
  fb::DescriptorType descriptor_type = fb::DescriptorType::None;
  uint32_t descriptor_bytes = 0;
  std::vector<uint32_t> level_sizes;  // nodes per level; last level = words
  std::vector<uint8_t> centroids;     // sum(level_sizes) * descriptor_bytes, level after level
  std::vector<uint32_t> word_begin;   // words + 1 (CSR), or empty with no words
  std::vector<TilePosting> postings;
  std::vector<float> word_idf;        // words, or empty
  std::vector<float> cutout_norms;    // cutouts, or empty
  std::string scoring;
};

struct TileContentProvenance {
  std::string builder_version;
  std::string git_describe;
  std::string dataset_name;
  std::string dataset_path;
  std::string options_text;
  std::string created_utc;  // optional; empty keeps the build bit-reproducible
  std::vector<std::pair<std::string, double>> stage_timings_s;
};

struct TileContent {
  std::string crs = "EPSG:21781";
  Vec3 origin = Vec3::Zero();  // absolute E, N, U; every stored position is relative to it
  std::vector<TileContentPanorama> panoramas;
  std::vector<TileContentCutout> cutouts;
  // Features of all cutouts; one entry (or descriptor_bytes bytes) per feature.
  std::vector<TileKeypoint> keypoints;
  fb::DescriptorType descriptor_type = fb::DescriptorType::None;
  uint32_t descriptor_bytes = 0;        // stride of one descriptor
  std::vector<uint8_t> descriptors;     // keypoints.size() * descriptor_bytes
  std::vector<TilePoint3f> points3d;    // relative to origin
  std::vector<float> feature_quality;   // per feature, or empty
  TileFeaturePreprocessing feature_preprocessing;  // how the descriptors were computed
  double grid_cell_m = 25.0;            // spatial index cell size
  // The WGS84 transform holds over the box of the panoramas and cutouts
  // grown by this margin horizontally, and over their heights from 500 m
  // below to 1500 m above (GPS heights in a city are tens of metres off).
  double geo_margin_m = 1000.0;
  TileContentGlobalIndex global_index;
  TileContentProvenance provenance;
};

struct TileWriteOptions {
  // Called after each chunk written to the temp file (bytes so far, total);
  // may throw to abort the write (tests use it to simulate failures).
  std::function<void(uint64_t written_bytes, uint64_t total_bytes)> on_progress;
  size_t chunk_bytes = size_t{4} << 20;
};

// Checks the content (sizes, ranges, finite values); throws InputError(path, problem).
void CheckTileContent(const TileContent& content, const std::string& path_for_errors);

// Checks, serialises and writes atomically. Throws InputError on any failure.
void WriteTile(const std::string& path, const TileContent& content, const TileWriteOptions& options = {});

}  // namespace mavloc
