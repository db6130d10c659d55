// The per-frame pipeline of mavloc-localize, in two halves so that the two
// threads of runtime/pipeline.h can overlap them:
//
//   FrontEnd  (capture thread): raw frame -> undistort (maps precomputed at
//             start-up) -> features, into a PreparedFrame.
//   Localizer (solver thread):  PreparedFrame -> candidates (last pose, else
//             GPS fix, else the tile's global index) -> matching ->
//             verification (repetitive facades) -> 2D-3D -> LO-RANSAC
//             P3P/EPnP + LM (common/absolute_pose.h) -> covariance (Monte
//             Carlo and analytic) -> plausibility -> PoseRecord.
//
// Every buffer of the Localizer is allocated in its constructor from the
// profile's maxima; Solve() does no heap allocation in steady state
// (tests/runtime_test.cpp counts). Solve() never throws: a frame without a
// pose gets a status of docs/dataset.md that says why.
//
// Deadlines: every stage checks the frame's deadline and ends with its best
// so far (the matcher keeps the cutouts it finished, RANSAC its best model,
// the Monte Carlo covariance the subsets it drew). A frame whose deadline
// passes before a pose exists is over_budget; a pose found in time but whose
// covariance stage is cut short still gets the analytic covariance.
//
// Determinism: the only state carried between frames is the last pose (the
// prior); the RNG of a frame is derived from (profile.seed, frame_id), so a
// frame's result depends on its input and the previous results only, never
// on thread timing, unless a deadline is actually hit.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/absolute_pose.h"
#include "common/dataset_io.h"
#include "common/features/features.h"
#include "common/geo_transform.h"
#include "common/tile_reader.h"
#include "runtime/budget.h"
#include "runtime/frame_source.h"
#include "runtime/matcher.h"
#include "runtime/profile.h"
#include "runtime/verification.h"
#include "runtime/vertical.h"

namespace mavloc {

// What the front end hands to the solver: metadata, features in undistorted
// pixels, and why the frame is unusable if it is. Allocated once per ring
// slot (capacity = profile.max_keypoints).
struct PreparedFrame {
  explicit PreparedFrame(int max_keypoints) : features(max_keypoints) { message.reserve(512); }

  long long frame_id = 0;
  double t_s = 0;
  std::optional<double> gps_lat_deg, gps_lon_deg, gps_height_m, mag_yaw_deg, agl_m;
  bool bad = false;          // bad_frame: message says why
  bool over_budget = false;  // the deadline passed before the features were done
  std::string message;
  SteadyClock::time_point captured{};  // deadline origin
  Deadline deadline;
  SteadyClock::time_point prepared{};  // when the front end finished it
  StageTimes times;                   // capture, undistort, features
  FeatureSet features;                // keypoints in pixels of FrontEnd::undistorted()
  EdgeSamples vertical_edges;         // for the vanishing-point tilt (runtime/vertical.h)
};

// The tile's descriptors decide the query features (one kind on both sides).
// Throws InputError(tile path) if the tile holds no features or a kind the
// runtime does not extract.
FeatureType QueryFeatureTypeForTile(const TileReader& tile);
// The extractor settings of the tile (type and Tile.feature_preprocessing);
// FrontEnd takes the keypoint budget and FAST threshold from the profile.
FeatureOptions QueryFeatureOptionsForTile(const TileReader& tile);

// The frame's GPS fix in world coordinates (E, N, U) through the tile's
// WGS84 transform: kNone if the frame has none, kOutsideTile if it lies
// outside the extent the transform holds over (*world untouched then). The
// height is GPS's own (often 10 m off), or the transform's default height.
enum class GpsFix : uint8_t { kNone, kInTile, kOutsideTile };
GpsFix GpsFixInWorld(const TileGeoTransform& transform, const PreparedFrame& frame, Vec3* world);

// Whether a fix's (E, N, U m, yaw deg) covariance is certain enough to be
// `ok`: its largest position axis (any direction, not only E, N or U) at
// most max_position_sigma_m, its yaw at most max_yaw_sigma_deg (1 sigma).
// False for a non-finite covariance.
bool FixCovarianceWithinLimits(const Eigen::Matrix4d& enu_yaw_covariance, double max_position_sigma_m,
                               double max_yaw_sigma_deg);

class FrontEnd {
 public:
  // Throws InputError if the profile or camera is unusable.
  // tile_features: QueryFeatureOptionsForTile (or FeatureOptions{} for a
  // plain ORB front end).
  FrontEnd(const CameraInfo& camera, const RuntimeProfile& profile, const FeatureOptions& tile_features);
  ~FrontEnd();

