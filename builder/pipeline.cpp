#include "builder/pipeline.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#include <sys/resource.h>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "builder/stitch.h"
#include "builder/tile_writer.h"
#include "common/csv.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/features/orb.h"
#include "common/geodesy.h"
#include "common/tile_format.h"

namespace mavloc {

namespace fs = std::filesystem;

namespace {

// Bump a stage's version when its code changes what it writes: the stamps
// of older work directories then no longer match and the stage is redone.
constexpr const char* kStitchVersion = "stitch 1";
constexpr const char* kPoseVersion = "pose 3";
constexpr const char* kCutoutVersion = "cutouts 1";
constexpr const char* kCoordVersion = "coordmaps 2";
constexpr const char* kFeatureVersion = "features 4";  // the extractor of common/features (its own comparison pattern)
constexpr const char* kAirViewVersion = "airviews 4";  // confirmed by neighbouring panoramas, features as kFeatureVersion
constexpr const char* kIndexVersion = "index 1";
constexpr const char* kTileVersion = "tile 3";  // 2: Cutout.kind; 3: Tile.feature_preprocessing
constexpr const char* kBuilderVersion = "mavloc-build 0.1";

using Clock = std::chrono::steady_clock;
double SecondsSince(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// CPU time of the whole process (all threads), user + system.
double ProcessCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

std::string Hex64(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, v);
  return buf;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot read");
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// XXH64 of a file's bytes, streamed.
std::string FileHash(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot read");
  Xxh64Stream hash;
  std::vector<char> buffer(size_t{1} << 20);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    hash.Update(buffer.data(), static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) throw InputError(path, "read error");
  return Hex64(hash.Digest());
}

// Accumulates the inputs of a stage as text; the stamp is their XXH64.
class Hasher {
 public:
  Hasher& Add(const std::string& key, const std::string& value) {
    text_ += key;
    text_ += '=';
    text_ += value;
    text_ += '\n';
    return *this;
  }
  Hasher& Add(const std::string& key, double value) { return Add(key, FormatDouble(value)); }
  std::string Hex() const { return Hex64(Xxh64(text_.data(), text_.size())); }

 private:
  std::string text_;
};

// The stamps of the work directory. A stamp holds the hash of its stage's
// inputs, then one line per output: the XXH64 of the file as written and its
// name. A cached output is reused only if its bytes still have that
// checksum: one changed since (a flipped byte, a truncated or edited file)
// is rebuilt and listed in changed(). Thread-safe.
class StageStamps {
 public:
  bool Matches(const std::string& stamp_path, const std::string& hash, const std::vector<std::string>& outputs) {
    std::error_code ec;
    if (!fs::is_regular_file(stamp_path, ec)) return false;
    std::ifstream in(stamp_path);
    std::string line;
    if (!std::getline(in, line) || line != hash) return false;
    for (const std::string& o : outputs) {
      // A stamp without the outputs' checksums cannot vouch for them.
      if (!std::getline(in, line) || line.size() < 18 || line.substr(17) != fs::path(o).filename().string())
        return false;
      if (!fs::is_regular_file(o, ec)) return false;
      if (line.substr(0, 16) != FileHash(o)) {
        std::lock_guard<std::mutex> lock(mutex_);
        changed_.push_back(o);
        return false;
      }
    }
    return true;
  }

  void Write(const std::string& stamp_path, const std::string& hash, const std::vector<std::string>& outputs) {
    std::string text = hash + "\n";
    for (const std::string& o : outputs) text += FileHash(o) + " " + fs::path(o).filename().string() + "\n";
    WriteFileAtomic(stamp_path, text);
  }

  std::vector<std::string> changed() const {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::string> sorted = changed_;
    std::sort(sorted.begin(), sorted.end());
    return sorted;
  }

 private:
  mutable std::mutex mutex_;
  std::vector<std::string> changed_;
};

// Runs f(i) for i in [0, n) on `threads` workers; f must not throw.
template <typename F>
void ParallelFor(int n, int threads, F&& f) {
  threads = std::max(1, std::min(threads, n));
  if (threads == 1) {
    for (int i = 0; i < n; ++i) f(i);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      for (int i = next++; i < n; i = next++) f(i);
    });
  for (std::thread& th : pool) th.join();
}

class Progress {
 public:
  Progress(bool enabled, std::ostream* out) : enabled_(enabled), out_(out ? out : &std::cerr) {}
  void Line(const std::string& text) {
    if (!enabled_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    *out_ << text << std::endl;
  }

 private:
  bool enabled_;
  std::ostream* out_;
  std::mutex mutex_;
};

std::string Fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

std::string PoseText(const Pose& p) {
  const Quat q = p.Quaternion();
  return FormatDouble(p.position.x()) + " " + FormatDouble(p.position.y()) + " " + FormatDouble(p.position.z()) +
         " " + FormatDouble(q.w()) + " " + FormatDouble(q.x()) + " " + FormatDouble(q.y()) + " " +
         FormatDouble(q.z());
}

Pose ParsePoseText(const std::string& text, const std::string& file) {
  std::istringstream in(text);
  double v[7];
  for (double& x : v)
    if (!(in >> x)) throw InputError(file, "malformed pose in the work directory");
  Pose p;
  p.position = Vec3(v[0], v[1], v[2]);
  p.world_from_cam = RotationFromQuaternion(v[3], v[4], v[5], v[6]);
  return p;
}

// One panorama through the stages.
struct Pano {
  PanoramaGeotag geotag;
  PanoramaSource source;
  bool ok = true;
  std::string error;
  std::string stitched_path;
  std::string stitch_hash, pose_hash, cutout_hash, coord_hash, feature_hash, air_hash;
  Pose geotag_pose, final_pose;
  bool refined = false;
  double score_before = 0, score_after = 0;
  std::string refine_reason;
  bool refine_ran = false;
  RefineReport refine_report;
};

// Model and everything derived from it, loaded on first need.
struct Model {
  std::string cadastral_path, terrain_path;
  std::once_flag once;
  std::string load_error;
  Mesh cadastral, terrain;
  std::unique_ptr<RayCaster> caster, terrain_caster;
  std::unique_ptr<SkylineModel> skyline;
  std::unique_ptr<GroundHeight> ground;

