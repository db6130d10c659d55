// mmap + verification + zero-copy accessors of the tile database.
#include "common/tile_reader.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <vector>

#include "common/error.h"

namespace mavloc {
namespace {

// Enough for the zurich world (tens of thousands of cutouts and panoramas);
// the default of 1e6 would refuse a large but valid tile.
constexpr flatbuffers::uoffset_t kMaxTables = 1u << 28;
constexpr size_t kChecksumChunkBytes = size_t{1} << 20;

template <typename T, typename V>
std::span<const T> SpanOf(const V* vec) {
  if (vec == nullptr || vec->size() == 0) return {};
  return {reinterpret_cast<const T*>(vec->Data()), vec->size()};
}

std::string_view ViewOf(const flatbuffers::String* s) {
  return s == nullptr ? std::string_view() : std::string_view(s->c_str(), s->size());
}

Pose PoseOf(const fb::Vec3d* position_rel, const fb::Quatd* q, const Vec3& origin) {
  Pose p;
  p.world_from_cam = RotationFromQuaternion(q->w(), q->x(), q->y(), q->z());
  p.position = origin + Vec3(position_rel->x(), position_rel->y(), position_rel->z());
  return p;
}

bool Finite3(const fb::Vec3d* v) { return std::isfinite(v->x()) && std::isfinite(v->y()) && std::isfinite(v->z()); }

// The first index of `values` whose element `bad` refuses, or -1.
template <typename T, typename Bad>
long long FirstBad(std::span<const T> values, Bad bad) {
  for (size_t i = 0; i < values.size(); ++i)
    if (bad(values[i])) return static_cast<long long>(i);
  return -1;
}

bool BadKeypoint(const TileKeypoint& k) {
  return !std::isfinite(k.x) || !std::isfinite(k.y) || !std::isfinite(k.size) || !std::isfinite(k.angle) ||
         !std::isfinite(k.response) || !(k.size >= 0);
}
bool BadPoint(const TilePoint3f& p) { return !std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z); }
bool BadFloat(float v) { return !std::isfinite(v); }

// The CRSs a tile's world frame may be in (docs/tile_format.md).
bool KnownCrs(std::string_view crs) { return crs == "EPSG:21781" || crs == "EPSG:2056"; }
bool UnitQuat(const fb::Quatd* q) {
  const double n2 = q->w() * q->w() + q->x() * q->x() + q->y() * q->y() + q->z() * q->z();
  return std::isfinite(n2) && std::abs(n2 - 1.0) < 1e-6;
}

// Checks a CSR offset array: size entries+1, starts at 0, never decreases,
// ends at items. Returns an empty string or the problem.
std::string CheckCsr(std::span<const uint32_t> begin, size_t entries, size_t items, const char* what) {
  if (begin.size() != entries + 1)
    return std::string(what) + " has " + std::to_string(begin.size()) + " offsets, expected " +
           std::to_string(entries + 1);
  if (begin[0] != 0) return std::string(what) + " does not start at 0";
  for (size_t i = 0; i < entries; ++i)
    if (begin[i + 1] < begin[i]) return std::string(what) + " decreases at entry " + std::to_string(i);
  if (begin[entries] != items)
    return std::string(what) + " ends at " + std::to_string(begin[entries]) + ", expected " + std::to_string(items);
  return {};
}

}  // namespace

