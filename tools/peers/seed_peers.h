// Shared pieces of the two peers mavloc is benchmarked against (issue 6,
// docs/peers.md):
//  - the seed's pipeline on stock OpenCV (mavloc-seed-baseline): candidate
//    cutouts nearest to the GPS fix, the 2D-3D lookup in a cutout's
//    coordinate map;
//  - COLMAP (tools/colmap_peer.sh + mavloc-colmap-export): the text model
//    of the cutouts' known poses and the way back from COLMAP's registered
//    images to world poses.
//
// COLMAP conventions (colmap.github.io/format.html, "Output format"):
// images.txt holds q and t of cam_from_world (X_cam = R X_world + t, q =
// (qw, qx, qy, qz) Hamilton), the camera frame has OpenCV axes, and pixel
// coordinates put the centre of the top-left pixel at (0.5, 0.5), not at
// (0, 0) as OpenCV and docs/dataset.md do: a principal point moves by +0.5 px.
// COLMAP computes in double, but its triangulation and bundle adjustment are
// conditioned for coordinates near the scene (and some of its outputs are
// printed with few digits), so the model is expressed relative to the tile
// origin (E ~ 683000 m otherwise).
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "builder/coordinate_map.h"
#include "common/camera.h"
#include "common/dataset_io.h"
#include "common/geodesy.h"
#include "common/rotation.h"
#include "common/tile_reader.h"

namespace mavloc::seed {

// A regular (panorama) cutout "<pano>_yYYY_pPP" as opposed to the builder's
// air views "<pano>_aYYY_hHH.H" (builder/air_views.h): the seed matched
// against panorama cutouts only.
bool IsRegularCutoutId(std::string_view cutout_id, std::string_view pano_id);
// The tile's regular cutouts, in tile order.
std::vector<size_t> RegularCutouts(const TileReader& tile);

// The k regular cutouts whose camera centres are horizontally nearest to
// (e, n) (absolute world coordinates), nearest first; ties (the cutouts of
// one panorama share its centre) keep tile order. Fewer if the tile has fewer.
std::vector<size_t> NearestRegularCutouts(const TileReader& tile, double e, double n, size_t k);

// The absolute world point a cutout pixel sees, looked up at the nearest
// pixel of the coordinate map (OpenCV pixel centres: (0, 0) is the centre of
// the top-left pixel). False outside the map or where it has no point (sky,
// beyond the model). No interpolation: across a depth edge an interpolated
// point would lie in the air between two surfaces.
bool WorldPointAtPixel(const CoordinateMap& map, const cv::Point2f& pixel, Vec3* world_point);

// Fills the pose fields of a poses.csv row (has_pose, world_from_cam, lat,
// lon, body yaw) from an absolute camera pose.
void SetPose(const Pose& world_from_cam, const Geodesy& geodesy, const Mat3& body_from_cam, PoseRecord* record);

// ---- COLMAP text model -----------------------------------------------------

struct ColmapCamera {
  int camera_id = 1;
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;  // COLMAP pixels: cx = OpenCV cx + 0.5
};
// The PINHOLE camera of an undistorted OpenCV pinhole (distortion ignored:
// callers pass undistorted cameras).
ColmapCamera ColmapCameraFromPinhole(int camera_id, const PinholeCamera& camera);
// "fx,fy,cx,cy", as --ImageReader.camera_params takes it (COLMAP pixels).
std::string ColmapCameraParams(const ColmapCamera& camera);

struct ColmapImage {
  int image_id = 0;
  Quat cam_from_world = Quat::Identity();  // rotation, world = tile-origin-relative frame
  Vec3 t_cam_from_world = Vec3::Zero();    // metres
  int camera_id = 1;
  std::string name;                        // relative to COLMAP's --image_path
  int num_points3d = 0;                    // observations with a 3D point (read only)
};

// An absolute world_from_cam pose as a COLMAP image in the frame shifted by
// `origin` (world = origin + colmap world).
ColmapImage ColmapImageFromPose(int image_id, int camera_id, const std::string& name, const Pose& world_from_cam,
                                const Vec3& origin);
// The inverse: the absolute world_from_cam pose of a COLMAP image.
Pose PoseFromColmapImage(const ColmapImage& image, const Vec3& origin);

// Writers (atomic; throw InputError on I/O failure). points3D.txt is written
// with a header and no points.
void WriteColmapCameras(const std::string& path, const std::vector<ColmapCamera>& cameras);
void WriteColmapImages(const std::string& path, const std::vector<ColmapImage>& images);
void WriteEmptyColmapPoints(const std::string& path);
// The float32 values of a little-endian blob as sqlite3's hex() prints it
// (COLMAP's keypoints table). Throws InputError(path, line) on a length that
// is not a multiple of 8 hex digits or a non-hex character.
std::vector<float> FloatsFromHexBlob(const std::string& hex, const std::string& path, int line);

// Reads images.txt (model_converter --output_type TXT). Throws InputError
// naming the file and line on a malformed row.
std::vector<ColmapImage> ReadColmapImages(const std::string& path);

}  // namespace mavloc::seed
