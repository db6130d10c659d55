// Monocular visual odometry between consecutive frames, on the features the
// front end already extracted (common/features/features.h), and the tracking stage
// of the runtime pipeline that feeds it, with the global fixes, into the
// filter of runtime/tracker.h.
//
// FrameOdometry, per frame: Hamming matching of this frame's descriptors
// against the previous frame's (runtime/matcher.h: mutual, ratio test,
// displacement limit), the five-point relative pose in LO-RANSAC
// (runtime/relative_pose.h), and one consistent VO unit along the frames:
// every inlier is triangulated, and the depths in the previous frame from
// the previous pair and from this pair (each with a unit baseline) give the
// ratio of the two step lengths (median over the points seen in all three
// frames), fused with a constant-speed prior (and gated by it). A planar scene (a facade filling the view) has two motions that
// fit every point: the one closer to the previous step's motion is taken
// (or, without one, the one with the smaller rotation: at the frame rate
// the drone turns little). Where that chain breaks (too few shared points, no parallax, a
// failed frame) the step length is carried over by constant speed and its
// uncertainty goes into the filter's scale noise.
//
// TrackingStage, per frame after Localizer::Solve: VO, Tracker::Predict, the
// global fix (if the Localizer gave one) and the magnetometer heading, then
// the frame's PoseRecord rewritten with the filter's pose and covariance
// (source tracked, or global where a fix was just applied).
//
// Allocation-free after construction (buffers sized from max_keypoints),
// deterministic (the RNG of a frame comes from (seed, frame_id)), deadline-
// aware (the RANSAC stops at the frame's deadline with its best model).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/camera.h"
#include "common/dataset_io.h"
#include "common/geo_transform.h"
#include "runtime/budget.h"
#include "common/features/features.h"
#include "runtime/matcher.h"
#include "runtime/profile.h"
#include "runtime/relative_pose.h"
#include "runtime/tracker.h"
#include "runtime/vertical.h"

namespace mavloc {

struct PreparedFrame;

struct OdometryOptions {
  RelativePoseOptions relative;     // focal_px is set from the camera
  MatcherKernel match_kernel = MatcherKernel::kBest;  // the profile's match_kernel
  float match_ratio = 0.8f;
  int match_max_distance_bits = 50;
  double max_flow_px = 350;         // matches moving farther between frames are dropped (a 30 deg/s turn at 2 Hz moves ~150 px)
  int min_matches = 20;             // fewer: no VO for this frame
  double max_frame_gap_s = 2.0;     // an older previous frame is not used
  int min_shared_points = 8;        // three-view step-length ratio needs this many
  double min_parallax_deg = 2.0;    // points triangulated from rays closer than this are not used for it
  double max_step_ratio = 4.0;      // ratios outside [1/r, r] break the chain
  double chain_break_relative_sigma = 0.3;  // step-length uncertainty when carried over
  double ratio_floor_sigma = 0.05;   // relative, added to the three-view ratio's own spread
  double speed_change_sigma = 0.2;   // relative speed change between consecutive steps (prior)
  // A step without a three-view scale (chain broken) whose five-point
  // RANSAC kept fewer than this share of the matches is not trusted at all
  // (the tracker predicts it by constant velocity and yaw rate): on
  // zurich's six flights such steps (6 of 290 tracked ones) were off by
  // 1.7 m median, against 0.1-0.2 m for the others.
  double min_unchained_inlier_ratio = 0.8;

  std::string Check() const;
};

// What the last Process() did, for logs and tests.
struct OdometryInfo {
  int matches = 0;
  int inliers = 0;
  int shared_points = 0;  // used for the step-length ratio
  bool chain_kept = false;
  double step_ratio = 1;  // this step's length / the previous step's
  bool ambiguous = false; // planar twin found (resolved by the prior motion)
  bool distrusted = false; // estimated, but not passed on (min_unchained_inlier_ratio)
  bool vertical_used = false; // both frames' vanishing points constrained the motion
  RelativePoseStatus status = RelativePoseStatus::kFailed;
};

class FrameOdometry {
 public:
  // undistorted: the pinhole of the features' pixels.
  FrameOdometry(int max_keypoints, const PinholeCamera& undistorted, const OdometryOptions& options);

  // The VO from the previous frame to this one (invalid for the first), then
  // this frame becomes the previous. Never allocates, never throws.
  // vertical (nullable): the world's up in the previous frame and this one
  // (RelativePoseEstimator::Estimate).
  VoIncrement Process(const FeatureSet& features, double t_s, SteadyTime deadline, uint64_t& rng,
                      const VerticalPair* vertical = nullptr);
  // Forgets the previous frame (the next Process() gives no VO).
  void Reset();

  const OdometryInfo& last_info() const { return info_; }