  // read: what the source returned for `frame`. Fills *out; never throws. A
  // frame whose size differs from camera.yaml is bad_frame (message names both).
  void Prepare(FrameRead read, const Frame& frame, PreparedFrame* out);

  // The undistorted pinhole the features are in (same K, no distortion).
  const PinholeCamera& undistorted() const { return undistorted_; }

 private:
  CameraInfo camera_;
  PinholeCamera undistorted_;
  double budget_ms_;
  std::unique_ptr<RemapTable> undistort_;  // raw -> undistorted pixels (none without distortion)
  cv::Mat mask_;         // valid (non-border) pixels of the undistorted image
  cv::Mat undistorted_image_;
  std::unique_ptr<FeatureExtractor> extractor_;
  std::unique_ptr<VerticalEdgeSampler> vertical_;  // with tracking, for tracker_vertical, vo_vertical, fix_tilt_sigma_deg
};

// Where the candidates of a frame came from. kGpsOutsideTile: the frame's
// GPS fix lies outside the tile, which then has nothing to match
// (no_candidates, without a global search that could only find a
// look-alike).
enum class PriorKind : uint8_t { kNone, kLastPose, kGps, kGlobal, kGpsOutsideTile };
const char* PriorKindName(PriorKind kind);

// Diagnostics of the last Solve(), for logs and tests.
struct SolveInfo {
  PriorKind prior = PriorKind::kNone;
  int candidates = 0;
  int matches = 0;      // descriptor matches over all candidates
  int verified = 0;     // after verification, pooled into the RANSAC
  int inliers = 0;
  RansacTermination termination = RansacTermination::kDegenerate;
  bool deadline_hit = false;
  bool monte_carlo_valid = false;
  bool analytic_valid = false;
  bool reported_monte_carlo = false;  // which covariance poses.csv got
  double distance_to_cutout_m = 0;
  int second_inliers = 0;           // the ambiguity test's second pose (0: none)
  double second_separation_m = 0;   // its distance from the first
  bool ambiguous = false;
};

class Localizer {
 public:
  // The tile must outlive the Localizer. Throws InputError if the tile's CRS
  // or features cannot be used, or the profile fails Check().
  Localizer(const TileReader& tile, const CameraInfo& camera, const RuntimeProfile& profile);
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  // Solves one frame into *out (whose `cutout` string should have been
  // prepared with PrepareRecord, so that assigning an id never allocates).
  // Adds its stage times to *times. Never throws.
  void Solve(const PreparedFrame& frame, PoseRecord* out, StageTimes* times);

  // Reserves the record's strings (call once per record, at start-up).
  static void PrepareRecord(PoseRecord* record);
  // Forgets the last pose (the next frame starts from GPS or global search).
  void ResetPrior() { has_prior_ = false; }
  // Replaces the last pose as the next frame's prior (the tracker's fused
  // pose at t_s: better than the last fix, which the tracker may have
  // rejected as a look-alike, and there on frames without a fix).
  void SetPrior(const Pose& world_from_cam, double t_s);

  const SolveInfo& last_info() const { return info_; }
  const PinholeCamera& undistorted() const { return undistorted_; }
  const TileGeoTransform& geo_transform() const { return tile_.geo_transform(); }