  // Throws InputError if the model cannot be loaded.
  void Ensure() {
    std::call_once(once, [&] {
      try {
        cadastral = ReadObj(cadastral_path);
        if (cadastral.NumTriangles() == 0) throw InputError(cadastral_path, "the cadastral model has no triangles");
        caster = std::make_unique<RayCaster>(cadastral);
        if (!terrain_path.empty()) {
          terrain = ReadObj(terrain_path);
          if (terrain.NumTriangles() > 0) terrain_caster = std::make_unique<RayCaster>(terrain);
        }
        skyline = std::make_unique<SkylineModel>(cadastral, *caster);
        ground = std::make_unique<GroundHeight>(terrain_caster.get(), cadastral);
      } catch (const std::exception& e) {
        load_error = e.what();
      }
    });
    if (!load_error.empty()) throw InputError(cadastral_path, load_error);
  }
};

fb::DescriptorType TileDescriptorType(FeatureType t) {
  switch (t) {
    case FeatureType::kOrb: return fb::DescriptorType::OrbBinary;
  }
  return fb::DescriptorType::None;
}

// ---- global index cache ------------------------------------------------------
template <typename T>
void PutVec(std::string* s, const std::vector<T>& v) {
  const uint64_t n = v.size();
  s->append(reinterpret_cast<const char*>(&n), sizeof n);
  s->append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}
template <typename T>
void GetVec(const std::string& s, size_t* at, std::vector<T>* v, const std::string& file) {
  uint64_t n = 0;
  if (*at + sizeof n > s.size()) throw InputError(file, "index cache truncated");
  std::memcpy(&n, s.data() + *at, sizeof n);
  *at += sizeof n;
  if (n > (s.size() - *at) / sizeof(T)) throw InputError(file, "index cache truncated");
  v->resize(n);
  std::memcpy(v->data(), s.data() + *at, n * sizeof(T));
  *at += n * sizeof(T);
}

void WriteIndexCache(const std::string& path, const TileContentGlobalIndex& g) {
  std::string s = "MVINDEX1";
  s.push_back(static_cast<char>(g.descriptor_type));
  s.append(reinterpret_cast<const char*>(&g.descriptor_bytes), sizeof g.descriptor_bytes);
  PutVec(&s, g.level_sizes);
  PutVec(&s, g.centroids);
  PutVec(&s, g.word_begin);
  PutVec(&s, g.postings);
  PutVec(&s, g.word_idf);
  PutVec(&s, g.cutout_norms);
  PutVec(&s, std::vector<char>(g.scoring.begin(), g.scoring.end()));
  WriteFileAtomic(path, s);
}

TileContentGlobalIndex ReadIndexCache(const std::string& path) {
  const std::string s = ReadAll(path);
  if (s.size() < 13 || s.compare(0, 8, "MVINDEX1") != 0) throw InputError(path, "not a mavloc index cache");
  TileContentGlobalIndex g;
  g.descriptor_type = static_cast<fb::DescriptorType>(static_cast<uint8_t>(s[8]));
  std::memcpy(&g.descriptor_bytes, s.data() + 9, sizeof g.descriptor_bytes);
  size_t at = 13;
  GetVec(s, &at, &g.level_sizes, path);
  GetVec(s, &at, &g.centroids, path);
  GetVec(s, &at, &g.word_begin, path);
  GetVec(s, &at, &g.postings, path);
  GetVec(s, &at, &g.word_idf, path);
  GetVec(s, &at, &g.cutout_norms, path);
  std::vector<char> scoring;
  GetVec(s, &at, &scoring, path);
  g.scoring.assign(scoring.begin(), scoring.end());
  return g;
}

std::string SpecsText(const std::vector<CutoutSpec>& specs) {
  std::string t;
  for (const CutoutSpec& s : specs)
    t += FormatDouble(s.yaw_deg) + "/" + FormatDouble(s.pitch_deg) + "/" + FormatDouble(s.hfov_deg) + "/" +
         std::to_string(s.width) + "x" + std::to_string(s.height) + ";";
  return t;
}

std::string FeatureOptionsText(const DatabaseFeatureOptions& o) {
  std::ostringstream t;
  const FeatureOptions& f = o.features;
  // The comparison pattern is part of what a descriptor means: a work
  // directory of another pattern must not be reused.
  char pattern[24];
  std::snprintf(pattern, sizeof pattern, "%016llx", static_cast<unsigned long long>(BriefPatternHash()));
  t << "type=" << FeatureTypeName(f.type) << " pattern=" << pattern << " levels=" << f.pyramid_levels << " scale=" << f.scale_factor
    << " fast=" << f.fast_threshold << " edge=" << f.edge_threshold_px
    << " clahe=" << FormatDouble(f.contrast_clip) << "/" << f.contrast_tile_px
    << " presmooth=" << FormatDouble(f.presmooth_sigma_px) << " upright=" << f.upright
    << " local_norm=" << FormatDouble(f.local_norm_sigma_px) << "/" << FormatDouble(f.local_norm_floor)
    << " original=" << o.views.include_original << " tilts=";
  for (double x : o.views.tilts) t << FormatDouble(x) << ",";
  t << " lon_step=" << o.views.longitude_step_deg << " per_view=" << o.views.max_keypoints_per_view
    << " max=" << o.max_features_per_cutout << " radius=" << o.discontinuity_radius_px
    << " curvature=" << FormatDouble(o.max_inverse_depth_curvature) << " range=" << FormatDouble(o.max_range_m);
  return t.str();
}

}  // namespace

std::string StitchedPanoramaPath(const std::string& work_dir, const std::string& pano_id) {
  return (fs::path(work_dir) / "stitch" / (pano_id + ".png")).string();
}
std::string CutoutImagePath(const std::string& work_dir, const std::string& pano_id, const std::string& cutout_id) {
  return (fs::path(work_dir) / "cutouts" / pano_id / (cutout_id + ".png")).string();
}
std::string CoordinateMapPath(const std::string& work_dir, const std::string& pano_id, const std::string& cutout_id) {
  return (fs::path(work_dir) / "coordmaps" / pano_id / (cutout_id + ".exr")).string();
}

std::string BuildOptions::Check() const {
  if (dataset_dir.empty()) return "no dataset directory";
  if (out_path.empty()) return "no output path (--out)";
  std::string why = cutouts.Check();
  if (!why.empty()) return why;
  if (!(geotags.camera_height_m >= 0 && geotags.camera_height_m < 100)) return "camera height must be in [0, 100) m";
  if (refine) {
    why = refine_options.Check();
    if (!why.empty()) return "refine: " + why;
  }
  why = features.Check();
  if (!why.empty()) return why;
  why = global_index.Check();
  if (!why.empty()) return why;
  why = air_views.Check();
  if (!why.empty()) return "air views: " + why;
  if (max_features_per_air_view < 1 || max_features_per_air_view > 65535)
    return "max_features_per_air_view must be in 1..65535";
  if (threads < 1 || threads > 256) return "threads must be in 1..256";
  return "";
}

std::string BuildOptions::Text() const {
  std::ostringstream t;
  t << "cutouts=" << SpecsText(MakeCutoutSpecs(cutouts)) << " camera_height_m=" << geotags.camera_height_m
    << " refine=" << refine << " max_range_m=" << coordinate_maps.max_range_m << " features={"
    << FeatureOptionsText(features) << "} index={b=" << global_index.branching << " L=" << global_index.levels
    << " seed=" << global_index.seed << "}";
  if (air_views.enabled) t << " air_views={" << air_views.Text() << " max_features=" << max_features_per_air_view << "}";
  return t.str();
}

BuildReport RunBuild(const BuildOptions& options) {
  const auto t_build = Clock::now();
  const double cpu_build = ProcessCpuSeconds();
  {
    const std::string why = options.Check();
    if (!why.empty()) throw InputError("options", why);
  }
  BuildReport report;
  Progress progress(options.progress, options.progress_stream);
  const std::string work = options.work_dir.empty() ? options.out_path + ".work" : options.work_dir;
  report.work_dir = work;
  for (const char* d : {"stitch", "pose", "cutouts", "coordmaps", "features", "airviews", "index"})
    fs::create_directories(fs::path(work) / d);
  const int saved_cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);  // our workers are the parallelism; OpenCV's pool would oversubscribe 2 cores
  struct RestoreCv {
    int n;
    ~RestoreCv() { cv::setNumThreads(n); }
  } restore_cv{saved_cv_threads};

