// mavloc-colmap-export: the mavloc side of the COLMAP peer (issue 6,
// tools/colmap_peer.sh, docs/peers.md). Three steps around COLMAP's own
// programs:
//
//   mavloc-colmap-export prepare --db TILE --work WORKDIR --flight FLIGHT_DIR --out CDIR
//                                [--db-radius-m 30] [--pairs-per-frame 16]
//     CDIR/images/db/<cutout>.png    the tile's regular cutouts (links to the builder's PNGs)
//     CDIR/images/query/<frame>.png  the flight's frames, undistorted (camera.yaml)
//     CDIR/db_list.txt, query_list.txt          names for --image_list_path
//     CDIR/db_camera.txt, query_camera.txt      PINHOLE "fx,fy,cx,cy" (COLMAP pixels)
//     CDIR/db_pairs.txt    cutout pairs whose centres lie within --db-radius-m
//     CDIR/query_pairs.txt every frame with the --pairs-per-frame regular cutouts
//                          nearest to its GPS fix (the prior the other peers get)
//   mavloc-colmap-export model --db TILE --ids IDS --out MODEL_DIR
//     IDS: "image_id|name|camera_id" rows of COLMAP's database (sqlite3 output);
//     writes cameras.txt, images.txt (the cutouts' KNOWN poses as
//     cam_from_world, relative to the tile origin), empty points3D.txt, for
//     `colmap point_triangulator`.
//   mavloc-colmap-export dense --db TILE --work WORKDIR --ids IDS --keypoints KPTS --out MODEL_DIR
//     The fairer variant (docs/peers.md): instead of triangulating, every
//     keypoint COLMAP extracted on a cutout gets the 3D point of the
//     cutout's coordinate map at its pixel, as mavloc's tile does. KPTS:
//     "image_id|rows|cols|HEX" rows (sqlite3: SELECT image_id, rows, cols,
//     hex(data) FROM keypoints; float32 x, y (COLMAP pixels) + affine shape).
//     Writes the same three files with the points and their 1-image tracks.
//   mavloc-colmap-export poses --db TILE --flight FLIGHT_DIR --model TXT_DIR --out poses.csv
//                              [--ms-per-frame X]
//     The frames COLMAP registered (TXT_DIR/images.txt, names query/<frame_id>.png)
//     back to world poses; every frame gets a row: ok, no_match (not
//     registered) or no_candidates (no GPS fix, so no pairs). inliers = the
//     frame's observations with a 3D point; COLMAP reports no covariance
//     (zero); ms = the given registration time per frame.
//
// Exit status: 0 done, 1 bad input, 2 bad command line.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "builder/coordinate_map.h"
#include "builder/pipeline.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/tile_reader.h"
#include "tools/peers/seed_peers.h"

namespace fs = std::filesystem;
using mavloc::InputError;

