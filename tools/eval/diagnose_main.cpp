// mavloc-diagnose: where do a flight's frames lose their matches? For each
// frame, with the ground truth pose, it scores every tile cutout near the
// true position: how many of its features the frame should see (projected
// with the true pose, inside the image), how many descriptor matches the
// runtime's matcher gives, and how many of those are correct (the cutout
// feature's 3D point reprojects within --tolerance-px of the frame keypoint
// under the true pose). So the gap between "the database has the point" and
// "the matcher finds it" is measured, per cutout kind (cutouts against air
// views, builder/air_views.h), not guessed.
//
//   mavloc-diagnose --db TILE --dataset DIR --flight ID [--frames A:B]
//                   [--radius M] [--tolerance-px P] [--top N] [--profile FILE]
//                   [--oracle DIR --work WORKDIR]
// --oracle also writes, per frame, the undistorted frame and the air view
// rendered at the frame's TRUE pose from the nearest panorama (the best any
// database view could be: what remains between them is appearance change).
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/air_views.h"
#include "builder/mesh.h"
#include "builder/raycaster.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/tile_reader.h"
#include "runtime/frame_source.h"
#include "runtime/localizer.h"
#include "runtime/matcher.h"
#include "runtime/profile.h"

namespace fs = std::filesystem;
using namespace mavloc;