std::unique_ptr<TileReader> TileReader::Open(const std::string& path, const TileOpenOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  std::unique_ptr<TileReader> reader(new TileReader());
  reader->path_ = path;

  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw InputError(path, std::string("cannot open tile: ") + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int e = errno;
    ::close(fd);
    throw InputError(path, std::string("cannot stat tile: ") + std::strerror(e));
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    throw InputError(path, "not a regular file");
  }
  reader->file_bytes_ = static_cast<uint64_t>(st.st_size);
  if (reader->file_bytes_ < sizeof(TileHeader)) {
    // Too short to map: tell a foreign file from a truncated tile by its first bytes.
    char start[sizeof kTileMagic] = {};
    const ssize_t got = ::pread(fd, start, sizeof start, 0);
    ::close(fd);
    if (reader->file_bytes_ == 0) throw InputError(path, "empty file, not a mavloc tile");
    if (got <= 0 || std::memcmp(start, kTileMagic, static_cast<size_t>(got)) != 0)
      throw InputError(path, "not a mavloc tile: the file does not start with the MAVDB magic");
    throw InputError(path, "file is " + std::to_string(reader->file_bytes_) +
                               " bytes, shorter than a mavloc tile header (64 bytes): truncated");
  }
  int flags = MAP_PRIVATE;
  if (options.populate) flags |= MAP_POPULATE;
  void* map = ::mmap(nullptr, reader->file_bytes_, PROT_READ, flags, fd, 0);
  const int map_errno = errno;
  if (map == MAP_FAILED) {
    ::close(fd);
    throw InputError(path, std::string("cannot mmap tile: ") + std::strerror(map_errno));
  }
  reader->map_ = static_cast<const uint8_t*>(map);
  reader->map_bytes_ = reader->file_bytes_;

  try {
    reader->Verify(options, fd);  // throws; the unique_ptr unmaps
  } catch (...) {
    ::close(fd);
    throw;
  }
  ::close(fd);  // the mapping keeps the file alive
  reader->open_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return reader;
}

TileReader::~TileReader() {
  if (map_ != nullptr) ::munmap(const_cast<uint8_t*>(map_), map_bytes_);
}

void TileReader::Verify(const TileOpenOptions& options, int fd) {
  TileHeader h;
  std::memcpy(&h, map_, sizeof h);
  if (std::memcmp(h.magic, kTileMagic, sizeof kTileMagic) != 0) {
    if (map_[0] == 0xFF && map_[1] == 0xD8) throw InputError(path_, "a JPEG image, not a mavloc tile (no MAVDB magic)");
    throw InputError(path_, "not a mavloc tile: the file does not start with the MAVDB magic");
  }
  // Versions before the header checksum: a future format may checksum its
  // header differently, and must still be told apart from a corrupt file.
  if (h.format_version != kTileFormatVersion)
    throw InputError(path_, "tile file format version " + std::to_string(h.format_version) +
                                ", but this program reads format version " + std::to_string(kTileFormatVersion));
  if (h.schema_version != kTileSchemaVersion)
    throw InputError(path_, "tile schema version " + std::to_string(h.schema_version) +
                                ", but this program reads schema version " + std::to_string(kTileSchemaVersion) +
                                ": rebuild the tile with a matching mavloc-build");
  if (TileHeaderChecksum(h) != h.header_checksum)
    throw InputError(path_, "header checksum mismatch: the tile header is corrupt");
  if (h.checksum_algorithm != static_cast<uint32_t>(TileChecksumAlgorithm::kXxh64))
    throw InputError(path_, "unknown checksum algorithm " + std::to_string(h.checksum_algorithm));
  if (h.flags != 0 || h.reserved != 0)
    throw InputError(path_, "unknown header flags " + std::to_string(h.flags));
  if (h.payload_offset != kTilePayloadOffset)
    throw InputError(path_, "payload offset " + std::to_string(h.payload_offset) + ", expected " +
                                std::to_string(kTilePayloadOffset));
  if (h.payload_size >= kTileMaxPayloadBytes)
    throw InputError(path_, "payload size " + std::to_string(h.payload_size) + " exceeds the 2 GiB FlatBuffers limit");
  const uint64_t expected_bytes = h.payload_offset + h.payload_size;
  if (file_bytes_ < expected_bytes)
    throw InputError(path_, "truncated: the header says " + std::to_string(expected_bytes) + " bytes, the file has " +
                                std::to_string(file_bytes_));
  if (file_bytes_ > expected_bytes)
    throw InputError(path_, std::to_string(file_bytes_ - expected_bytes) +
                                " unexpected bytes after the payload (the header says " +
                                std::to_string(expected_bytes) + " bytes)");
  for (size_t i = sizeof(TileHeader); i < kTilePayloadOffset; ++i)
    if (map_[i] != 0) throw InputError(path_, "non-zero byte at offset " + std::to_string(i) + " in the header padding: corrupt");

  const uint8_t* payload = map_ + h.payload_offset;
  const size_t payload_size = static_cast<size_t>(h.payload_size);
  if (options.verify_checksum) {
    // Streamed with pread rather than read through the mapping: page-faulting
    // a whole 1 GB mapping costs 3-4x the hashing itself, and the runtime
    // later touches only the pages of the cutouts it matches.
    std::vector<uint8_t> buffer(kChecksumChunkBytes);
    Xxh64Stream stream(0);
    for (uint64_t done = 0; done < h.payload_size;) {
      const size_t want = static_cast<size_t>(std::min<uint64_t>(buffer.size(), h.payload_size - done));
      const ssize_t got = ::pread(fd, buffer.data(), want, static_cast<off_t>(h.payload_offset + done));
      if (got < 0 && errno == EINTR) continue;
      if (got == 0) throw InputError(path_, "the file shrank while being verified");
      if (got < 0) throw InputError(path_, std::string("read error while verifying: ") + std::strerror(errno));
      stream.Update(buffer.data(), static_cast<size_t>(got));
      done += static_cast<uint64_t>(got);
    }
    if (stream.Digest() != h.payload_checksum)
      throw InputError(path_, "payload checksum mismatch: the tile is corrupt (bit errors or a partial copy)");
    checksum_verified_ = true;
  }

  flatbuffers::Verifier::Options vo;
  vo.max_depth = 64;
  vo.max_tables = kMaxTables;
  vo.check_alignment = true;
  flatbuffers::Verifier verifier(payload, payload_size, vo);
  if (!fb::VerifyTileBuffer(verifier))
    throw InputError(path_, "the payload is not a valid mavloc tile FlatBuffer (corrupt or foreign)");
  root_ = fb::GetTile(payload);
  if (static_cast<uint32_t>(root_->schema_version()) != h.schema_version)
    throw InputError(path_, "schema version " + std::to_string(static_cast<uint32_t>(root_->schema_version())) +
                                " in the payload differs from version " + std::to_string(h.schema_version) +
                                " in the header");
  VerifyContent();
}

