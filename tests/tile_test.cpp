// The tile database: randomized write/read round trips of every field,
// 64-byte alignment in the mapping, the spatial query against brute force,
// refusal of truncated, bit-flipped, foreign and other-version files,
// atomicity of failed and killed writes, and mavloc-inspect as a program.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "builder/tile_writer.h"
#include "common/csv.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/tile_reader.h"
#include "tests/test_util.h"

namespace mavloc {
namespace {

namespace fs = std::filesystem;
using mavloc::testing::ScratchDir;

// Deterministic helpers over the raw mt19937_64 stream (the std
// distributions differ between standard libraries).
struct Rng {
  explicit Rng(uint64_t seed) : engine(seed) {}
  double Uniform(double lo, double hi) { return lo + (hi - lo) * static_cast<double>(engine() >> 11) * 0x1.0p-53; }
  uint32_t Index(uint32_t n) { return static_cast<uint32_t>(((engine() >> 32) * n) >> 32); }
  std::mt19937_64 engine;
};

Mat3 RandomRotation(Rng& rng) {
  Quat q(rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(-1, 1));
  if (q.norm() < 1e-3) q = Quat::Identity();
  return q.normalized().toRotationMatrix();
}

struct ContentSize {
  int panoramas = 12;
  int cutouts_per_pano = 3;
  int max_features = 40;
  uint32_t descriptor_bytes = 32;
  bool global_index = true;
};

// A randomized tile around a Swiss LV03 origin, every field filled.
TileContent RandomContent(uint64_t seed, const ContentSize& size = {}) {
  Rng rng(seed);
  TileContent c;
  c.crs = "EPSG:21781";
  c.origin = Vec3(683000 + rng.Uniform(0, 1000), 247000 + rng.Uniform(0, 1000), 400 + rng.Uniform(0, 50));
  c.descriptor_type = fb::DescriptorType::OrbBinary;
  c.descriptor_bytes = size.descriptor_bytes;
  c.grid_cell_m = rng.Uniform(10, 40);
  if (rng.Index(2) != 0) {  // else absent: the defaults (plain features)
    c.feature_preprocessing.contrast_clip = static_cast<float>(rng.Uniform(0, 8));
    c.feature_preprocessing.contrast_tile_px = static_cast<uint32_t>(8 + rng.Index(500));
    c.feature_preprocessing.presmooth_sigma_px = static_cast<float>(rng.Uniform(0, 3));
    c.feature_preprocessing.upright = rng.Index(2) != 0;
    c.feature_preprocessing.local_norm_sigma_px = static_cast<float>(rng.Uniform(0, 30));
    c.feature_preprocessing.local_norm_floor = static_cast<float>(rng.Uniform(0.5, 20));
  }
  for (int p = 0; p < size.panoramas; ++p) {
    TileContentPanorama pano;
    pano.id = "pano_" + std::to_string(p);
    pano.world_from_pano.position = c.origin + Vec3(rng.Uniform(-300, 300), rng.Uniform(-300, 300), rng.Uniform(0, 5));
    pano.world_from_pano.world_from_cam = RandomRotation(rng);
    pano.geotag_world_from_pano.position = pano.world_from_pano.position + Vec3(rng.Uniform(-4, 4), rng.Uniform(-4, 4), 0);
    pano.geotag_world_from_pano.world_from_cam = RandomRotation(rng);
    pano.refined = rng.Index(4) != 0;
    pano.score_before = rng.Uniform(0, 10);
    pano.score_after = rng.Uniform(0, 10);
    c.panoramas.push_back(pano);
    for (int k = 0; k < size.cutouts_per_pano; ++k) {
      TileContentCutout cut;
      cut.id = pano.id + "_y" + std::to_string(90 * k) + "_p20";
      cut.panorama = static_cast<uint32_t>(p);
      cut.yaw_deg = 90.0 * k;
      cut.pitch_deg = 20;
      cut.hfov_deg = rng.Uniform(60, 120);
      cut.width = 640;
      cut.height = 360;
      cut.fx = rng.Uniform(200, 600);
      cut.fy = cut.fx;
      cut.cx = 319.5;
      cut.cy = 179.5;
      cut.world_from_cam.position = pano.world_from_pano.position;
      cut.world_from_cam.world_from_cam = RandomRotation(rng);
      cut.feature_begin = static_cast<uint32_t>(c.keypoints.size());
      cut.feature_count = size.max_features > 0 ? rng.Index(static_cast<uint32_t>(size.max_features) + 1) : 0;
      for (uint32_t f = 0; f < cut.feature_count; ++f) {
        TileKeypoint kp;
        kp.x = static_cast<float>(rng.Uniform(0, 640));
        kp.y = static_cast<float>(rng.Uniform(0, 360));
        kp.size = static_cast<float>(rng.Uniform(2, 40));
        kp.angle = static_cast<float>(rng.Uniform(0, 360));
        kp.response = static_cast<float>(rng.Uniform(0, 1));
        kp.octave = static_cast<int16_t>(rng.Index(8));
        kp.view_id = static_cast<uint16_t>(rng.Index(20));
        c.keypoints.push_back(kp);
        c.points3d.push_back({static_cast<float>(rng.Uniform(-300, 300)), static_cast<float>(rng.Uniform(-300, 300)),
                              static_cast<float>(rng.Uniform(0, 30))});
        c.feature_quality.push_back(static_cast<float>(rng.Uniform(0, 1)));
        for (uint32_t b = 0; b < c.descriptor_bytes; ++b) c.descriptors.push_back(static_cast<uint8_t>(rng.Index(256)));
      }
      c.cutouts.push_back(cut);
    }
  }
  if (size.global_index) {
    auto& g = c.global_index;
    g.descriptor_type = c.descriptor_type;
    g.descriptor_bytes = c.descriptor_bytes;
    g.level_sizes = {4, 16};
    for (uint32_t i = 0; i < 20 * g.descriptor_bytes; ++i) g.centroids.push_back(static_cast<uint8_t>(rng.Index(256)));
    g.word_begin.push_back(0);
    for (int w = 0; w < 16; ++w) {
      const uint32_t n = rng.Index(6);
      for (uint32_t k = 0; k < n; ++k)
        g.postings.push_back({rng.Index(static_cast<uint32_t>(c.cutouts.size())), static_cast<float>(rng.Uniform(0, 1))});
      g.word_begin.push_back(static_cast<uint32_t>(g.postings.size()));
      g.word_idf.push_back(static_cast<float>(rng.Uniform(0, 5)));
    }
    for (size_t i = 0; i < c.cutouts.size(); ++i) g.cutout_norms.push_back(static_cast<float>(rng.Uniform(0.5, 2)));
    g.scoring = "tf-idf L1";
  }
  c.provenance.builder_version = "mavloc-build 0.1.0";
  c.provenance.git_describe = "v0.1-3-gabcdef";
  c.provenance.dataset_name = "random_" + std::to_string(seed);
  c.provenance.dataset_path = "datasets/random";
  c.provenance.options_text = "cutouts=yaw0,90,180 pitch=20 hfov=90";
  c.provenance.stage_timings_s = {{"stitch", 1.5}, {"refine", 0.25}, {"features", 12.0}};
  return c;
}

std::string ReadBytes(const std::string& path) { return mavloc::testing::ReadText(path); }
void WriteBytes(const std::string& path, const std::string& bytes) { mavloc::testing::WriteText(path, bytes); }

// Opens and expects refusal; returns the message.
std::string ExpectRefused(const std::string& path, const TileOpenOptions& options = {}) {
  try {
    TileReader::Open(path, options);
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), path);
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    return e.problem();
  }
  ADD_FAILURE() << "tile " << path << " was accepted";
  return {};
}

