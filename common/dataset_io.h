// Readers and writers for the dataset layout of docs/dataset.md#dataset-layout:
// dataset.json, panoramas/index.csv, flights/<id>/camera.yaml and frames.csv,
// the ground truth tables and the runtime's poses.csv. Readers validate every field and
// throw InputError (file, line, column, problem); writers are atomic.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "common/camera.h"
#include "common/rotation.h"

namespace mavloc {

// ---- dataset.json ----------------------------------------------------------
struct DatasetInfo {
  std::string name;
  std::string crs = "EPSG:21781";  // "EPSG:21781" (LV03) or "EPSG:2056" (LV95)
  std::string description;
  std::string generator;
};
DatasetInfo ReadDatasetInfo(const std::string& path);
void WriteDatasetInfo(const std::string& path, const DatasetInfo& info);

// ---- panoramas/index.csv ---------------------------------------------------
struct PanoramaGeotag {
  std::string pano_id;
  double lat_deg = 0, lon_deg = 0;
  std::optional<double> height_m;
  YawPitchRoll orientation;
  std::optional<int> zoom;  // empty: a stitched <pano_id>.jpg
  std::string captured;     // ISO date or empty
};
std::vector<PanoramaGeotag> ReadPanoramaIndex(const std::string& path);
void WritePanoramaIndex(const std::string& path, const std::vector<PanoramaGeotag>& rows);
bool IsValidPanoId(const std::string& id);

// ---- flights/<id>/camera.yaml ----------------------------------------------
struct CameraInfo {
  PinholeCamera camera;
  Mat3 body_from_cam = BodyFromCamDefault();
};
CameraInfo ReadCameraYaml(const std::string& path);
void WriteCameraYaml(const std::string& path, const CameraInfo& info);

// ---- flights/<id>/frames.csv -----------------------------------------------
struct FrameRecord {
  long long frame_id = 0;
  double t_s = 0;
  std::string image;
  std::optional<double> gps_lat_deg, gps_lon_deg, gps_height_m;
  std::optional<double> mag_yaw_deg;
  std::optional<double> agl_m;
};
std::vector<FrameRecord> ReadFrames(const std::string& path);
void WriteFrames(const std::string& path, const std::vector<FrameRecord>& rows);

// ---- groundtruth/panoramas.csv ---------------------------------------------
struct PanoramaTruth {
  std::string pano_id;
  Pose world_from_pano;  // body frame of the panorama to world
};
std::vector<PanoramaTruth> ReadPanoramaTruth(const std::string& path);
void WritePanoramaTruth(const std::string& path, const std::vector<PanoramaTruth>& rows);

// ---- groundtruth/flights/<id>.csv ------------------------------------------
struct FrameTruth {
  long long frame_id = 0;
  double t_s = 0;
  Pose world_from_cam;       // authoritative
  YawPitchRoll body;         // the body's angles, redundant
};
std::vector<FrameTruth> ReadFrameTruth(const std::string& path);
void WriteFrameTruth(const std::string& path, const std::vector<FrameTruth>& rows);

// ---- groundtruth/changes.csv and groundtruth/changes/<flight id>.csv ------
// Written by a synthetic world whose city changed between its panoramas and
// its flights (mavloc-synth --changes): which buildings changed and how, and
// per frame how much of the image shows cadastral facades and changed
// surfaces (shares of the image, sampled on a grid of rays).
struct BuildingChangeTruth {
  int building_id = 0;
  std::string change;        // repainted | renovated | shop_front
  bool scaffolding = false;
};
std::vector<BuildingChangeTruth> ReadBuildingChanges(const std::string& path);
void WriteBuildingChanges(const std::string& path, const std::vector<BuildingChangeTruth>& rows);

struct FrameViewTruth {
  long long frame_id = 0;
  double facade_share = 0;   // [0, 1] of the image on building walls (cadastral surfaces)
  double changed_share = 0;  // [0, 1] of the image on changed walls and scaffolding
};
std::vector<FrameViewTruth> ReadFrameViews(const std::string& path);
void WriteFrameViews(const std::string& path, const std::vector<FrameViewTruth>& rows);

// ---- poses.csv (runtime output) --------------------------------------------
enum class PoseStatus { kOk, kNoCandidates, kNoMatch, kTooFewInliers, kImplausible, kUncertain, kOverBudget, kBadFrame };
enum class PoseSource { kNone, kGlobal, kTracked };
const char* ToString(PoseStatus s);
const char* ToString(PoseSource s);

struct PoseRecord {
  long long frame_id = 0;
  double t_s = 0;
  PoseStatus status = PoseStatus::kNoMatch;
  PoseSource source = PoseSource::kNone;
  bool has_pose = false;
  Pose world_from_cam;
  double lat_deg = 0, lon_deg = 0;
  double yaw_deg = 0;
  // Covariance of (E, N, U, yaw) in m^2, m*deg, deg^2.
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();
  int inliers = 0;
  std::string cutout;
  double ms = 0;
};
std::vector<PoseRecord> ReadPoses(const std::string& path);
// Header + rows, atomically.
void WritePoses(const std::string& path, const std::vector<PoseRecord>& rows);
// Header line and one row as text, for streaming writers (no trailing newline).
std::string PosesHeader();
std::string FormatPoseRow(const PoseRecord& r);
// Allocation-free variant for the runtime: writes into buffer, returns the
// length, or 0 if capacity is too small.
size_t FormatPoseRow(const PoseRecord& r, char* buffer, size_t capacity);

// Writes text to a file atomically (temp + rename); throws InputError.
void WriteFileAtomic(const std::string& path, const std::string& contents);

}  // namespace mavloc