namespace {

void Usage() {
  std::fprintf(stderr,
               "usage: mavloc-colmap-export prepare --db TILE --work WORKDIR --flight FLIGHT_DIR --out CDIR\n"
               "                                   [--db-radius-m 30] [--pairs-per-frame 16]\n"
               "       mavloc-colmap-export model --db TILE --ids IDS --out MODEL_DIR\n"
               "       mavloc-colmap-export dense --db TILE --work WORKDIR --ids IDS --keypoints KPTS --out MODEL_DIR\n"
               "       mavloc-colmap-export poses --db TILE --flight FLIGHT_DIR --model TXT_DIR --out poses.csv\n"
               "                                  [--ms-per-frame X]\n");
}

struct Args {
  std::string command, tile, work, flight, out, ids, model, keypoints;
  double db_radius_m = 30;
  int pairs_per_frame = 16;
  double ms_per_frame = 0;
};

std::string DbName(std::string_view cutout_id) { return "db/" + std::string(cutout_id) + ".png"; }
std::string QueryName(long long frame_id) { return "query/" + std::to_string(frame_id) + ".png"; }

void WriteLines(const std::string& path, const std::vector<std::string>& lines) {
  std::string text;
  for (const std::string& l : lines) text += l + "\n";
  mavloc::WriteFileAtomic(path, text);
}

void Prepare(const Args& a) {
  const auto tile = mavloc::TileReader::Open(a.tile);
  const mavloc::Geodesy geodesy{std::string(tile->crs())};
  const fs::path out(a.out);
  fs::create_directories(out / "images" / "db");
  fs::create_directories(out / "images" / "query");

  // Database images: the regular cutouts, linked in place.
  const std::vector<size_t> regular = mavloc::seed::RegularCutouts(*tile);
  if (regular.empty()) throw InputError(a.tile, "the tile has no regular cutouts");
  std::vector<std::string> db_list;
  const mavloc::TileCutoutView first = tile->cutout(regular.front());
  for (size_t i : regular) {
    const mavloc::TileCutoutView c = tile->cutout(i);
    if (c.width != first.width || c.height != first.height || c.fx != first.fx || c.fy != first.fy ||
        c.cx != first.cx || c.cy != first.cy)
      throw InputError(a.tile, "cutout " + std::string(c.id) + " has other intrinsics than " +
                                   std::string(first.id) + ": one COLMAP camera per intrinsics is not supported");
    const fs::path src = fs::absolute(
        mavloc::CutoutImagePath(a.work, std::string(tile->panorama(c.panorama).id), std::string(c.id)));
    if (!fs::exists(src)) throw InputError(src.string(), "missing cutout image (is --work the tile's work directory?)");
    const fs::path dst = out / "images" / DbName(c.id);
    std::error_code ec;
    fs::remove(dst, ec);
    fs::create_symlink(src, dst);
    db_list.push_back(DbName(c.id));
  }
  mavloc::PinholeCamera db_camera;
  db_camera.width = static_cast<int>(first.width);
  db_camera.height = static_cast<int>(first.height);
  db_camera.fx = first.fx;
  db_camera.fy = first.fy;
  db_camera.cx = first.cx;
  db_camera.cy = first.cy;
  WriteLines((out / "db_list.txt").string(), db_list);
  WriteLines((out / "db_camera.txt").string(),
             {mavloc::seed::ColmapCameraParams(mavloc::seed::ColmapCameraFromPinhole(1, db_camera))});

  // Database pairs: cutouts of panoramas within db_radius_m of each other.
  std::vector<std::string> db_pairs;
  for (size_t x = 0; x < regular.size(); ++x)
    for (size_t y = x + 1; y < regular.size(); ++y) {
      const mavloc::Vec3 d = tile->cutout_position_rel(regular[x]) - tile->cutout_position_rel(regular[y]);
      if (std::hypot(d.x(), d.y()) <= a.db_radius_m)
        db_pairs.push_back(DbName(tile->cutout(regular[x]).id) + " " + DbName(tile->cutout(regular[y]).id));
    }
  WriteLines((out / "db_pairs.txt").string(), db_pairs);

  // Query images, undistorted, and their pairs by GPS.
  const fs::path flight(a.flight);
  const std::vector<mavloc::FrameRecord> frames = mavloc::ReadFrames((flight / "frames.csv").string());
  const mavloc::CameraInfo camera = mavloc::ReadCameraYaml((flight / "camera.yaml").string());
  const mavloc::PinholeCamera undistorted = camera.camera.Undistorted();
  cv::Mat map_x, map_y;
  camera.camera.UndistortionMaps(undistorted, &map_x, &map_y);
  std::vector<std::string> query_list, query_pairs;
  int bad = 0;
  for (const mavloc::FrameRecord& f : frames) {
    const std::string path = (flight / "images" / f.image).string();
    const cv::Mat raw = cv::imread(path, cv::IMREAD_COLOR);
    if (raw.empty() || raw.cols != undistorted.width || raw.rows != undistorted.height) {
      std::fprintf(stderr, "mavloc-colmap-export: %s: unreadable or not %dx%d, left out\n", path.c_str(),
                   undistorted.width, undistorted.height);
      ++bad;
      continue;
    }
    cv::Mat image;
    cv::remap(raw, image, map_x, map_y, cv::INTER_LINEAR);
    const std::string name = QueryName(f.frame_id);
    if (!cv::imwrite((out / "images" / name).string(), image)) throw InputError((out / "images" / name).string(), "cannot write");
    query_list.push_back(name);
    if (!f.gps_lat_deg || !f.gps_lon_deg) continue;
    const mavloc::Vec3 gps = geodesy.WorldFromWgs84(*f.gps_lat_deg, *f.gps_lon_deg, f.gps_height_m.value_or(0));
    if (!gps.allFinite()) continue;
    for (size_t c : mavloc::seed::NearestRegularCutouts(*tile, gps.x(), gps.y(), a.pairs_per_frame))
      query_pairs.push_back(name + " " + DbName(tile->cutout(c).id));
  }
  WriteLines((out / "query_list.txt").string(), query_list);
  WriteLines((out / "query_camera.txt").string(),
             {mavloc::seed::ColmapCameraParams(mavloc::seed::ColmapCameraFromPinhole(2, undistorted))});
  WriteLines((out / "query_pairs.txt").string(), query_pairs);
  std::fprintf(stderr,
               "mavloc-colmap-export: %zu database images, %zu database pairs, %zu query frames (%d left out), "
               "%zu query pairs in %s\n",
               db_list.size(), db_pairs.size(), query_list.size(), bad, query_pairs.size(), a.out.c_str());
}

void Model(const Args& a) {
  const auto tile = mavloc::TileReader::Open(a.tile);
  std::map<std::string, size_t> cutout_by_name;
  for (size_t i : mavloc::seed::RegularCutouts(*tile)) cutout_by_name[DbName(tile->cutout(i).id)] = i;
  std::ifstream in(a.ids);
  if (!in) throw InputError(a.ids, "cannot open the image id list");
  std::vector<mavloc::seed::ColmapImage> images;
  std::map<int, mavloc::seed::ColmapCamera> cameras;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty()) continue;
    std::replace(line.begin(), line.end(), '|', ' ');
    std::istringstream s(line);
    int image_id = 0, camera_id = 0;
    std::string name;
    if (!(s >> image_id >> name >> camera_id)) throw InputError(a.ids, line_no, 0, "expected image_id|name|camera_id");
    const auto it = cutout_by_name.find(name);
    if (it == cutout_by_name.end()) continue;  // a query frame or a foreign image: not in the model
    const mavloc::TileCutoutView c = tile->cutout(it->second);
    mavloc::PinholeCamera pin;
    pin.width = static_cast<int>(c.width);
    pin.height = static_cast<int>(c.height);
    pin.fx = c.fx;
    pin.fy = c.fy;
    pin.cx = c.cx;
    pin.cy = c.cy;
    cameras[camera_id] = mavloc::seed::ColmapCameraFromPinhole(camera_id, pin);
    images.push_back(mavloc::seed::ColmapImageFromPose(image_id, camera_id, name, c.world_from_cam, tile->origin()));
  }
  if (images.empty()) throw InputError(a.ids, "no row names a regular cutout of the tile (db/<cutout>.png)");
  fs::create_directories(a.out);
  std::vector<mavloc::seed::ColmapCamera> camera_list;
  for (const auto& [id, cam] : cameras) camera_list.push_back(cam);
  mavloc::seed::WriteColmapCameras((fs::path(a.out) / "cameras.txt").string(), camera_list);
  mavloc::seed::WriteColmapImages((fs::path(a.out) / "images.txt").string(), images);
  mavloc::seed::WriteEmptyColmapPoints((fs::path(a.out) / "points3D.txt").string());
  std::fprintf(stderr, "mavloc-colmap-export: model of %zu cutouts with known poses in %s\n", images.size(),
               a.out.c_str());
}