void ExpectPoseNear(const Pose& a, const Pose& b, double tol_m) {
  EXPECT_LT((a.position - b.position).norm(), tol_m);
  EXPECT_LT(RotationAngleDeg(a.world_from_cam, b.world_from_cam), 1e-6);
}

void ExpectSameTile(const TileContent& c, const TileReader& t) {
  EXPECT_EQ(t.schema_version(), kTileSchemaVersion);
  EXPECT_EQ(t.crs(), c.crs);
  EXPECT_EQ(t.origin(), c.origin);
  EXPECT_EQ(t.feature_preprocessing().contrast_clip, c.feature_preprocessing.contrast_clip);
  EXPECT_EQ(t.feature_preprocessing().contrast_tile_px, c.feature_preprocessing.contrast_tile_px);
  EXPECT_EQ(t.feature_preprocessing().presmooth_sigma_px, c.feature_preprocessing.presmooth_sigma_px);
  EXPECT_EQ(t.feature_preprocessing().upright, c.feature_preprocessing.upright);
  EXPECT_EQ(t.feature_preprocessing().local_norm_sigma_px, c.feature_preprocessing.local_norm_sigma_px);
  EXPECT_EQ(t.feature_preprocessing().local_norm_floor, c.feature_preprocessing.local_norm_floor);
  ASSERT_EQ(t.num_panoramas(), c.panoramas.size());
  for (size_t i = 0; i < c.panoramas.size(); ++i) {
    const TilePanoramaView p = t.panorama(i);
    EXPECT_EQ(p.id, c.panoramas[i].id);
    // Relative doubles: absolute positions come back to well below a micrometre.
    ExpectPoseNear(p.world_from_pano, c.panoramas[i].world_from_pano, 1e-6);
    ExpectPoseNear(p.geotag_world_from_pano, c.panoramas[i].geotag_world_from_pano, 1e-6);
    EXPECT_EQ(p.refined, c.panoramas[i].refined);
    EXPECT_EQ(p.score_before, c.panoramas[i].score_before);
    EXPECT_EQ(p.score_after, c.panoramas[i].score_after);
  }
  ASSERT_EQ(t.num_cutouts(), c.cutouts.size());
  for (size_t i = 0; i < c.cutouts.size(); ++i) {
    const TileCutoutView v = t.cutout(i);
    const TileContentCutout& k = c.cutouts[i];
    EXPECT_EQ(v.id, k.id);
    EXPECT_EQ(v.panorama, k.panorama);
    EXPECT_EQ(v.yaw_deg, k.yaw_deg);
    EXPECT_EQ(v.pitch_deg, k.pitch_deg);
    EXPECT_EQ(v.hfov_deg, k.hfov_deg);
    EXPECT_EQ(v.width, k.width);
    EXPECT_EQ(v.height, k.height);
    EXPECT_EQ(v.fx, k.fx);
    EXPECT_EQ(v.fy, k.fy);
    EXPECT_EQ(v.cx, k.cx);
    EXPECT_EQ(v.cy, k.cy);
    ExpectPoseNear(v.world_from_cam, k.world_from_cam, 1e-6);
    EXPECT_EQ(v.feature_begin, k.feature_begin);
    EXPECT_EQ(v.feature_count, k.feature_count);
    EXPECT_EQ(t.cutout_keypoints(i).size(), k.feature_count);
    EXPECT_EQ(t.cutout_points3d(i).size(), k.feature_count);
    EXPECT_EQ(t.cutout_descriptors(i).size(), size_t{k.feature_count} * c.descriptor_bytes);
    if (k.feature_count > 0) {
      EXPECT_EQ(t.cutout_descriptors(i).data(), t.descriptor(k.feature_begin));
    }
  }
  ASSERT_EQ(t.num_features(), c.keypoints.size());
  EXPECT_EQ(t.descriptor_type(), c.descriptor_type);
  EXPECT_EQ(t.descriptor_bytes(), c.descriptor_bytes);
  for (size_t f = 0; f < c.keypoints.size(); ++f) {
    const TileKeypoint &a = t.keypoints()[f], &b = c.keypoints[f];
    ASSERT_TRUE(a.x == b.x && a.y == b.y && a.size == b.size && a.angle == b.angle && a.response == b.response &&
                a.octave == b.octave && a.view_id == b.view_id)
        << "keypoint " << f;
    const TilePoint3f &p = t.points3d()[f], &q = c.points3d[f];
    ASSERT_TRUE(p.x == q.x && p.y == q.y && p.z == q.z) << "point " << f;
  }
  ASSERT_EQ(t.descriptors().size(), c.descriptors.size());
  EXPECT_TRUE(std::equal(c.descriptors.begin(), c.descriptors.end(), t.descriptors().begin()));
  EXPECT_TRUE(std::equal(c.feature_quality.begin(), c.feature_quality.end(), t.feature_quality().begin(),
                         t.feature_quality().end()));

  const auto& g = c.global_index;
  EXPECT_EQ(t.vocabulary_descriptor_type(), g.descriptor_type);
  EXPECT_EQ(t.vocabulary_descriptor_bytes(), g.descriptor_bytes);
  EXPECT_TRUE(std::equal(g.level_sizes.begin(), g.level_sizes.end(), t.vocabulary_level_sizes().begin(),
                         t.vocabulary_level_sizes().end()));
  EXPECT_TRUE(std::equal(g.centroids.begin(), g.centroids.end(), t.vocabulary_centroids().begin(),
                         t.vocabulary_centroids().end()));
  EXPECT_TRUE(std::equal(g.word_begin.begin(), g.word_begin.end(), t.word_begin().begin(), t.word_begin().end()));
  ASSERT_EQ(t.postings().size(), g.postings.size());
  for (size_t i = 0; i < g.postings.size(); ++i) {
    EXPECT_EQ(t.postings()[i].cutout, g.postings[i].cutout);
    EXPECT_EQ(t.postings()[i].weight, g.postings[i].weight);
  }
  EXPECT_TRUE(std::equal(g.word_idf.begin(), g.word_idf.end(), t.word_idf().begin(), t.word_idf().end()));
  EXPECT_TRUE(std::equal(g.cutout_norms.begin(), g.cutout_norms.end(), t.cutout_norms().begin(), t.cutout_norms().end()));
  EXPECT_EQ(t.scoring(), g.scoring);
  EXPECT_EQ(t.num_words(), g.level_sizes.empty() ? 0 : g.level_sizes.back());
  if (!g.level_sizes.empty()) {
    EXPECT_EQ(t.vocabulary_level_begin(1), g.level_sizes[0]);
  }

  const TileProvenanceView pv = t.provenance();
  EXPECT_EQ(pv.builder_version, c.provenance.builder_version);
  EXPECT_EQ(pv.git_describe, c.provenance.git_describe);
  EXPECT_EQ(pv.dataset_name, c.provenance.dataset_name);
  EXPECT_EQ(pv.dataset_path, c.provenance.dataset_path);
  EXPECT_EQ(pv.options_text, c.provenance.options_text);
  EXPECT_EQ(pv.created_utc, c.provenance.created_utc);
  ASSERT_EQ(pv.num_stage_timings, c.provenance.stage_timings_s.size());
  for (size_t i = 0; i < pv.num_stage_timings; ++i) {
    EXPECT_EQ(t.stage_timing(i).name, c.provenance.stage_timings_s[i].first);
    EXPECT_EQ(t.stage_timing(i).seconds, c.provenance.stage_timings_s[i].second);
  }
}