  // ---- dataset ---------------------------------------------------------------
  const fs::path ds(options.dataset_dir);
  const DatasetInfo info = ReadDatasetInfo((ds / "dataset.json").string());
  const std::string index_path = (ds / "panoramas" / "index.csv").string();
  std::vector<PanoramaGeotag> geotags = ReadPanoramaIndex(index_path);
  if (geotags.empty()) throw InputError(index_path, "no panoramas");
  Geodesy geodesy(info.crs);
  Model model;
  model.cadastral_path = (ds / "model" / "cadastral.obj").string();
  if (!fs::is_regular_file(model.cadastral_path)) throw InputError(model.cadastral_path, "the cadastral model is missing");
  const std::string terrain_path = (ds / "model" / "terrain.obj").string();
  if (fs::is_regular_file(terrain_path)) model.terrain_path = terrain_path;
  std::vector<Pano> panos(geotags.size());
  for (size_t i = 0; i < geotags.size(); ++i) {
    panos[i].geotag = geotags[i];
    panos[i].source = LocatePanorama(options.dataset_dir, geotags[i]);
  }
  report.panoramas_total = static_cast<int>(panos.size());
  const int n = static_cast<int>(panos.size());
  const std::vector<CutoutSpec> specs = MakeCutoutSpecs(options.cutouts);

  double stage_cpu0 = 0;
  auto stage_begin = [&](const std::string& name) {
    report.stage_order.push_back(name);
    progress.Line("[" + name + "] ...");
    stage_cpu0 = ProcessCpuSeconds();
    return Clock::now();
  };
  auto stage_end = [&](const std::string& name, Clock::time_point t0) {
    StageCounts& c = report.stages[name];
    c.seconds = SecondsSince(t0);
    c.cpu_seconds = ProcessCpuSeconds() - stage_cpu0;
    progress.Line("[" + name + "] " + std::to_string(c.done) + " done, " + std::to_string(c.cached) + " cached, " +
                  std::to_string(c.failed) + " failed in " + Fmt("%.2f s", c.seconds) + Fmt(" (%.2f s CPU)", c.cpu_seconds));
  };
  std::mutex count_mutex;
  StageStamps stamps;
  auto count = [&](const std::string& stage, int done, int cached, int failed) {
    std::lock_guard<std::mutex> lock(count_mutex);
    StageCounts& c = report.stages[stage];
    c.done += done;
    c.cached += cached;
    c.failed += failed;
  };
  std::atomic<int> finished{0};
  auto item_line = [&](const std::string& stage, const Pano& p, const std::string& what) {
    progress.Line("[" + stage + "] " + std::to_string(++finished) + "/" + std::to_string(n) + " " +
                  p.geotag.pano_id + " " + what);
  };
  auto fail = [&](const std::string& stage, Pano& p, const std::string& what) {
    p.ok = false;
    p.error = what;
    count(stage, 0, 0, 1);
    progress.Line("[" + stage + "] panorama " + p.geotag.pano_id + " skipped: " + what);
  };