void Dense(const Args& a) {
  const auto tile = mavloc::TileReader::Open(a.tile);
  const mavloc::Vec3 origin = tile->origin();
  std::map<std::string, size_t> cutout_by_name;
  for (size_t i : mavloc::seed::RegularCutouts(*tile)) cutout_by_name[DbName(tile->cutout(i).id)] = i;
  // image id -> (name, camera id)
  std::map<int, std::pair<std::string, int>> id_rows;
  {
    std::ifstream in(a.ids);
    if (!in) throw InputError(a.ids, "cannot open the image id list");
    std::string line;
    int line_no = 0;
    while (std::getline(in, line)) {
      ++line_no;
      if (line.empty()) continue;
      std::replace(line.begin(), line.end(), '|', ' ');
      std::istringstream s(line);
      int image_id = 0, camera_id = 0;
      std::string name;
      if (!(s >> image_id >> name >> camera_id)) throw InputError(a.ids, line_no, 0, "expected image_id|name|camera_id");
      if (cutout_by_name.count(name)) id_rows[image_id] = {name, camera_id};
    }
  }
  std::ifstream in(a.keypoints);
  if (!in) throw InputError(a.keypoints, "cannot open the keypoint list");
  std::string images_text, points_text;
  std::map<int, mavloc::seed::ColmapCamera> cameras;
  long long next_point = 1, num_images = 0;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty()) continue;
    std::replace(line.begin(), line.end(), '|', ' ');
    std::istringstream s(line);
    int image_id = 0, rows = 0, cols = 0;
    std::string hex;
    if (!(s >> image_id >> rows >> cols)) throw InputError(a.keypoints, line_no, 0, "expected image_id|rows|cols|hex");
    s >> hex;  // empty for an image without keypoints
    const auto it = id_rows.find(image_id);
    if (it == id_rows.end()) continue;  // a query frame
    const std::vector<float> kp = mavloc::seed::FloatsFromHexBlob(hex, a.keypoints, line_no);
    if (cols < 2 || kp.size() != static_cast<size_t>(rows) * cols)
      throw InputError(a.keypoints, line_no, 0, "blob size does not match rows x cols");
    const mavloc::TileCutoutView c = tile->cutout(cutout_by_name.at(it->second.first));
    const mavloc::CoordinateMap map = mavloc::ReadCoordinateMapExr(
        mavloc::CoordinateMapPath(a.work, std::string(tile->panorama(c.panorama).id), std::string(c.id)));
    mavloc::PinholeCamera pin;
    pin.width = static_cast<int>(c.width);
    pin.height = static_cast<int>(c.height);
    pin.fx = c.fx;
    pin.fy = c.fy;
    pin.cx = c.cx;
    pin.cy = c.cy;
    cameras[it->second.second] = mavloc::seed::ColmapCameraFromPinhole(it->second.second, pin);
    const mavloc::seed::ColmapImage im =
        mavloc::seed::ColmapImageFromPose(image_id, it->second.second, it->second.first, c.world_from_cam, origin);
    std::vector<mavloc::seed::ColmapImage> one{im};
    char buf[256];
    std::string points2d;
    for (int k = 0; k < rows; ++k) {
      const float x = kp[k * cols], y = kp[k * cols + 1];  // COLMAP pixels
      mavloc::Vec3 X;
      long long id = -1;
      if (mavloc::seed::WorldPointAtPixel(map, cv::Point2f(x - 0.5f, y - 0.5f), &X)) {
        id = next_point++;
        X -= origin;
        std::snprintf(buf, sizeof buf, "%lld %.6f %.6f %.6f 128 128 128 0 %d %d\n", id, X.x(), X.y(), X.z(), image_id, k);
        points_text += buf;
      }
      std::snprintf(buf, sizeof buf, "%s%.6f %.6f %lld", k ? " " : "", x, y, id);
      points2d += buf;
    }
    const mavloc::Quat& q = im.cam_from_world;
    std::snprintf(buf, sizeof buf, "%d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %d ", image_id, q.w(), q.x(), q.y(), q.z(),
                  im.t_cam_from_world.x(), im.t_cam_from_world.y(), im.t_cam_from_world.z(), it->second.second);
    images_text += buf + it->second.first + "\n" + points2d + "\n";
    ++num_images;
  }
  if (num_images == 0) throw InputError(a.keypoints, "no keypoints of a regular cutout of the tile");
  fs::create_directories(a.out);
  std::vector<mavloc::seed::ColmapCamera> camera_list;
  for (const auto& [id, cam] : cameras) camera_list.push_back(cam);
  mavloc::seed::WriteColmapCameras((fs::path(a.out) / "cameras.txt").string(), camera_list);
  mavloc::WriteFileAtomic((fs::path(a.out) / "images.txt").string(),
                          "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME / POINTS2D[] as (X, Y, POINT3D_ID)\n" +
                              images_text);
  mavloc::WriteFileAtomic((fs::path(a.out) / "points3D.txt").string(),
                          "# POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n" + points_text);
  std::fprintf(stderr, "mavloc-colmap-export: dense model of %lld cutouts, %lld points from the coordinate maps in %s\n",
               num_images, next_point - 1, a.out.c_str());
}

