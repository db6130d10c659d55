// TileContent -> FlatBuffer payload -> header + padding + payload, written
// atomically (temp file, fsync, rename, fsync of the directory).
#include "builder/tile_writer.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>

#include "common/error.h"
#include "common/geo_transform_fit.h"

namespace mavloc {
namespace {

// Grids larger than this mean a cell size far too small for the tile extent.
constexpr uint64_t kMaxGridCells = uint64_t{1} << 24;

bool Finite(const Vec3& v) { return v.allFinite(); }
bool FinitePose(const Pose& p) { return p.position.allFinite() && p.world_from_cam.allFinite(); }

fb::Vec3d RelVec(const Vec3& absolute, const Vec3& origin) {
  const Vec3 r = absolute - origin;
  return fb::Vec3d(r.x(), r.y(), r.z());
}
fb::Quatd QuatOf(const Mat3& rotation) {
  Quat q(rotation);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1;  // canonical sign, as in the CSV writers
  return fb::Quatd(q.w(), q.x(), q.y(), q.z());
}

void CheckCsrContent(const std::vector<uint32_t>& begin, size_t entries, size_t items, const char* what,
                     const std::string& path) {
  if (begin.size() != entries + 1)
    throw InputError(path, std::string(what) + ": " + std::to_string(begin.size()) + " offsets, expected " +
                               std::to_string(entries + 1));
  if (begin[0] != 0 || begin.back() != items || !std::is_sorted(begin.begin(), begin.end()))
    throw InputError(path, std::string(what) + ": offsets must rise from 0 to " + std::to_string(items));
}

// The spatial grid of cutout camera positions (relative E, N), CSR form.
struct Grid {
  double min_e = 0, min_n = 0, cell_m = 25;
  uint32_t cols = 0, rows = 0;
  std::vector<uint32_t> cell_begin{0}, cell_items;
};

Grid BuildGrid(const TileContent& c, const std::string& path) {
  Grid g;
  g.cell_m = c.grid_cell_m;
  if (c.cutouts.empty()) return g;
  double min_e = INFINITY, min_n = INFINITY, max_e = -INFINITY, max_n = -INFINITY;
  std::vector<std::pair<double, double>> en(c.cutouts.size());
  for (size_t i = 0; i < c.cutouts.size(); ++i) {
    const Vec3 r = c.cutouts[i].world_from_cam.position - c.origin;
    en[i] = {r.x(), r.y()};
    min_e = std::min(min_e, r.x());
    max_e = std::max(max_e, r.x());
    min_n = std::min(min_n, r.y());
    max_n = std::max(max_n, r.y());
  }
  g.min_e = min_e;
  g.min_n = min_n;
  const uint64_t cols = static_cast<uint64_t>(std::floor((max_e - min_e) / g.cell_m)) + 1;
  const uint64_t rows = static_cast<uint64_t>(std::floor((max_n - min_n) / g.cell_m)) + 1;
  if (cols * rows > kMaxGridCells)
    throw InputError(path, "spatial grid of " + std::to_string(cols) + " x " + std::to_string(rows) +
                               " cells: grid_cell_m " + std::to_string(g.cell_m) + " is too small for the tile");
  g.cols = static_cast<uint32_t>(cols);
  g.rows = static_cast<uint32_t>(rows);
  auto cell_of = [&](size_t i) {
    // Clamp: the last row/column edge case of floor((max - min) / cell).
    const uint64_t col = std::min<uint64_t>(static_cast<uint64_t>((en[i].first - min_e) / g.cell_m), cols - 1);
    const uint64_t row = std::min<uint64_t>(static_cast<uint64_t>((en[i].second - min_n) / g.cell_m), rows - 1);
    return row * cols + col;
  };
  // Counting sort of the cutouts into cells: items keep the cutout order.
  g.cell_begin.assign(cols * rows + 1, 0);
  for (size_t i = 0; i < en.size(); ++i) ++g.cell_begin[cell_of(i) + 1];
  for (size_t k = 1; k < g.cell_begin.size(); ++k) g.cell_begin[k] += g.cell_begin[k - 1];
  std::vector<uint32_t> next(g.cell_begin.begin(), g.cell_begin.end() - 1);
  g.cell_items.resize(en.size());
  for (size_t i = 0; i < en.size(); ++i) g.cell_items[next[cell_of(i)]++] = static_cast<uint32_t>(i);
  return g;
}

// A vector whose data starts on a 64-byte boundary of the finished buffer.
// Not ForceVectorAlignment: FlatBuffers 2.0.8 caps that at
// FLATBUFFERS_MAX_ALIGNMENT = 32 and asserts in debug builds. PreAlign is
// what it does underneath; it also raises the buffer's minimum alignment to
// 64, so Finish pads the whole buffer to a multiple of 64 and offsets from
// the end (where FlatBuffers aligns) are aligned from the start too.
template <typename T>
flatbuffers::Offset<flatbuffers::Vector<T>> AlignedBytes(flatbuffers::FlatBufferBuilder& fbb, const std::vector<T>& v) {
  fbb.PreAlign(v.size() * sizeof(T), kTileBlockAlignment);
  return fbb.CreateVector(v);
}

// Plain mirror structs -> schema struct vectors (same layout, tile_format.h).
template <typename FbStruct, typename Plain>
flatbuffers::Offset<flatbuffers::Vector<const FbStruct*>> StructVector(flatbuffers::FlatBufferBuilder& fbb,
                                                                      const std::vector<Plain>& v) {
  static_assert(sizeof(FbStruct) == sizeof(Plain));
  return fbb.CreateVectorOfStructs(reinterpret_cast<const FbStruct*>(v.data()), v.size());
}

void WriteAll(int fd, const uint8_t* data, size_t size, const std::string& path) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw InputError(path, std::string("write failed: ") + std::strerror(errno));
    }
    data += n;
    size -= static_cast<size_t>(n);
  }
}