// Temp files left next to a tile path.
std::vector<std::string> TempFilesOf(const std::string& path) {
  std::vector<std::string> out;
  const fs::path p(path);
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    if (e.path().filename().string().rfind(p.filename().string() + ".tmp", 0) == 0) out.push_back(e.path().string());
  return out;
}

TEST(TileChecksum, Xxh64MatchesTheReferenceVectors) {
  EXPECT_EQ(Xxh64("", 0), 0xEF46DB3751D8E999ULL);
  EXPECT_EQ(Xxh64("a", 1), 0xD24EC4F1A98C6E5BULL);
  EXPECT_EQ(Xxh64("abc", 3), 0x44BC2CF5AD770999ULL);
  const char* text = "Nobody inspects the spammish repetition";  // > 32 bytes: the 4-lane path
  EXPECT_EQ(Xxh64(text, std::strlen(text)), 0xFBCEA83C8A378BF1ULL);
}

TEST(TileChecksum, StreamingEqualsOneShotForAnySplit) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  Rng rng(seed);
  std::string data;
  for (int i = 0; i < 5000; ++i) data.push_back(static_cast<char>(rng.Index(256)));
  for (int trial = 0; trial < 200; ++trial) {
    const size_t size = rng.Index(static_cast<uint32_t>(data.size()) + 1);
    const uint64_t hash_seed = trial % 2 == 0 ? 0 : rng.engine();
    Xxh64Stream stream(hash_seed);
    for (size_t at = 0; at < size;) {
      const size_t piece = std::min<size_t>(size - at, rng.Index(trial % 3 == 0 ? 8 : 100));
      stream.Update(data.data() + at, piece);
      at += piece;
    }
    ASSERT_EQ(stream.Digest(), Xxh64(data.data(), size, hash_seed)) << "size " << size << " trial " << trial;
  }
}