namespace {

int Usage(const std::string& why) {
  if (!why.empty()) std::cerr << "mavloc-diagnose: " << why << "\n";
  std::cerr << "usage: mavloc-diagnose --db TILE --dataset DIR --flight ID [--frames A:B] [--radius M]\n"
               "                       [--tolerance-px P] [--top N] [--profile FILE]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string db, dataset, flight, profile_path, oracle_dir, work_dir;
  long long first = 0, last = -1;
  double radius_m = 30, tolerance_px = 6;
  int top = 4;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--db") db = value();
    else if (a == "--dataset") dataset = value();
    else if (a == "--flight") flight = value();
    else if (a == "--profile") profile_path = value();
    else if (a == "--oracle") oracle_dir = value();
    else if (a == "--work") work_dir = value();
    else if (a == "--radius") radius_m = std::atof(value().c_str());
    else if (a == "--tolerance-px") tolerance_px = std::atof(value().c_str());
    else if (a == "--top") top = std::atoi(value().c_str());
    else if (a == "--frames") {
      const std::string v = value();
      const size_t colon = v.find(':');
      if (colon == std::string::npos) return Usage("--frames needs A:B");
      first = std::atoll(v.substr(0, colon).c_str());
      last = std::atoll(v.substr(colon + 1).c_str());
    } else return Usage("unknown option " + a);
  }
  if (db.empty() || dataset.empty() || flight.empty()) return Usage("--db, --dataset and --flight are required");
  try {
    const std::unique_ptr<TileReader> tile_ptr = TileReader::Open(db);
    const TileReader& tile = *tile_ptr;
    const RuntimeProfile profile = profile_path.empty() ? RuntimeProfile{} : RuntimeProfile::Load(profile_path);
    FlightFolderSource source((fs::path(dataset) / "flights" / flight).string());
    if (!source.camera()) throw InputError(flight, "the flight has no camera.yaml");
    const std::vector<FrameTruth> truth =
        ReadFrameTruth((fs::path(dataset) / "groundtruth" / "flights" / (flight + ".csv")).string());
    std::map<long long, Pose> true_pose;
    for (const FrameTruth& t : truth) true_pose[t.frame_id] = t.world_from_cam;

    FrontEnd front(*source.camera(), profile, QueryFeatureOptionsForTile(tile));
    const PinholeCamera& cam = front.undistorted();
    MatcherOptions mo;
    mo.ratio = static_cast<float>(profile.match_ratio);
    mo.max_distance_bits = profile.match_max_distance_bits;
    mo.mutual_check = profile.match_mutual;
    mo.max_query = profile.max_keypoints;
    mo.max_db_per_cutout = profile.max_db_features_per_cutout;
    Matcher matcher(mo);
    std::vector<DescriptorMatch> matches(static_cast<size_t>(profile.max_matches));
    std::vector<uint32_t> near(tile.num_cutouts());
    std::vector<float> xy(static_cast<size_t>(profile.max_db_features_per_cutout) * 2);
    const Vec3 origin = tile.origin();
    std::unique_ptr<RayCaster> caster;
    Mesh mesh;
    if (!oracle_dir.empty()) {
      if (work_dir.empty()) return Usage("--oracle needs --work (the builder's work directory)");
      mesh = ReadObj((fs::path(dataset) / "model" / "cadastral.obj").string());
      caster = std::make_unique<RayCaster>(mesh);
      fs::create_directories(oracle_dir);
    }

    struct Totals {
      long long frames = 0, in_view = 0, raw = 0, correct = 0;
    };
    std::map<std::string, Totals> by_kind;
    std::printf("frame  best cutouts (in_view/raw/correct)\n");
    Frame frame;
    PreparedFrame prepared(profile.max_keypoints);
    for (;;) {
      const FrameRead read = source.Next(&frame);
      if (read == FrameRead::kEnd) break;
      if (frame.frame_id < first || (last >= 0 && frame.frame_id > last)) continue;
      front.Prepare(read, frame, &prepared);
      if (prepared.bad || !true_pose.count(frame.frame_id)) continue;
      const Pose& pose = true_pose[frame.frame_id];
      if (caster) {
        size_t best = 0;
        double best_d = 1e300;
        for (size_t k = 0; k < tile.num_panoramas(); ++k) {
          const double d = (tile.panorama(k).world_from_pano.position - pose.position).norm();
          if (d < best_d) best_d = d, best = k;
        }
        const TilePanoramaView pano = tile.panorama(best);
        const std::string pano_path = (fs::path(work_dir) / "stitch" / (std::string(pano.id) + ".png")).string();
        const cv::Mat image = cv::imread(pano_path, cv::IMREAD_COLOR);
        if (image.empty()) throw InputError(pano_path, "cannot read the stitched panorama");
        AirView view;
        view.id = "oracle";
        view.camera = cam;
        view.world_from_cam = pose;
        AirViewOptions options;
        options.feature_margin_px = 0;
        cv::Mat rendered;
        CoordinateMap map;
        RenderAirView({&image, pano.world_from_pano}, {}, *caster, &mesh, view, origin, options, &rendered, &map);
        char name[64];
        std::snprintf(name, sizeof name, "frame_%06lld_oracle.png", frame.frame_id);
        cv::imwrite((fs::path(oracle_dir) / name).string(), rendered);
        std::snprintf(name, sizeof name, "frame_%06lld_undistorted.png", frame.frame_id);
        cv::Mat und;
        cv::Mat mx, my;
        source.camera()->camera.UndistortionMaps(cam, &mx, &my);
        cv::remap(frame.gray, und, mx, my, cv::INTER_LINEAR);
        cv::imwrite((fs::path(oracle_dir) / name).string(), und);
      }
      const size_t count = std::min(tile.CutoutsWithin(pose.position.x(), pose.position.y(), radius_m, near.data(),
                                                       near.size()),
                                    near.size());
      struct Row {
        std::string id;
        int in_view = 0, raw = 0, correct = 0;
        bool air_view = false;
      };
      std::vector<Row> rows;
      for (size_t i = 0; i < count; ++i) {
        const uint32_t c = near[i];
        const auto kps = tile.cutout_keypoints(c);
        const auto pts = tile.cutout_points3d(c);
        if (kps.empty()) continue;
        Row row;
        const TileCutoutView cut = tile.cutout(c);
        row.id = std::string(cut.id);
        row.air_view = cut.air_view;
        for (const auto& p : pts) {
          Vec2 px;
          const Vec3 X = origin + Vec3(p.x, p.y, p.z);
          if (cam.Project(pose.CamFromWorld(X), &px) && px.x() >= 0 && px.y() >= 0 && px.x() < cam.width &&
              px.y() < cam.height)
            ++row.in_view;
        }
        const size_t n = std::min(kps.size(), static_cast<size_t>(profile.max_db_features_per_cutout));
        for (size_t k = 0; k < n; ++k) {
          xy[2 * k] = kps[k].x;
          xy[2 * k + 1] = kps[k].y;
        }
        DescriptorSpan span;
        span.data = tile.cutout_descriptors(c).data();
        span.count = static_cast<int>(n);
        span.stride_bytes = static_cast<int>(tile.descriptor_bytes());
        span.xy = xy.data();
        const MatchReport rep = matcher.Match(prepared.features.descriptors(), prepared.features.size(),
                                              kDescriptorStrideBytes, &span, 1, matches.data(),
                                              static_cast<int>(matches.size()));
        row.raw = rep.matches;
        for (int m = 0; m < rep.matches; ++m) {
          const DescriptorMatch& dm = matches[static_cast<size_t>(m)];
          const auto& p = pts[static_cast<size_t>(dm.db)];
          Vec2 px;
          if (!cam.Project(pose.CamFromWorld(origin + Vec3(p.x, p.y, p.z)), &px)) continue;
          const Keypoint& q = prepared.features.keypoints()[dm.query];
          if ((px - Vec2(q.x, q.y)).norm() <= tolerance_px) ++row.correct;
        }
        Totals& t = by_kind[row.air_view ? "air view" : "cutout"];
        t.in_view += row.in_view;
        t.raw += row.raw;
        t.correct += row.correct;
        rows.push_back(row);
      }
      for (auto& [kind, t] : by_kind) ++t.frames;
      std::sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) {
        return a.correct != b.correct ? a.correct > b.correct : a.id < b.id;
      });
      std::printf("%5lld  %d features:", frame.frame_id, prepared.features.size());
      for (int k = 0; k < top && k < static_cast<int>(rows.size()); ++k)
        std::printf("  %s %d/%d/%d", rows[static_cast<size_t>(k)].id.c_str(), rows[static_cast<size_t>(k)].in_view,
                    rows[static_cast<size_t>(k)].raw, rows[static_cast<size_t>(k)].correct);
      std::printf("\n");
    }
    std::printf("\nkind       frames  in_view/frame  raw/frame  correct/frame  correct share\n");
    for (const auto& [kind, t] : by_kind)
      std::printf("%-9s %7lld %14.1f %10.1f %14.1f %13.1f%%\n", kind.c_str(), t.frames,
                  static_cast<double>(t.in_view) / std::max(1LL, t.frames),
                  static_cast<double>(t.raw) / std::max(1LL, t.frames),
                  static_cast<double>(t.correct) / std::max(1LL, t.frames),
                  100.0 * static_cast<double>(t.correct) / std::max(1LL, t.raw));
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "mavloc-diagnose: " << e.what() << "\n";
    return 1;
  }
}
