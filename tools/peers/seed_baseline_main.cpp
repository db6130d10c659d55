// mavloc-seed-baseline: the seed's air-ground pipeline (UZH 2013 thesis,
// A. Majdik et al., "Micro air vehicle localization and position tracking
// from textured 3D cadastral models", ICRA 2014) on stock OpenCV, as the
// baseline mavloc is benchmarked against (issue 6, docs/peers.md).
//
//   mavloc-seed-baseline --db TILE --flight DATASET/flights/ID --out poses.csv
//                        [--work WORKDIR] [--candidates 8] [--max-frames N]
//                        [--no-cache] [--cache-cutouts 64] [--threads 2]
//                        [--min-inliers 12] [--ransac-iterations 1000] [--ransac-px 2]
//                        [--truth GROUNDTRUTH.csv]
//
// Per frame: undistort (camera.yaml), ASIFT (cv::AffineFeature over cv::SIFT,
// OpenCV's default tilts and rotations), the `candidates` regular cutouts
// nearest to the GPS fix (the builder's PNGs in WORKDIR/cutouts, not its air
// views), the same ASIFT on each, FLANN KD-tree 2-NN with the ratio test 0.8,
// the cutout with the most matches, 2D-3D from its coordinate map (WORKDIR/
// coordmaps, nearest pixel), cv::solvePnPRansac with SOLVEPNP_EPNP, 2 px,
// confidence 0.95; the (E, N, U, yaw) covariance by Monte Carlo EPnP on 1000
// subsets of 8 inliers, unscaled (as the seed did), trusted from 20 valid ones.
//
// The seed extracted the cutouts' features again for every query. By default
// they are cached here in memory (the features and their FLANN index, least
// recently used out first): a frame then pays only for the cutouts it sees
// first. --no-cache is the seed's way. `ms` in poses.csv is the frame's wall
// time including any cutout extraction it triggered; the log also gives the
// process CPU time per frame (steadier than wall time on a shared machine).
//
// --truth (diagnostics, not for timing): per frame, how many 2D-3D matches
// of the chosen cutout reproject within 2 / 8 px under the true pose, and
// per candidate the share of its 3D points inside the true frame, its
// ratio-test matches and how many of them are true (within 8 px).
//
// Writes one poses.csv row per processed frame (all frames unless
// --max-frames): ok, or no_candidates (no GPS fix / no cutout), no_match (no
// ratio-test match), too_few_inliers (fewer than --min-inliers PnP inliers),
// uncertain (fewer than 20 valid Monte Carlo subsets), bad_frame.
// Exit status: 0 done, 1 bad input, 2 bad command line.
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <numeric>
#include <string>
#include <vector>

#include "builder/coordinate_map.h"
#include "builder/pipeline.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/pose_covariance.h"
#include "common/tile_reader.h"
#include "tools/eval/evaluation.h"
#include "tools/peers/seed_peers.h"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// CPU time of the whole process (all threads), ms: on the shared 2-core
// machine wall times swing with the load, CPU time much less.
double ProcessCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

struct Options {
  std::string tile_path, work_dir, flight_dir, out_path;
  int candidates = 8;
  long long max_frames = -1;
  bool cache = true;
  int cache_cutouts = 64;
  int threads = 2;
  double ratio = 0.8;              // Lowe's ratio test, the seed's value
  double ransac_px = 2.0;          // the seed's reprojection threshold
  double confidence = 0.95;        // the seed's RANSAC confidence
  int ransac_iterations = 1000;    // cap; confidence 0.95 stops RANSAC earlier
  int min_inliers = 12;
  int flann_trees = 4, flann_checks = 32;  // OpenCV's FlannBasedMatcher defaults
  std::string truth_path;          // diagnostics: groundtruth/flights/<id>.csv
};