  // ---- model: hash and origin ---------------------------------------------------
  auto t0 = stage_begin("model");
  const std::string model_hash =
      FileHash(model.cadastral_path) + (model.terrain_path.empty() ? "" : "+" + FileHash(model.terrain_path));
  Vec3 origin;
  {
    const std::string origin_file = (fs::path(work) / "origin.txt").string();
    const std::string stamp = origin_file + ".stamp";
    const std::string hash = Hasher().Add("v", "model 1").Add("model", model_hash).Hex();
    if (stamps.Matches(stamp, hash, {origin_file})) {
      std::istringstream in(ReadAll(origin_file));
      if (!(in >> origin.x() >> origin.y() >> origin.z())) throw InputError(origin_file, "malformed origin");
      count("model", 0, 1, 0);
    } else {
      model.Ensure();
      Vec3 lo, hi;
      model.cadastral.Bounds(&lo, &hi);
      // Whole metres: the origin is a round, readable number and its own
      // representation error is nil.
      origin = ((lo + hi) / 2).array().round().matrix();
      WriteFileAtomic(origin_file, FormatDouble(origin.x()) + " " + FormatDouble(origin.y()) + " " +
                                       FormatDouble(origin.z()) + "\n");
      stamps.Write(stamp, hash, {origin_file});
      count("model", 1, 0, 0);
    }
  }
  stage_end("model", t0);

  // ---- stitch ------------------------------------------------------------------
  t0 = stage_begin("stitch");
  finished = 0;
  ParallelFor(n, options.threads, [&](int i) {
    Pano& p = panos[static_cast<size_t>(i)];
    try {
      Hasher h;
      h.Add("v", kStitchVersion).Add("id", p.geotag.pano_id);
      for (const std::string& f : p.source.files) {
        std::error_code ec;
        h.Add("file", fs::path(f).filename().string()).Add("hash", fs::is_regular_file(f, ec) ? FileHash(f) : "missing");
      }
      p.stitch_hash = h.Hex();
      p.stitched_path = p.source.stitched ? p.source.files[0] : StitchedPanoramaPath(work, p.geotag.pano_id);
      const std::string stamp = (fs::path(work) / "stitch" / (p.geotag.pano_id + ".stamp")).string();
      if (stamps.Matches(stamp, p.stitch_hash, {p.stitched_path})) {
        count("stitch", 0, 1, 0);
        item_line("stitch", p, "cached");
        return;
      }
      const auto t = Clock::now();
      const cv::Mat pano = StitchPanorama(p.source);
      if (!p.source.stitched) {
        const std::string tmp = p.stitched_path + ".tmp.png";
        if (!cv::imwrite(tmp, pano, {cv::IMWRITE_PNG_COMPRESSION, 1}))
          throw InputError(p.stitched_path, "cannot write the stitched panorama");
        fs::rename(tmp, p.stitched_path);
      }
      stamps.Write(stamp, p.stitch_hash, {p.stitched_path});
      count("stitch", 1, 0, 0);
      item_line("stitch", p, std::to_string(pano.cols) + "x" + std::to_string(pano.rows) + Fmt(" %.2f s", SecondsSince(t)));
    } catch (const std::exception& e) {
      fail("stitch", p, e.what());
    }
  });
  stage_end("stitch", t0);

  // ---- pose: geotag -> world, refinement -----------------------------------------
  t0 = stage_begin("pose");
  finished = 0;
  ParallelFor(n, options.threads, [&](int i) {
    Pano& p = panos[static_cast<size_t>(i)];
    if (!p.ok) return;
    try {
      const PanoramaGeotag& g = p.geotag;
      Hasher h;
      h.Add("v", kPoseVersion).Add("crs", info.crs).Add("model", model_hash).Add("id", g.pano_id);
      h.Add("lat", g.lat_deg).Add("lon", g.lon_deg).Add("h", g.height_m ? FormatDouble(*g.height_m) : "");
      h.Add("ypr", FormatDouble(g.orientation.yaw_deg) + " " + FormatDouble(g.orientation.pitch_deg) + " " +
                       FormatDouble(g.orientation.roll_deg));
      h.Add("camera_height", options.geotags.camera_height_m).Add("refine", options.refine ? "1" : "0");
      if (options.refine) h.Add("image", p.stitch_hash);
      p.pose_hash = h.Hex();
      const std::string file = (fs::path(work) / "pose" / (g.pano_id + ".txt")).string();
      const std::string stamp = (fs::path(work) / "pose" / (g.pano_id + ".stamp")).string();
      if (stamps.Matches(stamp, p.pose_hash, {file})) {
        std::istringstream in(ReadAll(file));
        std::string line;
        std::map<std::string, std::string> kv;
        while (std::getline(in, line)) {
          const size_t eq = line.find('=');
          if (eq != std::string::npos) kv[line.substr(0, eq)] = line.substr(eq + 1);
        }
        p.geotag_pose = ParsePoseText(kv["geotag"], file);
        p.final_pose = ParsePoseText(kv["final"], file);
        p.refined = kv["refined"] == "1";
        p.score_before = std::atof(kv["score_before"].c_str());
        p.score_after = std::atof(kv["score_after"].c_str());
        p.refine_reason = kv["reason"];
        count("pose", 0, 1, 0);
        item_line("pose", p, "cached");
        return;
      }
      const auto t = Clock::now();
      model.Ensure();
      const GeotagPose gp = WorldPoseFromGeotag(g, geodesy, *model.ground, options.geotags, index_path);
      p.geotag_pose = gp.world_from_pano;
      p.final_pose = gp.world_from_pano;
      p.refine_reason = "refinement disabled";
      if (options.refine) {
        const cv::Mat image = cv::imread(p.stitched_path, cv::IMREAD_COLOR);
        if (image.empty()) throw InputError(p.stitched_path, "cannot read the stitched panorama");
        p.refine_report = RefinePanoramaPose(image, p.geotag_pose, *model.skyline, options.refine_options);
        p.refine_ran = true;
        p.refined = p.refine_report.refined;
        p.refine_reason = p.refine_report.reason;
        p.score_before = p.refine_report.score_before;
        p.score_after = p.refine_report.score_after;
        if (p.refined) p.final_pose = p.refine_report.final;
      }
      // Poses go through their text form (exact round trip of the quaternion),
      // so a run that reads them back from the cache computes bit for bit
      // what this run computes from them.
      // (Text once: quaternion -> matrix -> quaternion is not bit exact.)
      const std::string geotag_text = PoseText(p.geotag_pose), final_text = PoseText(p.final_pose);
      p.geotag_pose = ParsePoseText(geotag_text, file);
      p.final_pose = ParsePoseText(final_text, file);
      std::string text = "geotag=" + geotag_text + "\nfinal=" + final_text +
                         "\nrefined=" + (p.refined ? "1" : "0") + "\nscore_before=" + FormatDouble(p.score_before) +
                         "\nscore_after=" + FormatDouble(p.score_after) + "\nreason=" + p.refine_reason +
                         "\nheight_source=" + gp.height_source + "\n";
      WriteFileAtomic(file, text);
      stamps.Write(stamp, p.pose_hash, {file});
      count("pose", 1, 0, 0);
      item_line("pose", p,
                std::string(p.refined ? "refined" : "unrefined (" + p.refine_reason + ")") + ", height from " +
                    gp.height_source + Fmt(" %.2f s", SecondsSince(t)));
    } catch (const std::exception& e) {
      fail("pose", p, e.what());
    }
  });
  {
    // Inspection tables: geotag and final poses in the ground-truth layout.
    std::vector<PanoramaTruth> geo_rows, final_rows;
    std::vector<std::pair<std::string, RefineReport>> refine_rows;
    for (const Pano& p : panos) {
      if (!p.ok) continue;
      geo_rows.push_back({p.geotag.pano_id, p.geotag_pose});
      final_rows.push_back({p.geotag.pano_id, p.final_pose});
      if (p.refine_ran) refine_rows.emplace_back(p.geotag.pano_id, p.refine_report);
    }
    WritePanoramaTruth((fs::path(work) / "poses_geotag.csv").string(), geo_rows);
    WritePanoramaTruth((fs::path(work) / "poses_final.csv").string(), final_rows);
    if (!refine_rows.empty()) WriteRefineReport((fs::path(work) / "refine_last_run.csv").string(), refine_rows);
  }
  stage_end("pose", t0);