namespace {

Vec3 Vec3Of(const fb::Vec3d* v) { return Vec3(v->x(), v->y(), v->z()); }

// Empty if the polynomial is complete, else what is missing.
std::string ReadPolynomial(const fb::GeoPolynomial* in, const Vec3& input_shift, const Vec3& output_shift,
                           GeoPolynomial* out) {
  if (in == nullptr || in->input_centre() == nullptr || in->input_scale() == nullptr ||
      in->output_offset() == nullptr || in->coefficients() == nullptr)
    return "incomplete polynomial";
  if (in->coefficients()->size() != kGeoPolynomialTerms)
    return std::to_string(in->coefficients()->size()) + " coefficients, expected " +
           std::to_string(kGeoPolynomialTerms);
  out->input_centre = Vec3Of(in->input_centre()) + input_shift;
  out->input_scale = Vec3Of(in->input_scale());
  out->output_offset = Vec3Of(in->output_offset()) + output_shift;
  for (flatbuffers::uoffset_t k = 0; k < kGeoPolynomialTerms; ++k)
    out->coefficients[k] = Vec3Of(in->coefficients()->Get(k));
  return {};
}

}  // namespace

void TileReader::ReadGeoTransform() {
  const fb::GeoTransform* g = root_->geo_transform();
  if (g == nullptr || g->wgs84_min() == nullptr || g->wgs84_max() == nullptr || g->world_min() == nullptr ||
      g->world_max() == nullptr)
    throw InputError(path_, "no WGS84 transform (GeoTransform): rebuild the tile with a matching mavloc-build");
  const Vec3 none = Vec3::Zero();
  std::string why = ReadPolynomial(g->world_from_wgs84(), none, origin_, &geo_transform_.world_from_wgs84);
  if (why.empty()) why = ReadPolynomial(g->wgs84_from_world(), origin_, none, &geo_transform_.wgs84_from_world);
  geo_transform_.wgs84_extent = GeoBox{Vec3Of(g->wgs84_min()), Vec3Of(g->wgs84_max())};
  geo_transform_.world_extent = GeoBox{Vec3Of(g->world_min()) + origin_, Vec3Of(g->world_max()) + origin_};
  geo_transform_.max_residual_m = g->max_residual_m();
  geo_transform_.default_height_m = g->default_height_m();
  if (why.empty()) why = CheckGeoTransform(geo_transform_);
  if (!why.empty()) throw InputError(path_, "WGS84 transform: " + why);
}