void Usage() {
  std::fprintf(stderr,
               "usage: mavloc-seed-baseline --db TILE --flight DATASET/flights/ID --out poses.csv\n"
               "         [--work WORKDIR]       builder work directory (default TILE.work)\n"
               "         [--candidates 8]       regular cutouts nearest to the GPS fix\n"
               "         [--max-frames N]       only the first N frames\n"
               "         [--no-cache]           extract the cutouts' ASIFT per frame (the seed's way)\n"
               "         [--cache-cutouts 64]   cutouts kept in memory (least recently used out first)\n"
               "         [--threads 2]          OpenCV threads\n"
               "         [--min-inliers 12] [--ransac-iterations 1000] [--ratio 0.8] [--ransac-px 2]\n"
               "         [--truth GROUNDTRUTH.csv]  diagnostics: 2D-3D matches consistent with the true pose\n");
}

// ASIFT features of one image, and the KD-tree over their descriptors.
struct Features {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;  // CV_32F, 128 per row
};

struct CutoutEntry {
  Features features;
  std::unique_ptr<cv::flann::Index> index;
  std::unique_ptr<mavloc::CoordinateMap> map;  // loaded when the cutout is first the best
  long long last_used = 0;
};

class Baseline {
 public:
  Baseline(const Options& o, const mavloc::TileReader& tile) : o_(o), tile_(tile) {
    asift_ = cv::AffineFeature::create(cv::SIFT::create());
  }

  Features Extract(const cv::Mat& gray) const {
    Features f;
    asift_->detectAndCompute(gray, cv::noArray(), f.keypoints, f.descriptors);
    return f;
  }

  // The cutout's features (+ index), from the cache or extracted now;
  // *extract_ms gets the time spent extracting (0 on a cache hit).
  CutoutEntry& Cutout(size_t cutout, double* extract_ms) {
    ++clock_;
    *extract_ms = 0;
    auto it = cache_.find(cutout);
    if (it != cache_.end()) {
      it->second.last_used = clock_;
      ++hits_;
      return it->second;
    }
    const auto t0 = Clock::now();
    const mavloc::TileCutoutView c = tile_.cutout(cutout);
    const std::string pano(tile_.panorama(c.panorama).id);
    const std::string path = mavloc::CutoutImagePath(o_.work_dir, pano, std::string(c.id));
    const cv::Mat gray = cv::imread(path, cv::IMREAD_GRAYSCALE);
    if (gray.empty()) throw mavloc::InputError(path, "cannot read the cutout image (is --work the tile's builder work directory?)");
    CutoutEntry e;
    e.features = Extract(gray);
    if (e.features.descriptors.rows >= 2)
      e.index = std::make_unique<cv::flann::Index>(e.features.descriptors, cv::flann::KDTreeIndexParams(o_.flann_trees));
    e.last_used = clock_;
    *extract_ms = MsSince(t0);
    ++misses_;
    extract_total_ms_ += *extract_ms;
    Evict();
    return cache_.emplace(cutout, std::move(e)).first->second;
  }

  const mavloc::CoordinateMap& Map(size_t cutout, CutoutEntry& e) {
    if (!e.map) {
      const mavloc::TileCutoutView c = tile_.cutout(cutout);
      const std::string pano(tile_.panorama(c.panorama).id);
      e.map = std::make_unique<mavloc::CoordinateMap>(
          mavloc::ReadCoordinateMapExr(mavloc::CoordinateMapPath(o_.work_dir, pano, std::string(c.id))));
    }
    return *e.map;
  }