 private:
  // The stages of Solve, in order. Each reads and writes the per-frame
  // buffers below and info_; none allocates.
  void BeginFrame(const PreparedFrame& frame, PoseRecord* out);
  // Candidates: the last pose, else the GPS fix, else the global index.
  int SelectCandidates(const PreparedFrame& frame, Deadline deadline);
  // Descriptor matches against every candidate, grouped by candidate (matches_).
  int MatchCandidates(const PreparedFrame& frame, int num_candidates, Deadline deadline);
  // Verification of each candidate's group (keep_); returns the candidate
  // with most verified matches (-1: none).
  int VerifyCandidates(const PreparedFrame& frame, int num_matches, Deadline deadline);
  // The kept matches as normalised 2D - tile 3D pairs (x_norm_, X_rel_, ...).
  int CollectCorrespondences(const PreparedFrame& frame, int num_matches, int best_group);
  // The cutout of the candidate with most inliers.
  uint32_t MostSupportedCandidate(int n, int num_candidates);
  // The reported (E, N, U, yaw) covariance; false if there is none.
  bool EstimateCovariance(const AbsolutePoseResult& pr, Deadline deadline, uint64_t& rng, Eigen::Matrix4d* covariance);
  // Repetitive facades: a second pose in the first one's outliers (info_.ambiguous).
  void CheckAmbiguity(int n, int num_inliers, const Pose& pose, Deadline deadline, uint64_t& rng);
  // ok, implausible or uncertain; *lat_lon_h is the pose in WGS84 when ok.
  PoseStatus Plausibility(const PreparedFrame& frame, const Pose& pose, const TileCutoutView& cutout, int n,
                          bool have_covariance, const Eigen::Matrix4d& covariance, Vec3* lat_lon_h);
  bool SeesInliersFromBehind(const Pose& pose, const Vec3& cutout_camera, int n) const;
  void Finish(const PreparedFrame& frame, PoseStatus status, PoseRecord* out);
  // over_budget if a deadline cut a stage short, else status.
  PoseStatus OverBudgetOr(PoseStatus status) const;

  // heading_deg: yaw of the drone camera's optical axis (NaN: unknown);
  // cutouts looking more than candidate_max_heading_diff_deg away are skipped.
  // Ranked by distance plus heading and height penalties (profile.h); the
  // height is absolute (height_u_m) or above ground (height_agl_m), NaN: unknown.
  int CandidatesNear(double e, double n, double radius_m, double heading_deg, double height_u_m,
                     double height_agl_m);
  int CandidatesGlobal(const PreparedFrame& frame, Deadline deadline);
  int WordOf(const uint8_t* descriptor) const;

  const TileReader& tile_;
  RuntimeProfile profile_;
  CameraInfo camera_;
  PinholeCamera undistorted_;
  Matcher matcher_;
  Verifier verifier_;
  AbsolutePoseEstimator estimator_;
  AbsolutePoseOptions pose_options_;
  MonteCarloCovarianceOptions mc_options_;
  int descriptor_bits_bytes_ = 32;  // bytes compared per descriptor
  bool global_index_usable_ = false;

  // Prior.
  bool has_prior_ = false;
  GpsFix gps_fix_ = GpsFix::kNone;      // this frame's GPS fix (candidates, plausibility)
  Vec3 gps_world_ = Vec3::Zero();
  Vec3 prior_position_ = Vec3::Zero();  // absolute
  double prior_t_s_ = 0;
  double prior_heading_deg_ = 0;         // optical-axis yaw of the last pose
  double mount_yaw_offset_deg_ = 0;      // optical-axis yaw minus body yaw (camera mounting)

  // Per-frame buffers, sized at construction.
  std::vector<uint32_t> near_;                        // spatial index output (num_cutouts)
  std::vector<std::pair<double, uint32_t>> ranked_;   // (key, cutout) for sorting (num_cutouts)
  std::vector<uint32_t> candidates_;                  // max_candidates
  std::vector<DescriptorSpan> spans_;                 // max_candidates
  std::vector<float> span_xy_;                        // max_candidates * max_db_features_per_cutout * 2
  std::vector<DescriptorMatch> matches_;              // max_matches
  std::vector<PointMatch> point_matches_;             // max_matches
  std::vector<uint8_t> keep_;                         // max_matches
  std::vector<Vec2> x_norm_;                          // max_matches
  std::vector<Vec3> X_rel_;                           // max_matches, relative to the tile origin
  std::vector<float> scores_;                         // max_matches
  std::vector<int32_t> corr_cutout_;                  // max_matches: candidate slot of each
  std::vector<uint8_t> inlier_mask_;                  // max_matches
  std::vector<Vec2> x_rest_;                          // max_matches: the first pose's outliers (ambiguity test)
  std::vector<Vec3> X_rest_;                          // max_matches
  std::vector<float> scores_rest_;                    // max_matches
  std::vector<uint8_t> inlier_mask_rest_;             // max_matches
  std::vector<int> inliers_per_candidate_;            // max_candidates
  // Global index scratch.
  std::vector<float> word_weight_;                    // num_words
  std::vector<uint32_t> touched_words_;               // max_keypoints
  std::vector<float> cutout_score_;                   // num_cutouts
  std::vector<uint32_t> touched_cutouts_;             // num_cutouts

  SolveInfo info_;
};

}  // namespace mavloc