// Cross references the FlatBuffers Verifier cannot know about; after these
// checks no accessor can read outside the mapping, even with the checksum
// skipped.
void TileReader::VerifyContent() {
  auto fail = [this](const std::string& what) { throw InputError(path_, what); };
  if (root_->crs() == nullptr) fail("no crs");
  if (!KnownCrs(ViewOf(root_->crs())))
    fail("crs '" + std::string(ViewOf(root_->crs())) + "' is not EPSG:21781 (LV03) or EPSG:2056 (LV95)");
  if (root_->origin() == nullptr || !Finite3(root_->origin())) fail("no finite origin");
  origin_ = Vec3(root_->origin()->x(), root_->origin()->y(), root_->origin()->z());

  keypoints_ = SpanOf<TileKeypoint>(root_->keypoints());
  descriptors_ = SpanOf<uint8_t>(root_->descriptors());
  points3d_ = SpanOf<TilePoint3f>(root_->points3d());
  feature_quality_ = SpanOf<float>(root_->feature_quality());
  descriptor_type_ = root_->descriptor_type();
  descriptor_bytes_ = root_->descriptor_bytes();
  if (const fb::FeaturePreprocessing* fp = root_->feature_preprocessing()) {
    feature_preprocessing_.contrast_clip = fp->contrast_clip();
    feature_preprocessing_.contrast_tile_px = fp->contrast_tile_px();
    feature_preprocessing_.presmooth_sigma_px = fp->presmooth_sigma_px();
    feature_preprocessing_.upright = fp->upright();
    feature_preprocessing_.local_norm_sigma_px = fp->local_norm_sigma_px();
    feature_preprocessing_.local_norm_floor = fp->local_norm_floor();
    const std::string why = CheckFeaturePreprocessing(feature_preprocessing_);
    if (!why.empty()) fail("feature preprocessing: " + why);
  }
  ReadGeoTransform();
  const size_t features = keypoints_.size();
  if (features > 0 && descriptor_bytes_ == 0) fail("descriptor_bytes is 0 but there are features");
  if (descriptors_.size() != features * static_cast<uint64_t>(descriptor_bytes_))
    fail("descriptor block has " + std::to_string(descriptors_.size()) + " bytes, expected " +
         std::to_string(features) + " x " + std::to_string(descriptor_bytes_));
  if (!descriptors_.empty() && reinterpret_cast<uintptr_t>(descriptors_.data()) % kTileBlockAlignment != 0)
    fail("descriptor block is not 64-byte aligned");
  if (points3d_.size() != features)
    fail(std::to_string(points3d_.size()) + " 3D points for " + std::to_string(features) + " keypoints");
  if (!feature_quality_.empty() && feature_quality_.size() != features)
    fail(std::to_string(feature_quality_.size()) + " feature quality values for " + std::to_string(features) +
         " keypoints");
  if (descriptor_type_ < fb::DescriptorType::MIN || descriptor_type_ > fb::DescriptorType::MAX)
    fail("unknown descriptor type " + std::to_string(static_cast<int>(descriptor_type_)));
  // Every number handed on is finite: the checksum guards integrity, not
  // the values a writer (or a forger) put in.
  if (const long long i = FirstBad(keypoints_, BadKeypoint); i >= 0)
    fail("keypoint " + std::to_string(i) + " has a non-finite coordinate, size, angle or response");
  if (const long long i = FirstBad(points3d_, BadPoint); i >= 0)
    fail("3D point " + std::to_string(i) + " is not finite");
  if (const long long i = FirstBad(feature_quality_, BadFloat); i >= 0)
    fail("feature quality " + std::to_string(i) + " is not finite");

  const size_t panoramas = num_panoramas();
  for (size_t i = 0; i < panoramas; ++i) {
    const fb::Panorama* p = root_->panoramas()->Get(static_cast<flatbuffers::uoffset_t>(i));
    if (p->id() == nullptr || p->position() == nullptr || p->world_from_pano() == nullptr ||
        p->geotag_position() == nullptr || p->geotag_world_from_pano() == nullptr)
      fail("panorama " + std::to_string(i) + " lacks its id or a pose");
    if (!Finite3(p->position()) || !Finite3(p->geotag_position()) || !UnitQuat(p->world_from_pano()) ||
        !UnitQuat(p->geotag_world_from_pano()))
      fail("panorama " + std::to_string(i) + " has a non-finite position or a non-unit quaternion");
  }
  const size_t cutouts = num_cutouts();
  for (size_t i = 0; i < cutouts; ++i) {
    const fb::Cutout* c = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(i));
    if (c->id() == nullptr || c->position() == nullptr || c->world_from_cam() == nullptr)
      fail("cutout " + std::to_string(i) + " lacks its id or pose");
    if (!Finite3(c->position()) || !UnitQuat(c->world_from_cam()))
      fail("cutout " + std::to_string(i) + " has a non-finite position or a non-unit quaternion");
    if (c->kind() < fb::CutoutKind::MIN || c->kind() > fb::CutoutKind::MAX)
      fail("cutout " + std::to_string(i) + " has the unknown kind " + std::to_string(static_cast<int>(c->kind())));
    if (c->width() == 0 || c->height() == 0 || !(c->fx() > 0) || !(c->fy() > 0) || !std::isfinite(c->fx()) ||
        !std::isfinite(c->fy()) || !std::isfinite(c->cx()) || !std::isfinite(c->cy()) ||
        !std::isfinite(c->yaw_deg()) || !std::isfinite(c->pitch_deg()) || !std::isfinite(c->hfov_deg()))
      fail("cutout " + std::to_string(i) + " has an empty size or a non-finite or non-positive intrinsic or angle");
    if (c->panorama() >= panoramas)
      fail("cutout " + std::to_string(i) + " refers to panorama " + std::to_string(c->panorama()) + " of " +
           std::to_string(panoramas));
    if (uint64_t{c->feature_begin()} + c->feature_count() > features)
      fail("cutout " + std::to_string(i) + " features [" + std::to_string(c->feature_begin()) + ", +" +
           std::to_string(c->feature_count()) + ") exceed the " + std::to_string(features) + " features");
  }

  const fb::SpatialGrid* g = root_->grid();
  if (g != nullptr) {
    cell_begin_ = SpanOf<uint32_t>(g->cell_begin());
    cell_items_ = SpanOf<uint32_t>(g->cell_items());
    const uint64_t cells = uint64_t{g->cols()} * g->rows();
    if (!(g->cell_m() > 0) || !std::isfinite(g->cell_m()) || !std::isfinite(g->min_e()) || !std::isfinite(g->min_n()))
      fail("spatial grid has a bad cell size or corner");
    if (cells > 0 || !cell_begin_.empty()) {
      const std::string why = CheckCsr(cell_begin_, cells, cell_items_.size(), "spatial grid");
      if (!why.empty()) fail(why);
    }
    for (uint32_t item : cell_items_)
      if (item >= cutouts) fail("spatial grid refers to cutout " + std::to_string(item) + " of " + std::to_string(cutouts));
  } else if (cutouts > 0) {
    fail("no spatial grid although there are cutouts");
  }

  const fb::GlobalIndex* gi = root_->global_index();
  if (gi != nullptr) {
    level_sizes_ = SpanOf<uint32_t>(gi->level_sizes());
    centroids_ = SpanOf<uint8_t>(gi->centroids());
    word_begin_ = SpanOf<uint32_t>(gi->word_begin());
    postings_ = SpanOf<TilePosting>(gi->postings());
    word_idf_ = SpanOf<float>(gi->word_idf());
    cutout_norms_ = SpanOf<float>(gi->cutout_norms());
    uint64_t nodes = 0;
    for (size_t l = 0; l < level_sizes_.size(); ++l) {
      if (level_sizes_[l] == 0) fail("vocabulary level " + std::to_string(l) + " is empty");
      if (l > 0 && level_sizes_[l] % level_sizes_[l - 1] != 0)
        fail("vocabulary level " + std::to_string(l) + " size is not a multiple of the level above");
      nodes += level_sizes_[l];
    }
    if (centroids_.size() != nodes * gi->descriptor_bytes())
      fail("vocabulary has " + std::to_string(centroids_.size()) + " centroid bytes, expected " +
           std::to_string(nodes) + " x " + std::to_string(gi->descriptor_bytes()));
    if (!centroids_.empty() && reinterpret_cast<uintptr_t>(centroids_.data()) % kTileBlockAlignment != 0)
      fail("vocabulary centroids are not 64-byte aligned");
    const size_t words = num_words();
    if (words > 0 || !word_begin_.empty()) {
      const std::string why = CheckCsr(word_begin_, words, postings_.size(), "inverted file");
      if (!why.empty()) fail(why);
    } else if (!postings_.empty()) {
      fail("inverted file has postings but no words");
    }
    for (const TilePosting& p : postings_)
      if (p.cutout >= cutouts) fail("inverted file refers to cutout " + std::to_string(p.cutout));
    if (!word_idf_.empty() && word_idf_.size() != words) fail("word_idf size differs from the word count");
    if (!cutout_norms_.empty() && cutout_norms_.size() != cutouts) fail("cutout_norms size differs from the cutout count");
    if (FirstBad(word_idf_, BadFloat) >= 0 || FirstBad(cutout_norms_, BadFloat) >= 0 ||
        FirstBad(postings_, [](const TilePosting& p) { return !std::isfinite(p.weight); }) >= 0)
      fail("global index has a non-finite weight, idf or norm");
    if (gi->descriptor_type() < fb::DescriptorType::MIN || gi->descriptor_type() > fb::DescriptorType::MAX)
      fail("global index has the unknown descriptor type " + std::to_string(static_cast<int>(gi->descriptor_type())));
  }
  const fb::Provenance* pv = root_->provenance();
  if (pv != nullptr && pv->stage_timings() != nullptr)
    for (const fb::StageTiming* t : *pv->stage_timings())
      if (t->name() == nullptr) fail("a stage timing has no name");
}