  // Ratio-test matches of the frame's features (query) against a cutout (train).
  std::vector<cv::DMatch> Match(const Features& frame, CutoutEntry& e) const {
    std::vector<cv::DMatch> out;
    if (!e.index || frame.descriptors.rows == 0) return out;
    cv::Mat indices(frame.descriptors.rows, 2, CV_32S), dists(frame.descriptors.rows, 2, CV_32F);
    e.index->knnSearch(frame.descriptors, indices, dists, 2, cv::flann::SearchParams(o_.flann_checks));
    const float ratio_sq = static_cast<float>(o_.ratio * o_.ratio);  // FLANN L2 distances are squared
    for (int i = 0; i < frame.descriptors.rows; ++i) {
      const int j0 = indices.at<int>(i, 0), j1 = indices.at<int>(i, 1);
      if (j0 < 0 || j1 < 0) continue;
      if (dists.at<float>(i, 0) < ratio_sq * dists.at<float>(i, 1))
        out.emplace_back(i, j0, std::sqrt(dists.at<float>(i, 0)));
    }
    return out;
  }

  // Without the cache, every frame starts from nothing (the seed's way).
  void BeginFrame() {
    if (!o_.cache) cache_.clear();
  }

  // Least recently used out; the capacity is at least candidates + 1, so the
  // cutouts of the current frame stay.
  void Evict() {
    const int capacity = std::max(o_.cache_cutouts, o_.candidates + 1);
    while (static_cast<int>(cache_.size()) >= capacity) {
      auto oldest = cache_.begin();
      for (auto it = cache_.begin(); it != cache_.end(); ++it)
        if (it->second.last_used < oldest->second.last_used) oldest = it;
      cache_.erase(oldest);
    }
  }

  long long hits() const { return hits_; }
  long long misses() const { return misses_; }
  double extract_total_ms() const { return extract_total_ms_; }

 private:
  const Options& o_;
  const mavloc::TileReader& tile_;
  cv::Ptr<cv::AffineFeature> asift_;
  std::map<size_t, CutoutEntry> cache_;  // few entries, outside any hot loop
  long long clock_ = 0, hits_ = 0, misses_ = 0;
  double extract_total_ms_ = 0;
};

// Everything the frames share.
struct FlightContext {
  FlightContext(const Options& options, const mavloc::TileReader& t, const mavloc::Geodesy& g)
      : o(options), tile(t), geodesy(g) {}
  const Options& o;
  const mavloc::TileReader& tile;
  const mavloc::Geodesy& geodesy;
  mavloc::Vec3 origin = mavloc::Vec3::Zero();
  fs::path flight;
  mavloc::PinholeCamera raw, undistorted;  // camera.yaml, and the same without distortion
  cv::Mat map_x, map_y;                    // raw -> undistorted
  cv::Matx33d K;
  mavloc::Mat3 body_from_cam = mavloc::BodyFromCamDefault();
  std::map<long long, mavloc::Pose> truth;  // --truth: world_from_cam per frame id
  uint64_t rng = 20131213;                  // Monte Carlo subsets: a fixed seed, reproducible runs
};

// Per-frame timings (wall, ms) and counts for the log.
struct FrameStats {
  double frame_ms = 0, cutouts_ms = 0, match_ms = 0, pnp_ms = 0;
  size_t frame_features = 0, matches = 0, matches_2d3d = 0;
  int true_2px = -1, true_8px = -1;  // 2D-3D matches within 2 / 8 px of the truth (--truth)
  std::string truth_candidates;      // per candidate: share of its 3D points the true frame sees, matches, true ones
};