  // ---- cutouts -----------------------------------------------------------------
  t0 = stage_begin("cutouts");
  finished = 0;
  ParallelFor(n, options.threads, [&](int i) {
    Pano& p = panos[static_cast<size_t>(i)];
    if (!p.ok) return;
    try {
      p.cutout_hash = Hasher().Add("v", kCutoutVersion).Add("image", p.stitch_hash).Add("specs", SpecsText(specs)).Hex();
      std::vector<std::string> outputs;
      for (const CutoutSpec& s : specs) outputs.push_back(CutoutImagePath(work, p.geotag.pano_id, CutoutId(p.geotag.pano_id, s)));
      const std::string stamp = (fs::path(work) / "cutouts" / (p.geotag.pano_id + ".stamp")).string();
      if (stamps.Matches(stamp, p.cutout_hash, outputs)) {
        count("cutouts", 0, 1, 0);
        item_line("cutouts", p, "cached");
        return;
      }
      const auto t = Clock::now();
      const cv::Mat image = cv::imread(p.stitched_path, cv::IMREAD_COLOR);
      if (image.empty()) throw InputError(p.stitched_path, "cannot read the stitched panorama");
      const std::vector<cv::Mat> cutouts = RenderCutouts(image, specs);
      fs::create_directories(fs::path(work) / "cutouts" / p.geotag.pano_id);
      for (size_t k = 0; k < specs.size(); ++k) {
        const std::string tmp = outputs[k] + ".tmp.png";
        if (!cv::imwrite(tmp, cutouts[k])) throw InputError(outputs[k], "cannot write the cutout");
        fs::rename(tmp, outputs[k]);
      }
      stamps.Write(stamp, p.cutout_hash, outputs);
      count("cutouts", 1, 0, 0);
      item_line("cutouts", p, std::to_string(specs.size()) + " cutouts" + Fmt(" %.2f s", SecondsSince(t)));
    } catch (const std::exception& e) {
      fail("cutouts", p, e.what());
    }
  });
  stage_end("cutouts", t0);

  auto cutout_pose = [&](const Pano& p, const CutoutSpec& s) {
    Pose pose;
    pose.world_from_cam = s.WorldFromCam(p.final_pose.world_from_cam);
    pose.position = p.final_pose.position;
    return pose;
  };

  // ---- coordinate maps -------------------------------------------------------------
  t0 = stage_begin("coordmaps");
  finished = 0;
  ParallelFor(n, options.threads, [&](int i) {
    Pano& p = panos[static_cast<size_t>(i)];
    if (!p.ok) return;
    try {
      p.coord_hash = Hasher()
                         .Add("v", kCoordVersion)
                         .Add("pose", p.pose_hash)
                         .Add("model", model_hash)
                         .Add("origin", FormatDouble(origin.x()) + " " + FormatDouble(origin.y()) + " " + FormatDouble(origin.z()))
                         .Add("specs", SpecsText(specs))
                         .Add("range", options.coordinate_maps.max_range_m)
                         .Hex();
      std::vector<std::string> outputs;
      for (const CutoutSpec& s : specs) outputs.push_back(CoordinateMapPath(work, p.geotag.pano_id, CutoutId(p.geotag.pano_id, s)));
      const std::string stamp = (fs::path(work) / "coordmaps" / (p.geotag.pano_id + ".stamp")).string();
      if (stamps.Matches(stamp, p.coord_hash, outputs)) {
        count("coordmaps", 0, 1, 0);
        item_line("coordmaps", p, "cached");
        return;
      }
      const auto t = Clock::now();
      model.Ensure();
      fs::create_directories(fs::path(work) / "coordmaps" / p.geotag.pano_id);
      double valid = 0;
      for (size_t k = 0; k < specs.size(); ++k) {
        CoordinateMap map = ComputeCoordinateMap(*model.caster, cutout_pose(p, specs[k]), specs[k].Camera(), origin,
                                                 options.coordinate_maps, &model.cadastral);
        map.cutout_id = CutoutId(p.geotag.pano_id, specs[k]);
        valid += map.ValidFraction() / specs.size();
        WriteCoordinateMapExr(outputs[k], map);
      }
      stamps.Write(stamp, p.coord_hash, outputs);
      count("coordmaps", 1, 0, 0);
      item_line("coordmaps", p, Fmt("%.0f%% of pixels on the model", 100 * valid) + Fmt(" %.2f s", SecondsSince(t)));
    } catch (const std::exception& e) {
      fail("coordmaps", p, e.what());
    }
  });
  stage_end("coordmaps", t0);

