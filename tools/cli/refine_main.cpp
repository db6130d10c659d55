// mavloc-refine: refines the panorama geotags of a dataset against its
// cadastral model (builder/refine.h) on its own, writes the per-panorama
// report and the before/after overlays into a work directory, and, where
// groundtruth/panoramas.csv exists, prints the error table before/after.
//
//   mavloc-refine DATASET --work DIR [--pano ID]... [--threads N] [--no-overlays] [--overlay-ext jpg|png]
//                 [--thumb-width W]   (also the upper half of each overlay at width W, for docs)
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <thread>
#include <vector>

#include "builder/geotags.h"
#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "builder/refine.h"
#include "builder/stitch.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"

namespace fs = std::filesystem;
using namespace mavloc;

namespace {

int Usage() {
  std::fprintf(stderr, "usage: mavloc-refine DATASET --work DIR [--pano ID]... [--threads N] [--no-overlays] [--overlay-ext jpg|png] [--thumb-width W]\n");
  return 2;
}

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

}  // namespace

int main(int argc, char** argv) {
  std::string dataset, work;
  std::vector<std::string> only;
  int threads = 2;
  bool overlays = true;
  std::string ext = "jpg";
  int thumb_width = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--work" && i + 1 < argc) {
      work = argv[++i];
    } else if (a == "--pano" && i + 1 < argc) {
      only.push_back(argv[++i]);
    } else if (a == "--threads" && i + 1 < argc) {
      threads = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--overlay-ext" && i + 1 < argc) {
      ext = argv[++i];
    } else if (a == "--thumb-width" && i + 1 < argc) {
      thumb_width = std::max(0, std::atoi(argv[++i]));
    } else if (a == "--no-overlays") {
      overlays = false;
    } else if (!a.empty() && a[0] != '-' && dataset.empty()) {
      dataset = a;
    } else {
      return Usage();
    }
  }
  if (dataset.empty() || work.empty()) return Usage();
  try {
    fs::create_directories(work);
    const DatasetInfo info = ReadDatasetInfo((fs::path(dataset) / "dataset.json").string());
    const Geodesy geodesy(info.crs);
    const std::string index_path = (fs::path(dataset) / "panoramas" / "index.csv").string();
    std::vector<PanoramaGeotag> tags = ReadPanoramaIndex(index_path);
    if (!only.empty())
      tags.erase(std::remove_if(tags.begin(), tags.end(),
                                [&](const PanoramaGeotag& t) {
                                  return std::find(only.begin(), only.end(), t.pano_id) == only.end();
                                }),
                 tags.end());
    const Mesh cadastral = ReadObj((fs::path(dataset) / "model" / "cadastral.obj").string());
    const RayCaster caster(cadastral);
    std::unique_ptr<Mesh> terrain_mesh;
    std::unique_ptr<RayCaster> terrain;
    const fs::path terrain_path = fs::path(dataset) / "model" / "terrain.obj";
    if (fs::exists(terrain_path)) {
      terrain_mesh = std::make_unique<Mesh>(ReadObj(terrain_path.string()));
      terrain = std::make_unique<RayCaster>(*terrain_mesh);
    }
    const GroundHeight ground(terrain.get(), cadastral);
    const SkylineModel model(cadastral, caster);
    const RefineOptions options;

    std::map<std::string, Pose> truth;
    const fs::path truth_path = fs::path(dataset) / "groundtruth" / "panoramas.csv";
    if (fs::exists(truth_path))
      for (const PanoramaTruth& t : ReadPanoramaTruth(truth_path.string())) truth[t.pano_id] = t.world_from_pano;

    std::vector<std::pair<std::string, RefineReport>> reports(tags.size());
    std::vector<std::string> errors(tags.size());
    std::atomic<size_t> next{0};
    std::mutex print_mutex;
    auto worker = [&]() {
      for (size_t i = next++; i < tags.size(); i = next++) {
        const PanoramaGeotag& tag = tags[i];
        reports[i].first = tag.pano_id;
        try {
          const GeotagPose gp = WorldPoseFromGeotag(tag, geodesy, ground, GeotagOptions{}, index_path);
          const cv::Mat pano = StitchPanorama(LocatePanorama(dataset, tag));
          cv::Mat before, after;
          reports[i].second = RefinePanoramaPose(pano, gp.world_from_pano, model, options,
                                                 overlays ? &before : nullptr, overlays ? &after : nullptr);
          if (overlays) {
            cv::imwrite((fs::path(work) / ("refine_" + tag.pano_id + "_before." + ext)).string(), before);
            cv::imwrite((fs::path(work) / ("refine_" + tag.pano_id + "_after." + ext)).string(), after);
            if (thumb_width > 0) {
              for (const auto& [img, name] : {std::pair<const cv::Mat*, const char*>{&before, "before"}, {&after, "after"}}) {
                cv::Mat top = (*img)(cv::Rect(0, 0, img->cols, img->rows / 2)), small;
                cv::resize(top, small, cv::Size(thumb_width, thumb_width * top.rows / top.cols), 0, 0, cv::INTER_AREA);
                cv::imwrite((fs::path(work) / ("refine_" + tag.pano_id + "_" + name + "_thumb.jpg")).string(), small,
                            {cv::IMWRITE_JPEG_QUALITY, 80});
              }
            }
          }
          std::lock_guard<std::mutex> lock(print_mutex);
          std::fprintf(stderr, "[mavloc-refine] %s: %s (%.1f s)\n", tag.pano_id.c_str(),
                       reports[i].second.reason.c_str(), reports[i].second.seconds);
        } catch (const std::exception& e) {
          errors[i] = e.what();
          reports[i].second.refined = false;
          reports[i].second.reason = std::string("skipped: ") + e.what();
          std::lock_guard<std::mutex> lock(print_mutex);
          std::fprintf(stderr, "[mavloc-refine] %s: skipped: %s\n", tag.pano_id.c_str(), e.what());
        }
      }
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
    worker();
    for (auto& th : pool) th.join();
    WriteRefineReport((fs::path(work) / "refine_report.csv").string(), reports);

    // The table vs ground truth (markdown, for docs/refinement.md).
    if (!truth.empty()) {
      std::printf("| pano | before m | before deg | after m | after deg | refined | score before -> after | s |\n");
      std::printf("|---|---|---|---|---|---|---|---|\n");
      std::vector<double> bp, br, ap, ar;
      int flagged = 0;
      for (const auto& [id, r] : reports) {
        auto it = truth.find(id);
        if (it == truth.end() || r.reason.rfind("skipped", 0) == 0) continue;
        const Pose& t = it->second;
        const double e0 = (r.initial.position - t.position).norm();
        const double a0 = RotationAngleDeg(r.initial.world_from_cam, t.world_from_cam);
        const double e1 = (r.optimised.position - t.position).norm();
        const double a1 = RotationAngleDeg(r.optimised.world_from_cam, t.world_from_cam);
        bp.push_back(e0);
        br.push_back(a0);
        if (r.refined) {
          ap.push_back(e1);
          ar.push_back(a1);
        } else {
          ++flagged;
        }
        std::printf("| %s | %.2f | %.2f | %.3f | %.3f | %s | %.2f -> %.2f | %.1f |\n", id.c_str(), e0, a0, e1, a1,
                    r.refined ? "yes" : ("no: " + r.reason).c_str(), r.score_before, r.score_after, r.seconds);
      }
      double max_p = 0, max_r = 0;
      for (double v : ap) max_p = std::max(max_p, v);
      for (double v : ar) max_r = std::max(max_r, v);
      std::printf("\nbefore: median %.2f m %.2f deg, mean %.2f m %.2f deg\n", Median(bp), Median(br),
                  bp.empty() ? NAN : std::accumulate(bp.begin(), bp.end(), 0.0) / bp.size(),
                  br.empty() ? NAN : std::accumulate(br.begin(), br.end(), 0.0) / br.size());
      std::printf("after (refined only, %zu of %zu; %d flagged): median %.3f m %.3f deg, max %.3f m %.3f deg\n",
                  ap.size(), bp.size(), flagged, Median(ap), Median(ar), max_p, max_r);
    }
    int skipped = 0;
    for (const std::string& e : errors) skipped += !e.empty();
    return skipped == static_cast<int>(tags.size()) && !tags.empty() ? 1 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-refine: %s\n", e.what());
    return 1;
  }
}