// The seed's pipeline on one frame; fills r's status, pose, covariance,
// inliers and cutout (not ms).
void LocalizeFrame(FlightContext& ctx, const mavloc::FrameRecord& fr, Baseline& baseline, mavloc::PoseRecord* r,
                   FrameStats* st) {
  const cv::Mat image = cv::imread((ctx.flight / "images" / fr.image).string(), cv::IMREAD_GRAYSCALE);
  if (image.empty() || image.cols != ctx.raw.width || image.rows != ctx.raw.height) {
    r->status = mavloc::PoseStatus::kBadFrame;
    return;
  }
  if (!fr.gps_lat_deg || !fr.gps_lon_deg) {
    r->status = mavloc::PoseStatus::kNoCandidates;
    return;
  }
  const mavloc::Vec3 gps = ctx.geodesy.WorldFromWgs84(*fr.gps_lat_deg, *fr.gps_lon_deg, fr.gps_height_m.value_or(0));
  const std::vector<size_t> candidates =
      gps.allFinite() ? mavloc::seed::NearestRegularCutouts(ctx.tile, gps.x(), gps.y(), ctx.o.candidates)
                      : std::vector<size_t>{};
  if (candidates.empty()) {
    r->status = mavloc::PoseStatus::kNoCandidates;
    return;
  }
  baseline.BeginFrame();
  auto ts = Clock::now();
  cv::Mat gray;
  cv::remap(image, gray, ctx.map_x, ctx.map_y, cv::INTER_LINEAR);
  const Features frame = baseline.Extract(gray);
  st->frame_features = frame.keypoints.size();
  st->frame_ms = MsSince(ts);

  // The best cutout by ratio-test match count (the seed's selection).
  size_t best = candidates.front();
  std::vector<cv::DMatch> best_matches;
  for (size_t c : candidates) {
    double extract_ms = 0;
    CutoutEntry& e = baseline.Cutout(c, &extract_ms);
    st->cutouts_ms += extract_ms;
    ts = Clock::now();
    std::vector<cv::DMatch> m = baseline.Match(frame, e);
    st->match_ms += MsSince(ts);
    if (const auto it = ctx.truth.find(fr.frame_id); it != ctx.truth.end()) {
      // Diagnostics only (off the timed path's meaning: --truth runs are not timing runs).
      const mavloc::CoordinateMap& map = baseline.Map(c, e);
      int seen = 0, valid = 0, good = 0;
      for (int y = 0; y < map.depth.rows; y += 8)
        for (int x = 0; x < map.depth.cols; x += 8) {
          if (!map.Valid(x, y)) continue;
          ++valid;
          mavloc::Vec2 px;
          if (ctx.undistorted.Project(it->second.CamFromWorld(map.WorldPoint(x, y)), &px) && px.x() >= 0 &&
              px.y() >= 0 && px.x() < ctx.undistorted.width && px.y() < ctx.undistorted.height)
            ++seen;
        }
      for (const cv::DMatch& dm : m) {
        mavloc::Vec3 X;
        mavloc::Vec2 px;
        if (mavloc::seed::WorldPointAtPixel(map, e.features.keypoints[dm.trainIdx].pt, &X) &&
            ctx.undistorted.Project(it->second.CamFromWorld(X), &px) &&
            (px - mavloc::Vec2(frame.keypoints[dm.queryIdx].pt.x, frame.keypoints[dm.queryIdx].pt.y)).norm() <= 8)
          ++good;
      }
      char buf[160];
      std::snprintf(buf, sizeof buf, " %s:%.2f/%zu/%d", std::string(ctx.tile.cutout(c).id).c_str(),
                    valid ? static_cast<double>(seen) / valid : 0.0, m.size(), good);
      st->truth_candidates += buf;
    }
    if (m.size() > best_matches.size()) {
      best = c;
      best_matches = std::move(m);
    }
  }
  st->matches = best_matches.size();
  if (best_matches.empty()) {
    r->status = mavloc::PoseStatus::kNoMatch;
    return;
  }
  ts = Clock::now();
  double unused = 0;
  CutoutEntry& e = baseline.Cutout(best, &unused);
  const mavloc::CoordinateMap& map = baseline.Map(best, e);
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> pixels;
  for (const cv::DMatch& m : best_matches) {
    mavloc::Vec3 X;
    if (!mavloc::seed::WorldPointAtPixel(map, e.features.keypoints[m.trainIdx].pt, &X)) continue;
    X -= ctx.origin;  // EPnP is conditioned for coordinates near the scene
    object.emplace_back(X.x(), X.y(), X.z());
    pixels.emplace_back(frame.keypoints[m.queryIdx].pt);
  }
  st->matches_2d3d = object.size();
  if (const auto it = ctx.truth.find(fr.frame_id); it != ctx.truth.end()) {
    st->true_2px = st->true_8px = 0;
    for (size_t i = 0; i < object.size(); ++i) {
      mavloc::Vec2 px;
      const mavloc::Vec3 X = ctx.origin + mavloc::Vec3(object[i].x, object[i].y, object[i].z);
      if (!ctx.undistorted.Project(it->second.CamFromWorld(X), &px)) continue;
      const double err = std::hypot(px.x() - pixels[i].x, px.y() - pixels[i].y);
      st->true_2px += err <= 2;
      st->true_8px += err <= 8;
    }
  }
  r->cutout = std::string(ctx.tile.cutout(best).id);
  if (static_cast<int>(object.size()) < ctx.o.min_inliers) {
    r->status = mavloc::PoseStatus::kTooFewInliers;
    st->pnp_ms = MsSince(ts);
    return;
  }
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  const bool solved = cv::solvePnPRansac(object, pixels, ctx.K, cv::noArray(), rvec, tvec, false,
                                         ctx.o.ransac_iterations, static_cast<float>(ctx.o.ransac_px), ctx.o.confidence,
                                         inliers, cv::SOLVEPNP_EPNP);
  r->inliers = solved ? static_cast<int>(inliers.size()) : 0;
  if (!solved || r->inliers < ctx.o.min_inliers) {
    r->status = mavloc::PoseStatus::kTooFewInliers;
    st->pnp_ms = MsSince(ts);
    return;
  }
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  mavloc::Mat3 cam_from_world;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) cam_from_world(i, j) = R(i, j);
  const mavloc::Vec3 t(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  mavloc::Pose local;  // relative to the tile origin
  local.world_from_cam = cam_from_world.transpose();
  local.position = -cam_from_world.transpose() * t;

  // Monte Carlo covariance as the seed: EPnP on 1000 subsets of 8 inliers.
  std::vector<mavloc::Vec2> x(object.size());
  std::vector<mavloc::Vec3> X(object.size());
  for (size_t i = 0; i < object.size(); ++i) {
    x[i] = mavloc::Vec2((pixels[i].x - ctx.undistorted.cx) / ctx.undistorted.fx, (pixels[i].y - ctx.undistorted.cy) / ctx.undistorted.fy);
    X[i] = mavloc::Vec3(object[i].x, object[i].y, object[i].z);
  }
  mavloc::MonteCarloCovarianceOptions mc;
  mc.subset_solver = mavloc::SubsetSolver::kEPnP;
  mc.scale_to_full_set = false;
  mc.focal_px = ctx.undistorted.fx;
  const mavloc::EnuYawCovariance cov = mavloc::MonteCarloEnuYawCovariance(
      x.data(), X.data(), inliers.data(), static_cast<int>(inliers.size()), local, mc,
      Clock::now() + std::chrono::hours(1), ctx.rng, ctx.body_from_cam);
  mavloc::Pose world = local;
  world.position += ctx.origin;
  mavloc::seed::SetPose(world, ctx.geodesy, ctx.body_from_cam, r);
  r->source = mavloc::PoseSource::kGlobal;
  r->covariance = cov.covariance;
  r->status = cov.valid ? mavloc::PoseStatus::kOk : mavloc::PoseStatus::kUncertain;
  st->pnp_ms = MsSince(ts);
}