std::string_view TileReader::crs() const { return ViewOf(root_->crs()); }

size_t TileReader::num_panoramas() const { return root_->panoramas() ? root_->panoramas()->size() : 0; }
size_t TileReader::num_cutouts() const { return root_->cutouts() ? root_->cutouts()->size() : 0; }

TilePanoramaView TileReader::panorama(size_t index) const {
  const fb::Panorama* p = root_->panoramas()->Get(static_cast<flatbuffers::uoffset_t>(index));
  TilePanoramaView v;
  v.id = ViewOf(p->id());
  v.world_from_pano = PoseOf(p->position(), p->world_from_pano(), origin_);
  v.geotag_world_from_pano = PoseOf(p->geotag_position(), p->geotag_world_from_pano(), origin_);
  v.refined = p->refined();
  v.score_before = p->score_before();
  v.score_after = p->score_after();
  return v;
}

TileCutoutView TileReader::cutout(size_t index) const {
  const fb::Cutout* c = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(index));
  TileCutoutView v;
  v.id = ViewOf(c->id());
  v.panorama = c->panorama();
  v.yaw_deg = c->yaw_deg();
  v.pitch_deg = c->pitch_deg();
  v.hfov_deg = c->hfov_deg();
  v.width = c->width();
  v.height = c->height();
  v.fx = c->fx();
  v.fy = c->fy();
  v.cx = c->cx();
  v.cy = c->cy();
  v.world_from_cam = PoseOf(c->position(), c->world_from_cam(), origin_);
  v.feature_begin = c->feature_begin();
  v.feature_count = c->feature_count();
  v.air_view = c->kind() == fb::CutoutKind::AirView;
  return v;
}