TEST(Tile, RoundTripOfEveryField) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  for (int round = 0; round < 4; ++round) {
    ContentSize size;
    size.descriptor_bytes = round % 2 == 0 ? 32 : 61;  // ORB and AKAZE strides
    const TileContent c = RandomContent(seed + round, size);
    const std::string path = dir.File("t" + std::to_string(round) + ".mavdb");
    WriteTile(path, c);
    const auto t = TileReader::Open(path);
    EXPECT_TRUE(t->checksum_verified());
    ExpectSameTile(c, *t);
    EXPECT_TRUE(TempFilesOf(path).empty());
  }
}

TEST(Tile, EmptyTileAndEmptyGlobalIndexRoundTrip) {
  ScratchDir dir("tile");
  TileContent empty;
  empty.origin = Vec3(2683000, 1247000, 400);
  empty.crs = "EPSG:2056";
  WriteTile(dir.File("empty.mavdb"), empty);
  const auto t = TileReader::Open(dir.File("empty.mavdb"));
  ExpectSameTile(empty, *t);
  uint32_t out[4];
  EXPECT_EQ(t->CutoutsWithin(2683000, 1247000, 1000, out, 4), 0u);

  ContentSize size;
  size.global_index = false;
  const TileContent c = RandomContent(7, size);
  WriteTile(dir.File("noindex.mavdb"), c);
  const auto u = TileReader::Open(dir.File("noindex.mavdb"));
  ExpectSameTile(c, *u);
  EXPECT_EQ(u->num_words(), 0u);
  EXPECT_TRUE(u->postings().empty());
}

TEST(Tile, DescriptorAndCentroidBlocksAre64ByteAlignedInTheMapping) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  for (uint32_t stride : {32u, 61u, 64u, 128u, 7u}) {
    ContentSize size;
    size.descriptor_bytes = stride;
    const TileContent c = RandomContent(seed + stride, size);
    WriteTile(dir.File("a.mavdb"), c);
    const auto t = TileReader::Open(dir.File("a.mavdb"));
    ASSERT_FALSE(t->descriptors().empty());
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t->descriptors().data()) % 64, 0u) << "stride " << stride;
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t->vocabulary_centroids().data()) % 64, 0u) << "stride " << stride;
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t->keypoints().data()) % alignof(TileKeypoint), 0u);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t->points3d().data()) % alignof(TilePoint3f), 0u);
    EXPECT_EQ(t->header().payload_offset % 4096, 0u);
  }
}