bool ParseArgs(int argc, char** argv, Options* o) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
      return argv[++i];
    };
    if (a == "--db") o->tile_path = value();
    else if (a == "--work") o->work_dir = value();
    else if (a == "--flight") o->flight_dir = value();
    else if (a == "--out") o->out_path = value();
    else if (a == "--candidates") o->candidates = std::atoi(value());
    else if (a == "--max-frames") o->max_frames = std::atoll(value());
    else if (a == "--no-cache") o->cache = false;
    else if (a == "--cache-cutouts") o->cache_cutouts = std::atoi(value());
    else if (a == "--threads") o->threads = std::atoi(value());
    else if (a == "--min-inliers") o->min_inliers = std::atoi(value());
    else if (a == "--ransac-iterations") o->ransac_iterations = std::atoi(value());
    else if (a == "--ratio") o->ratio = std::atof(value());
    else if (a == "--ransac-px") o->ransac_px = std::atof(value());
    else if (a == "--truth") o->truth_path = value();
    else if (a == "-h" || a == "--help") return false;
    else throw std::invalid_argument("unknown argument '" + a + "'");
  }
  if (o->tile_path.empty() || o->flight_dir.empty() || o->out_path.empty())
    throw std::invalid_argument("--db, --flight and --out are required");
  if (o->work_dir.empty()) o->work_dir = o->tile_path + ".work";
  if (o->candidates < 1 || o->threads < 1 || o->min_inliers < 5 || o->ransac_iterations < 1 ||
      !(o->ratio > 0 && o->ratio <= 1) || !(o->ransac_px > 0))
    throw std::invalid_argument("--candidates, --threads >= 1, --min-inliers >= 5, 0 < --ratio <= 1, --ransac-px > 0");
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  try {
    if (!ParseArgs(argc, argv, &o)) {
      Usage();
      return 0;
    }
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "mavloc-seed-baseline: %s\n", e.what());
    Usage();
    return 2;
  }
  try {
    cv::setNumThreads(o.threads);
    const std::unique_ptr<mavloc::TileReader> tile = mavloc::TileReader::Open(o.tile_path);
    if (!fs::is_directory(fs::path(o.work_dir) / "cutouts"))
      throw mavloc::InputError(o.work_dir, "no cutouts/ here: --work must be the builder's work directory of the tile");
    const mavloc::Geodesy geodesy{std::string(tile->crs())};
    const mavloc::Vec3 origin = tile->origin();
    const fs::path flight(o.flight_dir);
    const std::vector<mavloc::FrameRecord> frames = mavloc::ReadFrames((flight / "frames.csv").string());
    const mavloc::CameraInfo camera_info = mavloc::ReadCameraYaml((flight / "camera.yaml").string());
    const mavloc::PinholeCamera raw = camera_info.camera;
    const mavloc::PinholeCamera undistorted = raw.Undistorted();
    cv::Mat map_x, map_y;
    raw.UndistortionMaps(undistorted, &map_x, &map_y);
    const cv::Matx33d K(undistorted.fx, 0, undistorted.cx, 0, undistorted.fy, undistorted.cy, 0, 0, 1);
    std::fprintf(stderr, "mavloc-seed-baseline: %zu frames, %zu regular of %zu cutouts, cache %s\n", frames.size(),
                 mavloc::seed::RegularCutouts(*tile).size(), tile->num_cutouts(),
                 o.cache ? std::to_string(o.cache_cutouts).c_str() : "off (the seed's way)");

    FlightContext ctx(o, *tile, geodesy);
    ctx.origin = origin;
    ctx.flight = flight;
    ctx.raw = raw;
    ctx.undistorted = undistorted;
    ctx.map_x = map_x;
    ctx.map_y = map_y;
    ctx.K = K;
    ctx.body_from_cam = camera_info.body_from_cam;
    if (!o.truth_path.empty())
      for (const mavloc::FrameTruth& t : mavloc::ReadFrameTruth(o.truth_path)) ctx.truth[t.frame_id] = t.world_from_cam;
    Baseline baseline(o, *tile);
    std::vector<mavloc::PoseRecord> rows;
    std::vector<double> frame_asift_ms, match_ms, pnp_ms, cpu_frame_ms;
    const size_t n = o.max_frames >= 0 ? std::min<size_t>(frames.size(), o.max_frames) : frames.size();
    for (size_t f = 0; f < n; ++f) {
      const mavloc::FrameRecord& fr = frames[f];
      const auto t0 = Clock::now();
      const double cpu0 = ProcessCpuMs();
      mavloc::PoseRecord r;
      r.frame_id = fr.frame_id;
      r.t_s = fr.t_s;
      FrameStats st;
      LocalizeFrame(ctx, fr, baseline, &r, &st);
      r.ms = MsSince(t0);
      const double cpu_ms = ProcessCpuMs() - cpu0;
      cpu_frame_ms.push_back(cpu_ms);
      if (st.frame_ms > 0) frame_asift_ms.push_back(st.frame_ms);
      if (st.match_ms > 0) match_ms.push_back(st.match_ms);
      if (st.pnp_ms > 0) pnp_ms.push_back(st.pnp_ms);
      std::fprintf(stderr,
                   "frame %lld: %s %s inliers %d | frame ASIFT %.0f ms (%zu features), cutout ASIFT %.0f ms, "
                   "FLANN %.0f ms (%zu matches, %zu 2D-3D), PnP %.0f ms | %.0f ms (CPU %.0f ms)%s\n",
                   r.frame_id, mavloc::ToString(r.status), r.cutout.c_str(), r.inliers, st.frame_ms, st.frame_features,
                   st.cutouts_ms, st.match_ms, st.matches, st.matches_2d3d, st.pnp_ms, r.ms, cpu_ms,
                   st.true_2px < 0 ? ""
                                : (" | true pose: " + std::to_string(st.true_2px) + " within 2 px, " +
                                   std::to_string(st.true_8px) + " within 8 px; candidates (seen share/matches/true):" +
                                   st.truth_candidates).c_str());
      rows.push_back(r);
    }
    mavloc::WritePoses(o.out_path, rows);

    std::vector<double> ms;
    int ok = 0;
    for (const mavloc::PoseRecord& r : rows) {
      ms.push_back(r.ms);
      ok += r.status == mavloc::PoseStatus::kOk;
    }
    const double per_cutout = baseline.misses() ? baseline.extract_total_ms() / baseline.misses() : 0;
    const double median_frame = mavloc::Quantile(frame_asift_ms, 0.5);
    std::fprintf(stderr,
                 "mavloc-seed-baseline: %zu frames, %d ok; per frame median %.0f ms, p99 %.0f ms (wall, %d threads); "
                 "CPU median %.0f ms, mean %.0f ms\n"
                 "  frame ASIFT median %.0f ms; FLANN median %.0f ms; PnP median %.1f ms\n"
                 "  cutout ASIFT: %lld extractions, %.0f ms each on average, %lld cache hits\n"
                 "  the seed's way (cutouts extracted per frame) would take about %.0f ms per frame\n"
                 "wrote %s\n",
                 rows.size(), ok, mavloc::Quantile(ms, 0.5), mavloc::Quantile(ms, 0.99), o.threads,
                 mavloc::Quantile(cpu_frame_ms, 0.5),
                 cpu_frame_ms.empty() ? 0.0
                                      : std::accumulate(cpu_frame_ms.begin(), cpu_frame_ms.end(), 0.0) / cpu_frame_ms.size(),
                 median_frame,
                 mavloc::Quantile(match_ms, 0.5), mavloc::Quantile(pnp_ms, 0.5), baseline.misses(), per_cutout,
                 baseline.hits(),
                 median_frame + o.candidates * per_cutout + mavloc::Quantile(match_ms, 0.5) +
                     mavloc::Quantile(pnp_ms, 0.5),
                 o.out_path.c_str());
    return 0;
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-seed-baseline: %s\n", e.what());
    return 1;
  } catch (const cv::Exception& e) {
    std::fprintf(stderr, "mavloc-seed-baseline: OpenCV: %s\n", e.what());
    return 1;
  }
}