Vec3 TileReader::cutout_position_rel(size_t index) const {
  const fb::Vec3d* p = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(index))->position();
  return Vec3(p->x(), p->y(), p->z());
}

uint32_t TileReader::cutout_panorama(size_t index) const {
  return root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(index))->panorama();
}

Vec3 TileReader::panorama_position_rel(size_t index) const {
  const fb::Vec3d* p = root_->panoramas()->Get(static_cast<flatbuffers::uoffset_t>(index))->position();
  return Vec3(p->x(), p->y(), p->z());
}

std::span<const TileKeypoint> TileReader::cutout_keypoints(size_t cutout) const {
  const fb::Cutout* c = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(cutout));
  return keypoints_.subspan(c->feature_begin(), c->feature_count());
}
std::span<const uint8_t> TileReader::cutout_descriptors(size_t cutout) const {
  const fb::Cutout* c = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(cutout));
  return descriptors_.subspan(size_t{c->feature_begin()} * descriptor_bytes_,
                              size_t{c->feature_count()} * descriptor_bytes_);
}
std::span<const TilePoint3f> TileReader::cutout_points3d(size_t cutout) const {
  const fb::Cutout* c = root_->cutouts()->Get(static_cast<flatbuffers::uoffset_t>(cutout));
  return points3d_.subspan(c->feature_begin(), c->feature_count());
}