  // ---- features ----------------------------------------------------------------
  t0 = stage_begin("features");
  finished = 0;
  const std::string feature_text = FeatureOptionsText(options.features);
  ParallelFor(n, options.threads, [&](int i) {
    Pano& p = panos[static_cast<size_t>(i)];
    if (!p.ok) return;
    try {
      p.feature_hash = Hasher()
                           .Add("v", kFeatureVersion)
                           .Add("cutouts", p.cutout_hash)
                           .Add("coordmaps", p.coord_hash)
                           .Add("options", feature_text)
                           .Hex();
      const std::string file = (fs::path(work) / "features" / (p.geotag.pano_id + ".bin")).string();
      const std::string stamp = (fs::path(work) / "features" / (p.geotag.pano_id + ".stamp")).string();
      if (stamps.Matches(stamp, p.feature_hash, {file})) {
        count("features", 0, 1, 0);
        item_line("features", p, "cached");
        return;
      }
      const auto t = Clock::now();
      model.Ensure();
      std::vector<CutoutFeatures> all;
      size_t kept = 0;
      for (const CutoutSpec& s : specs) {
        const std::string id = CutoutId(p.geotag.pano_id, s);
        const cv::Mat image = cv::imread(CutoutImagePath(work, p.geotag.pano_id, id), cv::IMREAD_GRAYSCALE);
        if (image.empty()) throw InputError(CutoutImagePath(work, p.geotag.pano_id, id), "cannot read the cutout");
        const CoordinateMap map = ReadCoordinateMapExr(CoordinateMapPath(work, p.geotag.pano_id, id));
        const std::vector<SimulatedView> views = PlanAffineViews(image.cols, image.rows, options.features.views);
        all.push_back(ExtractDatabaseFeatures(image, map, *model.caster, views, options.features, &model.cadastral));
        kept += all.back().size();
      }
      WriteCutoutFeatures(file, all);
      stamps.Write(stamp, p.feature_hash, {file});
      count("features", 1, 0, 0);
      item_line("features", p, std::to_string(kept) + " features" + Fmt(" %.2f s", SecondsSince(t)));
    } catch (const std::exception& e) {
      fail("features", p, e.what());
    }
  });
  stage_end("features", t0);

  // ---- air views ----------------------------------------------------------------
  // The database features that bridge the air-ground gap (builder/air_views.h):
  // the same extractor on the panorama re-projected to drone viewpoints.
  DatabaseFeatureOptions air_feature_options = options.features;
  air_feature_options.views.tilts.clear();
  air_feature_options.views.include_original = true;
  air_feature_options.views.max_keypoints_per_view = options.max_features_per_air_view;
  air_feature_options.max_features_per_cutout = options.max_features_per_air_view;
  const std::string air_text = options.air_views.Text() + " " + FeatureOptionsText(air_feature_options);
  auto air_views_of = [&](const Pano& p) {
    model.Ensure();
    return PlanAirViews(p.geotag.pano_id, p.final_pose, *model.caster, options.air_views);
  };
  // The panoramas whose views confirm a panorama's air views (nearest first).
  auto neighbours_of = [&](size_t i) {
    std::vector<std::pair<double, size_t>> near;
    for (size_t j = 0; j < panos.size(); ++j) {
      if (j == i || !panos[j].ok) continue;
      const double d = (panos[j].final_pose.position - panos[i].final_pose.position).norm();
      if (d <= options.air_views.max_neighbour_distance_m) near.push_back({d, j});
    }
    std::sort(near.begin(), near.end());
    std::vector<size_t> out;
    for (size_t k = 0; k < near.size() && static_cast<int>(k) < options.air_views.consistency_neighbours; ++k)
      out.push_back(near[k].second);
    return out;
  };
  t0 = stage_begin("airviews");
  finished = 0;
  if (options.air_views.enabled) {
    ParallelFor(n, options.threads, [&](int i) {
      Pano& p = panos[static_cast<size_t>(i)];
      if (!p.ok) return;
      try {
        const std::vector<size_t> neighbours = neighbours_of(static_cast<size_t>(i));
        Hasher hasher;
        hasher.Add("v", kAirViewVersion)
            .Add("image", p.stitch_hash)
            .Add("pose", p.pose_hash)
            .Add("model", model_hash)
            .Add("origin", FormatDouble(origin.x()) + " " + FormatDouble(origin.y()) + " " + FormatDouble(origin.z()))
            .Add("options", air_text);
        for (size_t j : neighbours) hasher.Add("neighbour_image", panos[j].stitch_hash).Add("neighbour_pose", panos[j].pose_hash);
        p.air_hash = hasher.Hex();
        const std::string file = (fs::path(work) / "airviews" / (p.geotag.pano_id + ".bin")).string();
        const std::string stamp = (fs::path(work) / "airviews" / (p.geotag.pano_id + ".stamp")).string();
        if (stamps.Matches(stamp, p.air_hash, {file})) {
          count("airviews", 0, 1, 0);
          item_line("airviews", p, "cached");
          return;
        }
        const auto t = Clock::now();
        const std::vector<AirView> views = air_views_of(p);
        const cv::Mat pano = cv::imread(p.stitched_path, cv::IMREAD_COLOR);
        if (pano.empty()) throw InputError(p.stitched_path, "cannot read the stitched panorama");
        std::vector<cv::Mat> neighbour_images;
        std::vector<PanoramaImage> neighbour_panoramas;
        for (size_t j : neighbours) {
          neighbour_images.push_back(cv::imread(panos[j].stitched_path, cv::IMREAD_COLOR));
          if (neighbour_images.back().empty())
            throw InputError(panos[j].stitched_path, "cannot read the stitched panorama");
        }
        for (size_t k = 0; k < neighbours.size(); ++k)
          neighbour_panoramas.push_back({&neighbour_images[k], panos[neighbours[k]].final_pose});
        const std::vector<SimulatedView> plain = PlanAffineViews(views.empty() ? 1 : views[0].camera.width,
                                                                 views.empty() ? 1 : views[0].camera.height,
                                                                 air_feature_options.views);
        const fs::path image_dir = fs::path(work) / "airviews" / p.geotag.pano_id;
        fs::create_directories(image_dir);
        std::vector<CutoutFeatures> all;
        size_t kept = 0;
        double seen = 0;
        for (const AirView& v : views) {
          cv::Mat image, gray;
          CoordinateMap map;
          seen += RenderAirView({&pano, p.final_pose}, neighbour_panoramas, *model.caster, &model.cadastral, v, origin,
                                options.air_views, &image, &map) /
                  static_cast<double>(views.size());
          // For inspection only (JPEG: 16 views per panorama add up).
          const std::string jpg = (image_dir / (v.id + ".jpg")).string();
          if (!cv::imwrite(jpg + ".tmp.jpg", image, {cv::IMWRITE_JPEG_QUALITY, 90}))
            throw InputError(jpg, "cannot write the air view");
          fs::rename(jpg + ".tmp.jpg", jpg);
          cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
          all.push_back(ExtractDatabaseFeatures(gray, map, *model.caster, plain, air_feature_options, &model.cadastral));
          kept += all.back().size();
        }
        WriteCutoutFeatures(file, all);
        stamps.Write(stamp, p.air_hash, {file});
        count("airviews", 1, 0, 0);
        item_line("airviews", p, std::to_string(views.size()) + " views, " + Fmt("%.0f%% seen, ", 100 * seen) +
                                     std::to_string(kept) + " features" + Fmt(" %.2f s", SecondsSince(t)));
      } catch (const std::exception& e) {
        fail("airviews", p, e.what());
      }
    });
  }
  stage_end("airviews", t0);