// Removes "<name>.tmp-<pid>" files of processes that no longer exist (a
// build killed midway). Best effort: errors are ignored.
void RemoveStaleTemps(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = target.filename().string() + ".tmp-";
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string digits = name.substr(prefix.size());
    if (!std::all_of(digits.begin(), digits.end(), [](char ch) { return ch >= '0' && ch <= '9'; }) ||
        digits.size() > 9)
      continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    if (pid == ::getpid()) continue;
    if (::kill(pid, 0) != 0 && errno == ESRCH) fs::remove(it->path(), ec);
  }
}

// One Geodesy per CRS for the life of the process: opening PROJ's database
// costs far more than the fit, and tests write many tiles.
const Geodesy& GeodesyFor(const std::string& crs) {
  static std::mutex mutex;
  static std::map<std::string, std::unique_ptr<Geodesy>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  std::unique_ptr<Geodesy>& g = cache[crs];
  if (!g) g = std::make_unique<Geodesy>(crs);
  return *g;
}

// The box the WGS84 transform must hold over (TileContent::geo_margin_m).
GeoBox GeoExtentOf(const TileContent& c) {
  GeoBox box{c.origin, c.origin};
  auto add = [&](const Vec3& p) {
    box.min = box.min.cwiseMin(p);
    box.max = box.max.cwiseMax(p);
  };
  for (const auto& p : c.panoramas) {
    add(p.world_from_pano.position);
    add(p.geotag_world_from_pano.position);
  }
  for (const auto& k : c.cutouts) add(k.world_from_cam.position);
  box.min -= Vec3(c.geo_margin_m, c.geo_margin_m, 500.0);
  box.max += Vec3(c.geo_margin_m, c.geo_margin_m, 1500.0);
  return box;
}

flatbuffers::Offset<fb::GeoPolynomial> PolynomialOf(flatbuffers::FlatBufferBuilder& fbb, const GeoPolynomial& p,
                                                    const Vec3& input_shift, const Vec3& output_shift) {
  std::vector<fb::Vec3d> coefficients;
  for (const Vec3& k : p.coefficients) coefficients.emplace_back(k.x(), k.y(), k.z());
  const fb::Vec3d centre = RelVec(p.input_centre, input_shift), scale(p.input_scale.x(), p.input_scale.y(), p.input_scale.z());
  const fb::Vec3d offset = RelVec(p.output_offset, output_shift);
  return fb::CreateGeoPolynomial(fbb, &centre, &scale, &offset, fbb.CreateVectorOfStructs(coefficients));
}

}  // namespace