TEST(Tile, SpatialQueryMatchesBruteForce) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  ContentSize size;
  size.panoramas = 200;
  size.cutouts_per_pano = 2;
  size.max_features = 2;
  const TileContent c = RandomContent(seed, size);
  WriteTile(dir.File("g.mavdb"), c);
  const auto t = TileReader::Open(dir.File("g.mavdb"));
  ASSERT_GT(t->grid_cols() * t->grid_rows(), 1u);
  Rng rng(seed ^ 0x5eed);
  std::vector<uint32_t> out(c.cutouts.size());
  for (int q = 0; q < 300; ++q) {
    const double e = c.origin.x() + rng.Uniform(-400, 400), n = c.origin.y() + rng.Uniform(-400, 400);
    const double r = q % 10 == 0 ? 0.0 : rng.Uniform(0, 150);
    std::vector<uint32_t> expected;
    for (size_t i = 0; i < c.cutouts.size(); ++i) {
      const Vec3& p = c.cutouts[i].world_from_cam.position;
      if (std::hypot(p.x() - e, p.y() - n) <= r) expected.push_back(static_cast<uint32_t>(i));
    }
    const size_t found = t->CutoutsWithin(e, n, r, out.data(), out.size());
    ASSERT_EQ(found, expected.size()) << "query " << q;
    std::vector<uint32_t> got(out.begin(), out.begin() + found);
    std::sort(got.begin(), got.end());
    EXPECT_EQ(got, expected) << "query " << q;
    if (found > 2) {  // a small buffer: the total is still reported, no overrun
      uint32_t small[3] = {0, 0, 0};
      EXPECT_EQ(t->CutoutsWithin(e, n, r, small, 2), found);
      EXPECT_EQ(small[2], 0u);
    }
  }
  // A radius that covers everything finds every cutout once.
  EXPECT_EQ(t->CutoutsWithin(c.origin.x(), c.origin.y(), 1e5, out.data(), out.size()), c.cutouts.size());
  // Exactly at a cutout (radius 0) finds at least that one.
  const Vec3 p0 = c.cutouts[5].world_from_cam.position;
  EXPECT_GE(t->CutoutsWithin(p0.x(), p0.y(), 1e-9, out.data(), out.size()), 1u);
  // Bad queries find nothing instead of misbehaving.
  EXPECT_EQ(t->CutoutsWithin(NAN, p0.y(), 10, out.data(), out.size()), 0u);
  EXPECT_EQ(t->CutoutsWithin(p0.x(), p0.y(), -1, out.data(), out.size()), 0u);
}

TEST(TileRefusal, TruncatedFiles) {
  ScratchDir dir("tile");
  WriteTile(dir.File("good.mavdb"), RandomContent(11));
  const std::string bytes = ReadBytes(dir.File("good.mavdb"));
  const std::string bad = dir.File("bad.mavdb");
  for (size_t cut : {size_t{0}, size_t{1}, size_t{63}, size_t{64}, size_t{100}, size_t{4095}, size_t{4096},
                     size_t{4100}, bytes.size() / 2, bytes.size() - 64, bytes.size() - 1}) {
    WriteBytes(bad, bytes.substr(0, cut));
    const std::string why = ExpectRefused(bad);
    const char* expected = cut == 0 ? "empty" : cut < 64 ? "shorter" : "truncated";
    EXPECT_NE(why.find(expected), std::string::npos) << "cut at " << cut << ": " << why;
  }
  // Appended bytes are refused too (a concatenation or a botched copy).
  WriteBytes(bad, bytes + "x");
  EXPECT_NE(ExpectRefused(bad).find("after the payload"), std::string::npos);
}

TEST(TileRefusal, SingleBitFlipsAnywhere) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  WriteTile(dir.File("good.mavdb"), RandomContent(seed));
  const std::string bytes = ReadBytes(dir.File("good.mavdb"));
  const std::string bad = dir.File("flip.mavdb");
  Rng rng(seed);
  for (int i = 0; i < 300; ++i) {
    // A third of the flips in the header page, the rest anywhere.
    const size_t at = i % 3 == 0 ? rng.Index(4096) : rng.Index(static_cast<uint32_t>(bytes.size()));
    std::string b = bytes;
    b[at] = static_cast<char>(b[at] ^ (1 << rng.Index(8)));
    WriteBytes(bad, b);
    const std::string why = ExpectRefused(bad);
    EXPECT_FALSE(why.empty()) << "flip at " << at;
    if (at >= kTilePayloadOffset) {
      EXPECT_NE(why.find("checksum"), std::string::npos) << at << ": " << why;
    }
  }
}