  for (const Pano& p : panos)
    if (!p.ok) report.failed_panoramas.emplace_back(p.geotag.pano_id, p.error);
  report.panoramas_built = static_cast<int>(std::count_if(panos.begin(), panos.end(), [](const Pano& p) { return p.ok; }));
  if (report.panoramas_built == 0)
    throw InputError(index_path, "no panorama could be built (" + std::to_string(n) + " failed; first: " +
                                     (report.failed_panoramas.empty() ? "" : report.failed_panoramas[0].second) + ")");

  // ---- gather (index order) ---------------------------------------------------------
  TileContent content;
  content.crs = geodesy.world_crs();
  content.origin = origin;
  content.descriptor_type = TileDescriptorType(options.features.features.type);
  content.feature_preprocessing.contrast_clip = options.features.features.contrast_clip;
  content.feature_preprocessing.contrast_tile_px = static_cast<uint32_t>(options.features.features.contrast_tile_px);
  content.feature_preprocessing.presmooth_sigma_px = options.features.features.presmooth_sigma_px;
  content.feature_preprocessing.local_norm_sigma_px = options.features.features.local_norm_sigma_px;
  content.feature_preprocessing.local_norm_floor = options.features.features.local_norm_floor;
  content.feature_preprocessing.upright = options.features.features.upright;
  content.descriptor_bytes = kDescriptorStrideBytes;
  std::vector<std::vector<CutoutFeatures>> features_of(panos.size());
  auto append_features = [&](const CutoutFeatures& f) {
    content.keypoints.insert(content.keypoints.end(), f.keypoints.begin(), f.keypoints.end());
    content.descriptors.insert(content.descriptors.end(), f.descriptors.begin(), f.descriptors.end());
    for (const Vec3& w : f.points_world) {
      const Vec3 rel = w - origin;
      content.points3d.push_back(TilePoint3f{static_cast<float>(rel.x()), static_cast<float>(rel.y()),
                                             static_cast<float>(rel.z())});
    }
  };
  Hasher tile_hash;
  tile_hash.Add("v", kTileVersion).Add("crs", content.crs).Add("options", options.Text());
  for (size_t i = 0; i < panos.size(); ++i) {
    const Pano& p = panos[i];
    if (!p.ok) continue;
    features_of[i] = ReadCutoutFeatures((fs::path(work) / "features" / (p.geotag.pano_id + ".bin")).string());
    if (features_of[i].size() != specs.size())
      throw InputError((fs::path(work) / "features" / (p.geotag.pano_id + ".bin")).string(), "cutout count differs");
    tile_hash.Add("pano", p.geotag.pano_id).Add("pose", p.pose_hash).Add("features", p.feature_hash);
    TileContentPanorama tp;
    tp.id = p.geotag.pano_id;
    tp.world_from_pano = p.final_pose;
    tp.geotag_world_from_pano = p.geotag_pose;
    tp.refined = p.refined;
    tp.score_before = p.score_before;
    tp.score_after = p.score_after;
    const uint32_t pano_index = static_cast<uint32_t>(content.panoramas.size());
    content.panoramas.push_back(tp);
    if (p.refined) ++report.panoramas_refined;
    for (size_t k = 0; k < specs.size(); ++k) {
      const CutoutSpec& s = specs[k];
      const CutoutFeatures& f = features_of[i][k];
      TileContentCutout c;
      c.id = CutoutId(p.geotag.pano_id, s);
      c.panorama = pano_index;
      c.yaw_deg = s.yaw_deg;
      c.pitch_deg = s.pitch_deg;
      c.hfov_deg = s.hfov_deg;
      c.width = static_cast<uint32_t>(s.width);
      c.height = static_cast<uint32_t>(s.height);
      const PinholeCamera cam = s.Camera();
      c.fx = cam.fx;
      c.fy = cam.fy;
      c.cx = cam.cx;
      c.cy = cam.cy;
      c.world_from_cam = cutout_pose(p, s);
      c.feature_begin = static_cast<uint32_t>(content.keypoints.size());
      c.feature_count = static_cast<uint32_t>(f.size());
      content.cutouts.push_back(c);
      append_features(f);
    }
    if (options.air_views.enabled) {
      const std::string file = (fs::path(work) / "airviews" / (p.geotag.pano_id + ".bin")).string();
      const std::vector<CutoutFeatures> air = ReadCutoutFeatures(file);
      const std::vector<AirView> views = air_views_of(p);
      if (air.size() != views.size()) throw InputError(file, "air view count differs");
      tile_hash.Add("air", p.air_hash);
      for (size_t k = 0; k < views.size(); ++k) {
        const AirView& v = views[k];
        TileContentCutout c;
        c.id = v.id;
        c.panorama = pano_index;
        c.yaw_deg = v.yaw_deg;
        c.pitch_deg = v.pitch_deg;
        c.hfov_deg = options.air_views.hfov_deg;
        c.width = static_cast<uint32_t>(v.camera.width);
        c.height = static_cast<uint32_t>(v.camera.height);
        c.fx = v.camera.fx;
        c.fy = v.camera.fy;
        c.cx = v.camera.cx;
        c.cy = v.camera.cy;
        c.world_from_cam = v.world_from_cam;
        c.feature_begin = static_cast<uint32_t>(content.keypoints.size());
        c.feature_count = static_cast<uint32_t>(air[k].size());
        c.kind = fb::CutoutKind::AirView;
        content.cutouts.push_back(c);
        append_features(air[k]);
      }
    }
  }
  tile_hash.Add("origin", FormatDouble(origin.x()) + " " + FormatDouble(origin.y()) + " " + FormatDouble(origin.z()));