void CheckTileContent(const TileContent& c, const std::string& path) {
  auto fail = [&](const std::string& what) { throw InputError(path, "tile content: " + what); };
  if (c.crs.empty()) fail("empty crs");
  if (!Finite(c.origin)) fail("origin is not finite");
  for (size_t i = 0; i < c.panoramas.size(); ++i) {
    const auto& p = c.panoramas[i];
    if (p.id.empty()) fail("panorama " + std::to_string(i) + " has no id");
    if (!FinitePose(p.world_from_pano) || !FinitePose(p.geotag_world_from_pano))
      fail("panorama '" + p.id + "' has a non-finite pose");
  }
  const size_t features = c.keypoints.size();
  for (size_t i = 0; i < c.cutouts.size(); ++i) {
    const auto& k = c.cutouts[i];
    if (k.id.empty()) fail("cutout " + std::to_string(i) + " has no id");
    if (k.panorama >= c.panoramas.size())
      fail("cutout '" + k.id + "' refers to panorama " + std::to_string(k.panorama) + " of " +
           std::to_string(c.panoramas.size()));
    if (!FinitePose(k.world_from_cam)) fail("cutout '" + k.id + "' has a non-finite pose");
    if (uint64_t{k.feature_begin} + k.feature_count > features)
      fail("cutout '" + k.id + "' features exceed the " + std::to_string(features) + " keypoints");
  }
  if (features > 0 && c.descriptor_bytes == 0) fail("descriptor_bytes is 0");
  if (const std::string why = CheckFeaturePreprocessing(c.feature_preprocessing); !why.empty())
    fail("feature preprocessing: " + why);
  if (c.descriptors.size() != features * uint64_t{c.descriptor_bytes})
    fail(std::to_string(c.descriptors.size()) + " descriptor bytes for " + std::to_string(features) + " x " +
         std::to_string(c.descriptor_bytes));
  if (c.points3d.size() != features) fail("points3d and keypoints differ in size");
  if (!c.feature_quality.empty() && c.feature_quality.size() != features)
    fail("feature_quality and keypoints differ in size");
  if (!(c.grid_cell_m > 0) || !std::isfinite(c.grid_cell_m)) fail("grid_cell_m must be > 0");
  if (!(c.geo_margin_m >= 0) || !std::isfinite(c.geo_margin_m)) fail("geo_margin_m must be >= 0");

  const auto& g = c.global_index;
  uint64_t nodes = 0;
  for (size_t l = 0; l < g.level_sizes.size(); ++l) {
    if (g.level_sizes[l] == 0) fail("global index level " + std::to_string(l) + " is empty");
    if (l > 0 && g.level_sizes[l] % g.level_sizes[l - 1] != 0)
      fail("global index level " + std::to_string(l) + " is not a multiple of the level above");
    nodes += g.level_sizes[l];
  }
  if (g.centroids.size() != nodes * g.descriptor_bytes) fail("global index centroid bytes differ from nodes x stride");
  const size_t words = g.level_sizes.empty() ? 0 : g.level_sizes.back();
  if (words > 0 || !g.word_begin.empty()) CheckCsrContent(g.word_begin, words, g.postings.size(), "inverted file", path);
  else if (!g.postings.empty()) fail("inverted file has postings but no words");
  for (const auto& p : g.postings)
    if (p.cutout >= c.cutouts.size()) fail("inverted file refers to cutout " + std::to_string(p.cutout));
  if (!g.word_idf.empty() && g.word_idf.size() != words) fail("word_idf size differs from the word count");
  if (!g.cutout_norms.empty() && g.cutout_norms.size() != c.cutouts.size())
    fail("cutout_norms size differs from the cutout count");

  // A cheap lower bound on the payload against the 2 GiB FlatBuffers limit.
  const uint64_t bulk = c.descriptors.size() + features * (sizeof(TileKeypoint) + sizeof(TilePoint3f) + 4) +
                        g.centroids.size() + g.postings.size() * sizeof(TilePosting) + c.cutouts.size() * 256;
  if (bulk >= kTileMaxPayloadBytes)
    fail("about " + std::to_string(bulk >> 20) + " MiB of data exceeds the 2 GiB limit of one tile: split the tile");
}