TEST(TileRefusal, ForeignFiles) {
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  const std::string f = dir.File("foreign.mavdb");
  // A JPEG header followed by noise.
  std::string jpeg = "\xFF\xD8\xFF\xE0";
  jpeg += std::string("\x00\x10JFIF\x00\x01\x01\x00", 11);
  Rng rng(seed);
  while (jpeg.size() < 20000) jpeg.push_back(static_cast<char>(rng.Index(256)));
  WriteBytes(f, jpeg);
  EXPECT_NE(ExpectRefused(f).find("JPEG"), std::string::npos);
  // Random bytes, text, an empty file, a directory, a missing file.
  std::string noise;
  for (int i = 0; i < 10000; ++i) noise.push_back(static_cast<char>(rng.Index(256)));
  WriteBytes(f, noise);
  EXPECT_NE(ExpectRefused(f).find("magic"), std::string::npos);
  WriteBytes(f, "pano_id,E,N,U,qw,qx,qy,qz\np1,683000,247000,400,1,0,0,0\n");
  EXPECT_NE(ExpectRefused(f).find("magic"), std::string::npos);
  WriteBytes(f, "");
  EXPECT_NE(ExpectRefused(f).find("empty"), std::string::npos);
  EXPECT_NE(ExpectRefused(dir.path().string()).find("regular"), std::string::npos);
  EXPECT_NE(ExpectRefused(dir.File("missing.mavdb")).find("cannot open"), std::string::npos);
  // Our magic, but a payload that is not a tile FlatBuffer (checksum valid:
  // a foreign writer): the FlatBuffers verifier refuses it.
  WriteTile(dir.File("good.mavdb"), RandomContent(seed));
  std::string bytes = ReadBytes(dir.File("good.mavdb"));
  for (size_t i = kTilePayloadOffset; i < bytes.size(); ++i) bytes[i] = static_cast<char>(rng.Index(256));
  TileHeader h;
  std::memcpy(&h, bytes.data(), sizeof h);
  h.payload_checksum = Xxh64(bytes.data() + kTilePayloadOffset, bytes.size() - kTilePayloadOffset);
  h.header_checksum = TileHeaderChecksum(h);
  std::memcpy(bytes.data(), &h, sizeof h);
  WriteBytes(f, bytes);
  EXPECT_NE(ExpectRefused(f).find("not a valid mavloc tile FlatBuffer"), std::string::npos);
}

TEST(TileRefusal, OtherSchemaOrFormatVersionNamesBothVersions) {
  ScratchDir dir("tile");
  WriteTile(dir.File("good.mavdb"), RandomContent(3));
  const std::string bytes = ReadBytes(dir.File("good.mavdb"));
  const std::string f = dir.File("v.mavdb");
  // The previous version (tiles of another descriptor pattern) among them.
  for (uint32_t version : {kTileSchemaVersion - 1, kTileSchemaVersion + 1, uint32_t{0}, uint32_t{1000}}) {
    std::string b = bytes;
    TileHeader h;
    std::memcpy(&h, b.data(), sizeof h);
    h.schema_version = version;
    h.header_checksum = TileHeaderChecksum(h);  // a genuine header of that version
    std::memcpy(b.data(), &h, sizeof h);
    WriteBytes(f, b);
    const std::string why = ExpectRefused(f);
    EXPECT_NE(why.find("schema version " + std::to_string(version)), std::string::npos) << why;
    EXPECT_NE(why.find("reads schema version " + std::to_string(kTileSchemaVersion)), std::string::npos) << why;
  }
  std::string b = bytes;
  TileHeader h;
  std::memcpy(&h, b.data(), sizeof h);
  h.format_version = 2;
  h.header_checksum = TileHeaderChecksum(h);
  std::memcpy(b.data(), &h, sizeof h);
  WriteBytes(f, b);
  const std::string why = ExpectRefused(f);
  EXPECT_NE(why.find("format version 2"), std::string::npos) << why;
  EXPECT_NE(why.find("reads format version 1"), std::string::npos) << why;
}

TEST(TileRefusal, SkippingTheChecksumStillVerifiesStructure) {
  ScratchDir dir("tile");
  const TileContent c = RandomContent(5);
  WriteTile(dir.File("good.mavdb"), c);
  TileOpenOptions fast;
  fast.verify_checksum = false;
  const auto t = TileReader::Open(dir.File("good.mavdb"), fast);
  EXPECT_FALSE(t->checksum_verified());
  ExpectSameTile(c, *t);
  // Truncation and a foreign payload are still refused without the checksum.
  const std::string bytes = ReadBytes(dir.File("good.mavdb"));
  WriteBytes(dir.File("cut.mavdb"), bytes.substr(0, bytes.size() - 100));
  EXPECT_NE(ExpectRefused(dir.File("cut.mavdb"), fast).find("truncated"), std::string::npos);
  std::string b = bytes;
  std::fill(b.begin() + kTilePayloadOffset, b.end(), '\x5a');
  WriteBytes(dir.File("junk.mavdb"), b);
  EXPECT_NE(ExpectRefused(dir.File("junk.mavdb"), fast).find("FlatBuffer"), std::string::npos);
}