  // ---- global index -------------------------------------------------------------------
  t0 = stage_begin("index");
  {
    Hasher h;
    h.Add("v", kIndexVersion).Add("b", options.global_index.branching).Add("L", options.global_index.levels);
    h.Add("min_per_word", options.global_index.min_descriptors_per_word)
        .Add("train", options.global_index.max_training_descriptors)
        .Add("iterations", options.global_index.iterations)
        .Add("seed", std::to_string(options.global_index.seed));
    for (size_t i = 0; i < panos.size(); ++i)
      if (panos[i].ok) h.Add("features", panos[i].feature_hash).Add("air", panos[i].air_hash);
    const std::string hash = h.Hex();
    tile_hash.Add("index", hash);
    const std::string file = (fs::path(work) / "index" / "global_index.bin").string();
    const std::string stamp = (fs::path(work) / "index" / "global_index.stamp").string();
    if (stamps.Matches(stamp, hash, {file})) {
      content.global_index = ReadIndexCache(file);
      count("index", 0, 1, 0);
    } else {
      std::vector<DescriptorBlock> blocks;
      for (const TileContentCutout& c : content.cutouts)
        blocks.push_back({content.descriptors.data() + static_cast<size_t>(c.feature_begin) * kDescriptorStrideBytes,
                          c.feature_count});
      content.global_index = BuildGlobalIndex(blocks, content.descriptor_type,
                                              DescriptorBytes(options.features.features.type), options.global_index);
      WriteIndexCache(file, content.global_index);
      stamps.Write(stamp, hash, {file});
      count("index", 1, 0, 0);
    }
    report.words = content.global_index.level_sizes.empty() ? 0 : content.global_index.level_sizes.back();
    progress.Line("[index] " + std::to_string(report.words) + " words over " + std::to_string(content.keypoints.size()) +
                  " features");
  }
  stage_end("index", t0);

  // ---- tile ------------------------------------------------------------------------
  t0 = stage_begin("tile");
  content.provenance.builder_version = kBuilderVersion;
  content.provenance.dataset_name = info.name;
  content.provenance.dataset_path = options.dataset_dir;
  content.provenance.options_text = options.Text();
  report.cutouts = static_cast<int>(content.cutouts.size());
  report.features = content.keypoints.size();
  {
    tile_hash.Add("dataset", info.name).Add("dataset_path", options.dataset_dir);
    const std::string hash = tile_hash.Hex();
    const std::string stamp = (fs::path(work) / "tile.stamp").string();
    // The stamp also names the output: another --out is another tile.
    const std::string stamp_hash = Hasher().Add("tile", hash).Add("out", fs::absolute(options.out_path).string()).Hex();
    if (stamps.Matches(stamp, stamp_hash, {options.out_path})) {
      count("tile", 0, 1, 0);
    } else {
      WriteTile(options.out_path, content);
      stamps.Write(stamp, stamp_hash, {options.out_path});
      count("tile", 1, 0, 0);
    }
    report.tile_bytes = fs::file_size(options.out_path);
    progress.Line("[tile] " + options.out_path + ": " + std::to_string(report.panoramas_built) + " panoramas, " +
                  std::to_string(report.cutouts) + " cutouts, " + std::to_string(report.features) + " features, " +
                  Fmt("%.1f MB", report.tile_bytes / 1e6));
  }
  stage_end("tile", t0);

  report.changed_outputs = stamps.changed();
  for (const std::string& o : report.changed_outputs)
    progress.Line("[cache] " + o + " changed since it was written (checksum): rebuilt");

  // Timings of this run, for docs and inspection.
  {
    CsvWriter w((fs::path(work) / "timings.csv").string(),
                {"stage", "done", "cached", "failed", "seconds", "cpu_seconds"});
    for (const std::string& s : report.stage_order) {
      const StageCounts& c = report.stages[s];
      w.Row({s, std::to_string(c.done), std::to_string(c.cached), std::to_string(c.failed), FormatFixed(c.seconds, 3),
             FormatFixed(c.cpu_seconds, 3)});
    }
    w.Close();
  }
  report.seconds = SecondsSince(t_build);
  report.cpu_seconds = ProcessCpuSeconds() - cpu_build;
  return report;
}

}  // namespace mavloc