double TileReader::grid_cell_m() const { return root_->grid() ? root_->grid()->cell_m() : 0; }
uint32_t TileReader::grid_cols() const { return root_->grid() ? root_->grid()->cols() : 0; }
uint32_t TileReader::grid_rows() const { return root_->grid() ? root_->grid()->rows() : 0; }

size_t TileReader::CutoutsWithin(double e, double n, double radius_m, uint32_t* out, size_t capacity) const {
  const fb::SpatialGrid* g = root_->grid();
  if (g == nullptr || g->cols() == 0 || g->rows() == 0 || !(radius_m >= 0) || !std::isfinite(radius_m) ||
      !std::isfinite(e) || !std::isfinite(n))
    return 0;
  const double e_rel = e - origin_.x(), n_rel = n - origin_.y();
  const double cell = g->cell_m();
  // Cell range of the circle's bounding box, clamped to the grid.
  const double c0 = std::floor((e_rel - radius_m - g->min_e()) / cell);
  const double c1 = std::floor((e_rel + radius_m - g->min_e()) / cell);
  const double r0 = std::floor((n_rel - radius_m - g->min_n()) / cell);
  const double r1 = std::floor((n_rel + radius_m - g->min_n()) / cell);
  const double cols = g->cols(), rows = g->rows();
  if (c1 < 0 || r1 < 0 || c0 >= cols || r0 >= rows) return 0;
  const uint32_t col_begin = static_cast<uint32_t>(std::max(c0, 0.0));
  const uint32_t col_end = static_cast<uint32_t>(std::min(c1, cols - 1)) + 1;
  const uint32_t row_begin = static_cast<uint32_t>(std::max(r0, 0.0));
  const uint32_t row_end = static_cast<uint32_t>(std::min(r1, rows - 1)) + 1;
  const double r2 = radius_m * radius_m;
  size_t found = 0;
  for (uint32_t row = row_begin; row < row_end; ++row) {
    for (uint32_t col = col_begin; col < col_end; ++col) {
      const size_t c = size_t{row} * g->cols() + col;
      for (uint32_t k = cell_begin_[c]; k < cell_begin_[c + 1]; ++k) {
        const uint32_t idx = cell_items_[k];
        const Vec3 p = cutout_position_rel(idx);
        const double de = p.x() - e_rel, dn = p.y() - n_rel;
        if (de * de + dn * dn <= r2) {
          if (found < capacity) out[found] = idx;
          ++found;
        }
      }
    }
  }
  return found;
}

fb::DescriptorType TileReader::vocabulary_descriptor_type() const {
  return root_->global_index() ? root_->global_index()->descriptor_type() : fb::DescriptorType::None;
}
uint32_t TileReader::vocabulary_descriptor_bytes() const {
  return root_->global_index() ? root_->global_index()->descriptor_bytes() : 0;
}
size_t TileReader::vocabulary_level_begin(size_t level) const {
  size_t begin = 0;
  for (size_t l = 0; l < level && l < level_sizes_.size(); ++l) begin += level_sizes_[l];
  return begin;
}
std::span<const TilePosting> TileReader::word_postings(size_t word) const {
  return postings_.subspan(word_begin_[word], word_begin_[word + 1] - word_begin_[word]);
}
std::string_view TileReader::scoring() const {
  return root_->global_index() ? ViewOf(root_->global_index()->scoring()) : std::string_view();
}

TileProvenanceView TileReader::provenance() const {
  TileProvenanceView v;
  const fb::Provenance* p = root_->provenance();
  if (p == nullptr) return v;
  v.builder_version = ViewOf(p->builder_version());
  v.git_describe = ViewOf(p->git_describe());
  v.dataset_name = ViewOf(p->dataset_name());
  v.dataset_path = ViewOf(p->dataset_path());
  v.options_text = ViewOf(p->options_text());
  v.created_utc = ViewOf(p->created_utc());
  v.num_stage_timings = p->stage_timings() ? p->stage_timings()->size() : 0;
  return v;
}

TileStageTiming TileReader::stage_timing(size_t index) const {
  const fb::StageTiming* t = root_->provenance()->stage_timings()->Get(static_cast<flatbuffers::uoffset_t>(index));
  return {ViewOf(t->name()), t->seconds()};
}

}  // namespace mavloc