void WriteTile(const std::string& path, const TileContent& c, const TileWriteOptions& options) {
  CheckTileContent(c, path);
  const Grid grid = BuildGrid(c, path);

  // Sized for the bulk up front: growing by doubling would copy a large tile
  // several times and peak at twice its size.
  const auto& gi = c.global_index;
  const size_t estimate = c.descriptors.size() + c.keypoints.size() * sizeof(TileKeypoint) +
                          c.points3d.size() * sizeof(TilePoint3f) + c.feature_quality.size() * sizeof(float) +
                          gi.centroids.size() + gi.postings.size() * sizeof(TilePosting) +
                          (c.cutouts.size() + c.panoramas.size()) * 256 + grid.cell_begin.size() * 4 +
                          grid.cell_items.size() * 4 + (size_t{1} << 20);
  flatbuffers::FlatBufferBuilder fbb(estimate);
  // Big blocks first; the builder grows backwards, alignment is kept either way.
  const auto descriptors = AlignedBytes(fbb, c.descriptors);
  const auto keypoints = StructVector<fb::Keypoint>(fbb, c.keypoints);
  const auto points3d = StructVector<fb::Vec3f>(fbb, c.points3d);
  const auto quality = fbb.CreateVector(c.feature_quality);

  std::vector<flatbuffers::Offset<fb::Panorama>> panos;
  panos.reserve(c.panoramas.size());
  for (const auto& p : c.panoramas) {
    const auto id = fbb.CreateString(p.id);
    const fb::Vec3d pos = RelVec(p.world_from_pano.position, c.origin);
    const fb::Quatd q = QuatOf(p.world_from_pano.world_from_cam);
    const fb::Vec3d gpos = RelVec(p.geotag_world_from_pano.position, c.origin);
    const fb::Quatd gq = QuatOf(p.geotag_world_from_pano.world_from_cam);
    panos.push_back(fb::CreatePanorama(fbb, id, &pos, &q, &gpos, &gq, p.refined, p.score_before, p.score_after));
  }
  const auto panoramas = fbb.CreateVector(panos);

  std::vector<flatbuffers::Offset<fb::Cutout>> cuts;
  cuts.reserve(c.cutouts.size());
  for (const auto& k : c.cutouts) {
    const auto id = fbb.CreateString(k.id);
    const fb::Quatd q = QuatOf(k.world_from_cam.world_from_cam);
    const fb::Vec3d pos = RelVec(k.world_from_cam.position, c.origin);
    cuts.push_back(fb::CreateCutout(fbb, id, k.panorama, k.yaw_deg, k.pitch_deg, k.hfov_deg, k.width, k.height, k.fx,
                                    k.fy, k.cx, k.cy, &q, &pos, k.feature_begin, k.feature_count, k.kind));
  }
  const auto cutouts = fbb.CreateVector(cuts);

  const auto grid_fb = fb::CreateSpatialGrid(fbb, grid.min_e, grid.min_n, grid.cell_m, grid.cols, grid.rows,
                                             fbb.CreateVector(grid.cell_begin), fbb.CreateVector(grid.cell_items));

  const auto& g = c.global_index;
  const auto centroids = AlignedBytes(fbb, g.centroids);
  const auto global = fb::CreateGlobalIndex(fbb, g.descriptor_type, g.descriptor_bytes, fbb.CreateVector(g.level_sizes),
                                            centroids, fbb.CreateVector(g.word_begin),
                                            StructVector<fb::Posting>(fbb, g.postings), fbb.CreateVector(g.word_idf),
                                            fbb.CreateVector(g.cutout_norms), fbb.CreateString(g.scoring));

  const auto& pv = c.provenance;
  std::vector<flatbuffers::Offset<fb::StageTiming>> timings;
  for (const auto& [name, seconds] : pv.stage_timings_s)
    timings.push_back(fb::CreateStageTiming(fbb, fbb.CreateString(name), seconds));
  const auto provenance = fb::CreateProvenance(
      fbb, fbb.CreateString(pv.builder_version), fbb.CreateString(pv.git_describe), fbb.CreateString(pv.dataset_name),
      fbb.CreateString(pv.dataset_path), fbb.CreateString(pv.options_text), fbb.CreateString(pv.created_utc),
      fbb.CreateVector(timings));

  const TileFeaturePreprocessing& fp = c.feature_preprocessing;
  const auto preprocessing = fb::CreateFeaturePreprocessing(fbb, fp.contrast_clip, fp.contrast_tile_px,
                                                            fp.presmooth_sigma_px, fp.upright,
                                                            fp.local_norm_sigma_px, fp.local_norm_floor);

  const Geodesy* geodesy = nullptr;
  TileGeoTransform gt;
  try {
    geodesy = &GeodesyFor(c.crs);
    gt = FitTileGeoTransform(*geodesy, GeoExtentOf(c), c.origin.z());
  } catch (const InputError& e) {
    throw InputError(path, e.problem());
  }
  const Vec3 none = Vec3::Zero();
  const fb::Vec3d wgs84_min = RelVec(gt.wgs84_extent.min, none), wgs84_max = RelVec(gt.wgs84_extent.max, none);
  const fb::Vec3d world_min = RelVec(gt.world_extent.min, c.origin), world_max = RelVec(gt.world_extent.max, c.origin);
  const auto geo = fb::CreateGeoTransform(fbb, PolynomialOf(fbb, gt.world_from_wgs84, none, c.origin),
                                          PolynomialOf(fbb, gt.wgs84_from_world, c.origin, none), &wgs84_min,
                                          &wgs84_max, &world_min, &world_max, gt.max_residual_m, gt.default_height_m,
                                          fbb.CreateString(geodesy->transform().operation_name()));

  const fb::Vec3d origin(c.origin.x(), c.origin.y(), c.origin.z());
  const auto root = fb::CreateTile(fbb, fb::SchemaVersion::Current, fbb.CreateString(c.crs), &origin, panoramas,
                                   cutouts, keypoints, c.descriptor_type, c.descriptor_bytes, descriptors, points3d,
                                   quality, grid_fb, global, provenance, preprocessing, geo);
  fb::FinishTileBuffer(fbb, root);
  const uint8_t* payload = fbb.GetBufferPointer();
  const uint64_t payload_size = fbb.GetSize();
  if (payload_size >= kTileMaxPayloadBytes) throw InputError(path, "tile payload exceeds 2 GiB: split the tile");

  TileHeader h{};
  std::memcpy(h.magic, kTileMagic, sizeof kTileMagic);
  h.format_version = kTileFormatVersion;
  h.schema_version = kTileSchemaVersion;
  h.checksum_algorithm = static_cast<uint32_t>(TileChecksumAlgorithm::kXxh64);
  h.payload_offset = kTilePayloadOffset;
  h.payload_size = payload_size;
  h.payload_checksum = Xxh64(payload, payload_size, 0);
  h.header_checksum = TileHeaderChecksum(h);
  std::vector<uint8_t> head(kTilePayloadOffset, 0);
  std::memcpy(head.data(), &h, sizeof h);

  RemoveStaleTemps(path);
  const std::string tmp = path + ".tmp-" + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(path, "cannot create temporary file '" + tmp + "': " + std::strerror(errno));
  bool fd_open = true;
  auto discard = [&] {
    if (fd_open) ::close(fd);
    fd_open = false;
    ::unlink(tmp.c_str());
  };
  try {
    const uint64_t total = kTilePayloadOffset + payload_size;
    WriteAll(fd, head.data(), head.size(), path);
    const size_t chunk = std::max<size_t>(options.chunk_bytes, 4096);
    for (uint64_t done = 0; done < payload_size;) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(chunk, payload_size - done));
      WriteAll(fd, payload + done, n, path);
      done += n;
      if (options.on_progress) options.on_progress(kTilePayloadOffset + done, total);
    }
    if (::fsync(fd) != 0) throw InputError(path, std::string("fsync failed: ") + std::strerror(errno));
    fd_open = false;  // close releases fd even when it reports an error
    if (::close(fd) != 0) throw InputError(path, std::string("close failed: ") + std::strerror(errno));
  } catch (const InputError&) {
    discard();
    throw;
  } catch (const std::exception& e) {
    discard();
    throw InputError(path, std::string("tile write aborted: ") + e.what());
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw InputError(path, std::string("cannot rename the temporary file into place: ") + std::strerror(e));
  }
  // Make the rename itself durable.
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  const int dir_fd = ::open(parent.empty() ? "." : parent.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
}

}  // namespace mavloc