TEST(TileWriter, BadContentIsRefusedAndWritesNothing) {
  ScratchDir dir("tile");
  const std::string path = dir.File("x.mavdb");
  TileContent c = RandomContent(9);
  c.cutouts[3].feature_count = 1000000;
  EXPECT_THROW(WriteTile(path, c), InputError);
  c = RandomContent(9);
  c.cutouts[0].panorama = 999;
  EXPECT_THROW(WriteTile(path, c), InputError);
  c = RandomContent(9);
  c.descriptors.pop_back();
  EXPECT_THROW(WriteTile(path, c), InputError);
  c = RandomContent(9);
  c.global_index.word_begin.back() += 1;
  EXPECT_THROW(WriteTile(path, c), InputError);
  c = RandomContent(9);
  c.panoramas[0].world_from_pano.position.x() = NAN;
  EXPECT_THROW(WriteTile(path, c), InputError);
  c = RandomContent(9);
  c.feature_preprocessing.local_norm_floor = 0;  // would divide flat regions by zero
  try {
    WriteTile(path, c);
    ADD_FAILURE() << "a zero local_norm_floor was written";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("local_norm_floor"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(TileWriter, FailureMidwayLeavesNoFileAndKeepsTheOldTile) {
  ScratchDir dir("tile");
  const std::string path = dir.File("x.mavdb");
  ContentSize big;
  big.max_features = 400;
  const TileContent c_new = RandomContent(21, big);
  TileWriteOptions failing;
  failing.chunk_bytes = 16 * 1024;
  failing.on_progress = [](uint64_t written, uint64_t total) {
    if (written * 2 > total) throw std::runtime_error("simulated disk full");
  };
  // No tile before: none after, and no temp file.
  try {
    WriteTile(path, c_new, failing);
    ADD_FAILURE() << "the failing write succeeded";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("simulated disk full"), std::string::npos);
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_TRUE(TempFilesOf(path).empty());
  // A good tile before: still the same good tile after.
  const TileContent c_old = RandomContent(20);
  WriteTile(path, c_old);
  EXPECT_THROW(WriteTile(path, c_new, failing), InputError);
  EXPECT_TRUE(TempFilesOf(path).empty());
  ExpectSameTile(c_old, *TileReader::Open(path));
  // A directory that does not exist: a clear error, nothing written.
  const std::string nowhere = dir.File("no_such_dir/x.mavdb");
  try {
    WriteTile(nowhere, c_old);
    ADD_FAILURE() << "wrote into a missing directory";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot create temporary file"), std::string::npos) << e.what();
  }
  // The destination is a directory: rename fails, the temp file is removed.
  fs::create_directories(dir.File("isdir.mavdb"));
  EXPECT_THROW(WriteTile(dir.File("isdir.mavdb"), c_old), InputError);
  EXPECT_TRUE(TempFilesOf(dir.File("isdir.mavdb")).empty());
}

// A real kill: a child writes a large tile slowly and is SIGKILLed while its
// temp file is being written; the destination must remain the old complete
// tile, and the next write cleans up the dead child's temp file.
TEST(TileWriter, KilledWriterLeavesTheOldCompleteTile) {
  ScratchDir dir("tile");
  const std::string path = dir.File("k.mavdb");
  const TileContent c_old = RandomContent(30);
  WriteTile(path, c_old);
  const std::string old_bytes = ReadBytes(path);
  ContentSize big;
  big.panoramas = 50;
  big.max_features = 4000;  // ~100k features, ~6 MB
  const TileContent c_big = RandomContent(31, big);

  std::fflush(nullptr);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    TileWriteOptions slow;
    slow.chunk_bytes = 64 * 1024;
    slow.on_progress = [](uint64_t, uint64_t) { std::this_thread::sleep_for(std::chrono::milliseconds(20)); };
    try {
      WriteTile(path, c_big, slow);
    } catch (...) {
      ::_exit(3);
    }
    ::_exit(0);
  }
  const std::string tmp = path + ".tmp-" + std::to_string(child);
  bool seen = false;
  for (int i = 0; i < 2000 && !seen; ++i) {
    std::error_code ec;
    seen = fs::exists(tmp, ec) && fs::file_size(tmp, ec) > 64 * 1024;
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ::kill(child, SIGKILL);
  int status = 0;
  ::waitpid(child, &status, 0);
  ASSERT_TRUE(seen) << "the child's temp file never appeared";
  ASSERT_TRUE(WIFSIGNALED(status)) << "the child finished before it was killed";
  EXPECT_EQ(ReadBytes(path), old_bytes);
  ExpectSameTile(c_old, *TileReader::Open(path));
  // The half-written temp file is refused if anyone opens it by mistake...
  EXPECT_TRUE(fs::exists(tmp));
  ExpectRefused(tmp);
  // ...and removed by the next write to the same tile.
  WriteTile(path, c_old);
  EXPECT_FALSE(fs::exists(tmp));
  EXPECT_TRUE(TempFilesOf(path).empty());
}

// ---- mavloc-inspect as a program --------------------------------------------
int RunCommand(const std::string& command) {
  const int rc = std::system(command.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(TileInspect, ReadsWhatWasWritten) {
  const std::string bin = std::string(MAVLOC_BIN_DIR) + "/mavloc-inspect";
  ASSERT_TRUE(fs::exists(bin)) << bin << " not built";
  const uint64_t seed = mavloc::testing::TestSeed();
  MAVLOC_SEED_TRACE(seed);
  ScratchDir dir("tile");
  const TileContent c = RandomContent(seed);
  const std::string tile = dir.File("i.mavdb");
  WriteTile(tile, c);

  // --panoramas is groundtruth/panoramas.csv: the dataset reader parses it.
  const std::string csv = dir.File("panoramas.csv");
  ASSERT_EQ(RunCommand("'" + bin + "' '" + tile + "' --panoramas > '" + csv + "'"), 0);
  const std::vector<PanoramaTruth> truth = ReadPanoramaTruth(csv);
  ASSERT_EQ(truth.size(), c.panoramas.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(truth[i].pano_id, c.panoramas[i].id);
    EXPECT_LT((truth[i].world_from_pano.position - c.panoramas[i].world_from_pano.position).norm(), 1e-4);
    EXPECT_LT(RotationAngleDeg(truth[i].world_from_pano.world_from_cam, c.panoramas[i].world_from_pano.world_from_cam),
              1e-6);
  }

  const std::string cut = dir.File("cutouts.csv");
  ASSERT_EQ(RunCommand("'" + bin + "' '" + tile + "' --cutouts > '" + cut + "'"), 0);
  const CsvTable cuts = CsvTable::Read(cut);
  ASSERT_EQ(cuts.rows(), c.cutouts.size());
  const int c_id = cuts.Column("cutout_id"), c_f = cuts.Column("features"), c_e = cuts.Column("E");
  for (size_t i = 0; i < c.cutouts.size(); ++i) {
    EXPECT_EQ(cuts.Text(i, c_id), c.cutouts[i].id);
    EXPECT_EQ(cuts.Int(i, c_f), c.cutouts[i].feature_count);
    EXPECT_NEAR(cuts.Double(i, c_e), c.cutouts[i].world_from_cam.position.x(), 1e-4);
  }

  const std::string summary = dir.File("summary.txt");
  ASSERT_EQ(RunCommand("'" + bin + "' '" + tile + "' > '" + summary + "'"), 0);
  const std::string text = mavloc::testing::ReadText(summary);
  EXPECT_NE(text.find("cutouts         " + std::to_string(c.cutouts.size()) + "\n"), std::string::npos) << text;
  EXPECT_NE(text.find("features        " + std::to_string(c.keypoints.size()) + "\n"), std::string::npos) << text;
  EXPECT_NE(text.find("checksum        xxh64"), std::string::npos) << text;
  EXPECT_NE(text.find(" ok\n"), std::string::npos) << text;
  EXPECT_NE(text.find(c.provenance.git_describe), std::string::npos) << text;
  EXPECT_NE(text.find("EPSG:21781"), std::string::npos) << text;

  // A corrupt tile: exit code 1 and one message naming the file.
  std::string bytes = ReadBytes(tile);
  bytes[bytes.size() / 2] ^= 0x10;
  const std::string bad = dir.File("bad.mavdb");
  WriteBytes(bad, bytes);
  const std::string err = dir.File("err.txt");
  EXPECT_EQ(RunCommand("'" + bin + "' '" + bad + "' > /dev/null 2> '" + err + "'"), 1);
  const std::string message = mavloc::testing::ReadText(err);
  EXPECT_NE(message.find(bad), std::string::npos) << message;
  EXPECT_NE(message.find("checksum"), std::string::npos) << message;
  EXPECT_EQ(std::count(message.begin(), message.end(), '\n'), 1) << message;
}

// The tile reader's fuzz seeds (tests/fuzz/corpus/tile_reader) must be
// tiles of the current schema: a corpus of older tiles only reaches the
// version refusal, and fuzzing then tests nothing behind it. After a schema
// change, MAVLOC_REWRITE_FUZZ_SEED=1 rewrites the seed (a small randomized
// tile, every field filled) before checking.
TEST(TileFuzzSeeds, TheTileReaderCorpusHoldsTilesOfTheCurrentSchema) {
  const std::filesystem::path corpus =
      std::filesystem::path(MAVLOC_SOURCE_DIR) / "tests" / "fuzz" / "corpus" / "tile_reader";
  if (std::getenv("MAVLOC_REWRITE_FUZZ_SEED")) {
    ContentSize size;
    size.panoramas = 2;
    size.cutouts_per_pano = 2;
    size.max_features = 8;
    WriteTile((corpus / "seed_current_schema.mavdb").string(), RandomContent(11, size));
  }
  int opened = 0;
  for (const auto& e : std::filesystem::directory_iterator(corpus)) {
    try {
      const auto tile = TileReader::Open(e.path().string());
      opened += tile->num_cutouts() > 0;
    } catch (const InputError&) {
    }
  }
  EXPECT_GE(opened, 1) << "no tile in " << corpus << " opens with schema " << kTileSchemaVersion
                       << ": rerun this test with MAVLOC_REWRITE_FUZZ_SEED=1";
}

}  // namespace
}  // namespace mavloc