 private:
  OdometryOptions options_;
  PinholeCamera camera_;
  int capacity_;
  Matcher matcher_;
  RelativePoseEstimator estimator_;
  FeatureSet previous_;
  bool have_previous_ = false;
  bool previous_depths_valid_ = false;
  double previous_t_s_ = 0;
  double previous_step_vo_ = 1;      // length of the previous step in VO units
  double previous_step_dt_s_ = 0;
  // The previous step's motion: the prior that resolves planar ambiguities
  // (rotation only when the previous step had no translation).
  RelativeMotion previous_motion_;
  bool previous_motion_valid_ = false;
  double previous_translation_var_ = 0;  // trace of its unit-translation covariance
  std::vector<float> previous_xy_;      // keypoints of previous_, x0 y0 x1 y1 ...
  std::vector<float> previous_depth_;   // depth of previous_'s features in its frame, units of the previous step; NaN: none
  std::vector<float> current_depth_;
  std::vector<DescriptorMatch> matches_;
  std::vector<Vec2> x1_, x2_;
  std::vector<int32_t> match_query_, match_db_;
  std::vector<uint8_t> inlier_mask_;
  std::vector<float> ratios_;
  OdometryInfo info_;
};

// The frame's own vanishing point measures the camera's tilt without the
// tile: a fix whose up in camera axes lies farther from it than 3 sigma
// (2 dof: the vanishing point's sigma, the fix's yaw sigma as proxy for its
// tilt's, and fix_tilt_sigma_rad, a good fix's own tilt error) is a wrong
// pose however many inliers it has (small flight_00 frames 76-116: fixes
// 0.6-1.6 m and 4-11 deg off, all in tilt). fix_yaw_var_deg2: the fix's yaw
// variance (PoseRecord::covariance(3, 3)). True if they agree.
bool FixTiltAgreesWithVertical(const Pose& fix, double fix_yaw_var_deg2, const VerticalEstimate& vertical,
                               double fix_tilt_sigma_rad);

// The odometry options from the profile (runtime/profile_bindings.h and
// the derived settings).
OdometryOptions OdometryOptionsFromProfile(const RuntimeProfile& profile);

class TrackingStage {
 public:
  TrackingStage(const RuntimeProfile& profile, const CameraInfo& camera, const PinholeCamera& undistorted,
                const TileGeoTransform& geo_transform);

  // Visual odometry of the frame (stage kOdometry). Call before or after
  // Localizer::Solve, once per frame, in input order.
  void RunOdometry(const PreparedFrame& frame, StageTimes* times);
  // Fuses the frame's VO, its fix in *record (if status ok, source global)
  // and its magnetometer heading; rewrites *record once tracking (stage kTracking).
  // A bad frame keeps its bad_frame record: the filter only moves to its time.
  void Fuse(const PreparedFrame& frame, PoseRecord* record, StageTimes* times);

  const Tracker& tracker() const { return tracker_; }
  const OdometryInfo& odometry_info() const { return odometry_.last_info(); }
  FixDecision last_fix_decision() const { return last_decision_; }
  bool last_had_fix() const { return last_had_fix_; }
  // Profile tracker_prior: the pipeline hands the fused pose to the
  // Localizer as the next frame's prior while tracking.
  bool feeds_prior() const { return feeds_prior_; }
  // The last frame's vanishing-point tilt (profile tracker_vertical).
  const VerticalEstimate& last_vertical() const { return last_vertical_; }
  bool last_vertical_applied() const { return last_vertical_applied_; }
  // Fixes refused because their tilt disagrees with the frame's vanishing point.
  int tilt_rejections() const { return tilt_rejections_; }
  // Fixes offered to the tracker, by its decision.
  int fix_decisions(FixDecision decision) const { return fix_decisions_[static_cast<int>(decision)]; }
  // One line for the end of a run: what the tracker did with the fixes, the
  // VO steps and the vanishing points (e.g. "fixes 120: 80 accepted ...").
  std::string Summary() const;

 private:
  // Fuse's measurement updates and the record rewrite, for a readable frame.
  void UpdateAndWriteRecord(const PreparedFrame& frame, PoseRecord* record);

  uint64_t seed_;
  bool feeds_prior_ = false;
  bool use_vertical_ = false;     // profile tracker_vertical: the tracker's tilt update
  bool vo_vertical_ = false;      // profile vo_vertical: the VO's rotation constrained
  double fix_tilt_sigma_rad_ = 0; // profile fix_tilt_sigma_deg: the fix-versus-vanishing-point tilt check (0: off)
  int min_inliers_;  // the profile's: a fix below twice it is weak
  PinholeCamera undistorted_;
  Vec3 nominal_up_in_cam_;        // a level body: the search's centre without anything better
  VerticalEstimator vertical_;
  VerticalEstimate last_vertical_, previous_vertical_;
  bool last_vertical_applied_ = false;
  int tilt_rejections_ = 0;
  int fix_decisions_[4] = {};  // by FixDecision
  const TileGeoTransform& geo_transform_;
  FrameOdometry odometry_;
  Tracker tracker_;
  VoIncrement vo_;
  bool vo_ran_ = false;
  FixDecision last_decision_ = FixDecision::kPending;
  bool last_had_fix_ = false;
};

}  // namespace mavloc