void Poses(const Args& a) {
  const auto tile = mavloc::TileReader::Open(a.tile);
  const mavloc::Geodesy geodesy{std::string(tile->crs())};
  const fs::path flight(a.flight);
  const std::vector<mavloc::FrameRecord> frames = mavloc::ReadFrames((flight / "frames.csv").string());
  const mavloc::CameraInfo camera = mavloc::ReadCameraYaml((flight / "camera.yaml").string());
  std::map<std::string, mavloc::seed::ColmapImage> registered;
  for (const auto& im : mavloc::seed::ReadColmapImages((fs::path(a.model) / "images.txt").string()))
    registered[im.name] = im;
  std::vector<mavloc::PoseRecord> rows;
  int ok = 0;
  for (const mavloc::FrameRecord& f : frames) {
    mavloc::PoseRecord r;
    r.frame_id = f.frame_id;
    r.t_s = f.t_s;
    r.ms = a.ms_per_frame;
    const auto it = registered.find(QueryName(f.frame_id));
    if (it != registered.end()) {
      mavloc::seed::SetPose(mavloc::seed::PoseFromColmapImage(it->second, tile->origin()), geodesy,
                            camera.body_from_cam, &r);
      r.status = mavloc::PoseStatus::kOk;
      r.source = mavloc::PoseSource::kGlobal;
      r.inliers = it->second.num_points3d;
      ++ok;
    } else {
      r.status = (f.gps_lat_deg && f.gps_lon_deg) ? mavloc::PoseStatus::kNoMatch : mavloc::PoseStatus::kNoCandidates;
    }
    rows.push_back(r);
  }
  mavloc::WritePoses(a.out, rows);
  std::fprintf(stderr, "mavloc-colmap-export: %d of %zu frames registered, wrote %s\n", ok, frames.size(),
               a.out.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  if (argc < 2 || std::string(argv[1]) == "-h" || std::string(argv[1]) == "--help") {
    Usage();
    return argc < 2 ? 2 : 0;
  }
  a.command = argv[1];
  for (int i = 2; i < argc; ++i) {
    const std::string k = argv[i];
    if (i + 1 >= argc) {
      std::fprintf(stderr, "mavloc-colmap-export: %s needs a value\n", k.c_str());
      return 2;
    }
    const std::string v = argv[++i];
    if (k == "--db") a.tile = v;
    else if (k == "--work") a.work = v;
    else if (k == "--flight") a.flight = v;
    else if (k == "--out") a.out = v;
    else if (k == "--ids") a.ids = v;
    else if (k == "--model") a.model = v;
    else if (k == "--keypoints") a.keypoints = v;
    else if (k == "--db-radius-m") a.db_radius_m = std::atof(v.c_str());
    else if (k == "--pairs-per-frame") a.pairs_per_frame = std::atoi(v.c_str());
    else if (k == "--ms-per-frame") a.ms_per_frame = std::atof(v.c_str());
    else {
      std::fprintf(stderr, "mavloc-colmap-export: unknown argument '%s'\n", k.c_str());
      Usage();
      return 2;
    }
  }
  const bool ok = (a.command == "prepare" && !a.tile.empty() && !a.work.empty() && !a.flight.empty() && !a.out.empty()) ||
                  (a.command == "model" && !a.tile.empty() && !a.ids.empty() && !a.out.empty()) ||
                  (a.command == "dense" && !a.tile.empty() && !a.work.empty() && !a.ids.empty() &&
                   !a.keypoints.empty() && !a.out.empty()) ||
                  (a.command == "poses" && !a.tile.empty() && !a.flight.empty() && !a.model.empty() && !a.out.empty());
  if (!ok) {
    std::fprintf(stderr, "mavloc-colmap-export: missing or unknown arguments for '%s'\n", a.command.c_str());
    Usage();
    return 2;
  }
  try {
    if (a.command == "prepare") Prepare(a);
    else if (a.command == "model") Model(a);
    else if (a.command == "dense") Dense(a);
    else Poses(a);
    return 0;
  } catch (const InputError& e) {
    std::fprintf(stderr, "mavloc-colmap-export: %s\n", e.what());
    return 1;
  } catch (const fs::filesystem_error& e) {
    std::fprintf(stderr, "mavloc-colmap-export: %s\n", e.what());
    return 1;
  } catch (const cv::Exception& e) {
    std::fprintf(stderr, "mavloc-colmap-export: OpenCV: %s\n", e.what());
    return 1;
  }
}
