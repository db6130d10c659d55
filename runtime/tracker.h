// The 4-DoF position tracker of the runtime: visual odometry predicts, the
// global fixes of the Localizer and the magnetometer correct, so that every
// frame after initialisation has a pose (after A. Majdik, D. Verda,
// Y. Albers-Schoenberg, D. Scaramuzza, "Micro air vehicle localization and
// position tracking from textured 3D cadastral models", ICRA 2014, and the
// UZH 2013 thesis behind it: a Bayesian filter over E, N, U and yaw with VO
// prediction and the metric VO scale from the global fixes).
//
// An extended Kalman filter over x = (E, N, U m, yaw rad, s, b rad):
//  - s, the metric scale: metres per unit of the VO chain (runtime/
//    odometry.h keeps one consistent unit along consecutive frames by
//    three-view depth ratios). Initialised from the first two fixes far
//    enough apart (distance between the fixes over the VO path length between
//    them, the paper's method); afterwards every fix refines it through the
//    filter's correlation between position and scale, and it drifts as a
//    random walk (plus the VO's step-length uncertainty).
//  - b, the magnetometer bias (a few degrees, constant per flight): the
//    magnetometer measures yaw + b; b is estimated in the state, since the
//    global fixes observe yaw alone. (Inflating the magnetometer noise
//    instead would make the repeated, correlated readings overconfident.)
// Prediction: dp = s * world_from_cam * c, c the VO motion of the camera
// centre (VO units, camera frame), yaw += the VO rotation's yaw change.
// Pitch and roll are not in the state (the paper takes them from the IMU;
// frames.csv has none): they are propagated by the VO rotation and, at each
// accepted fix, averaged with the fix's by their variances (the fix's yaw
// variance as proxy for its tilt's; replacing them by the fix's lets one weak
// fix set a wrong tilt that VO carries on). Their error tilts every VO step the same way, so the
// height drifts in proportion to the horizontal distance flown since that
// fix: the filter adds that (coherent) growth to the height variance, with
// the tilt variance plus the VO rotation noise since.
// Update by a global fix (E, N, U, yaw with its 4x4 covariance, PoseRecord
// of runtime/localizer.h): accepted only inside the predicted 3-sigma gate
// (Mahalanobis distance, chi-square 4 dof at 99.73%: 16.25), or when the
// track is lost (then it re-initialises). Loss: no accepted fix for
// max_gap_s, a position sigma above max_position_sigma_m, or
// max_rejected_streak rejected fixes in a row that agree with each other
// (their positions minus the track's differ by no more than the two fixes'
// covariances and the track's growth between them allow): then the track,
// not the fixes, is wrong. Rejected fixes that disagree with each other are
// look-alikes (a repetitive facade of another building, matched to the
// wrong place each time) and do not end a track that VO still carries. The
// scale is remembered (inflated), so a single fix re-initialises a lost
// track. A fix that starts or re-starts a track must also lie inside the GPS
// gate when the frame has a GPS fix (gps_sigma_m per horizontal axis): a lost
// track is where a confident wrong fix does most harm.
// After every update the position and yaw variances are floored at the
// tile's model error (consecutive fixes share it, so averaging them cannot
// beat it); a VO step's yaw and tilt variances grow with its turn; agreeing
// magnetometer readings outside the gate reset a wrong yaw; a fix that fits
// the prediction made without its frame's VO step undoes that step instead
// of being rejected; and a fix whose height disagrees with the GPS height's
// recent offset (GpsHeightCheck) is rejected before the gate and cannot end
// a track or start one (docs/tracking.md).
//
// Fixed-size Eigen only: no heap allocation at all.
#pragma once

#include <cstdint>
#include <string>

#include "common/rotation.h"

namespace mavloc {

using Mat4 = Eigen::Matrix4d;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

struct TrackerOptions {
  double gate_chi2 = 16.25;          // 4 dof, 3 sigma (99.73%)
  double mag_gate_chi2 = 9.0;        // 1 dof, 3 sigma
  double vertical_gate_chi2 = 11.83; // 2 dof, 3 sigma (99.73%): the vanishing-point tilt
  int max_rejected_streak = 4;       // this many agreeing rejected fixes in a row: lost (<= kMaxStreak)
  double streak_agreement_chi2 = 14.16;  // 3 dof, 3 sigma: rejected fixes "agree"
  // GPS gate for fixes that start a track: horizontal sigma of the GPS fix
  // per axis (its slowly varying urban bias, not the white noise), and the
  // chi-square gate (2 dof, 99.73%); gps_sigma_m = 0: not used.
  double gps_sigma_m = 4.0;
  double gps_gate_chi2 = 11.83;
  // GPS height check (GpsHeightCheck below): 1-sigma of the GPS height's
  // change over a few seconds (its noise and wander, not its bias, which can
  // be 10-20 m in a canyon); 0: not used.
  double gps_height_sigma_m = 1.6;
  double max_gap_s = 30.0;           // no accepted fix for this long: lost
  double max_position_sigma_m = 10.0;  // largest 1-sigma axis above this: lost
  // Initialisation: two fixes at least this far apart, whose displacement
  // agrees in direction with the VO path between them.
  double init_min_baseline_m = 1.5;
  double init_max_direction_diff_deg = 35.0;
  double init_max_span_s = 20.0;     // an older first fix is replaced by the new one
  double init_scale_extra_sigma = 0.05;  // relative, added to the scale's propagated sigma
  double reinit_scale_inflation = 2.0;   // multiplies the remembered scale sigma after a loss
  // Magnetometer: white noise; the bias gets a prior and a slow walk.
  double mag_noise_deg = 3.0;
  double mag_bias_sigma_deg = 6.0;
  double mag_bias_walk_deg_per_sqrt_s = 0.02;
  // This many magnetometer readings in a row outside the gate that agree with
  // each other (each within 3 mag_noise_deg of their mean): the track's yaw
  // is wrong (a VO rotation failed in a turn, which its covariance does not
  // foresee), not the magnetometer; the yaw variance is raised to cover the
  // disagreement and the reading applied. 0: never.
  int mag_streak_reset = 3;
  // The tile's own error (the profile's model_position_sigma_m and
  // model_yaw_sigma_deg), common to consecutive fixes from the same
  // panoramas: averaging fixes cannot take the track below it, so the
  // posterior's position and yaw sigmas are floored there.
  double model_position_sigma_m = 0.0;
  double model_yaw_sigma_deg = 0.0;
  // Process noise beyond the VO covariance.
  double position_walk_m_per_sqrt_s = 0.05;
  double yaw_walk_deg_per_sqrt_s = 0.1;
  double scale_walk_per_sqrt_s = 0.01;   // relative drift of s
  double vo_step_sigma = 0.05;            // relative, per VO step (length error of c)
  double vo_yaw_sigma_deg = 0.3;          // per VO step
  // Relative, of the yaw change of a VO step: in a turn the five-point
  // rotation can be wrong by most of the turn while its Jacobian claims
  // 0.1 deg (a facade filling the view: the rotation/translation
  // ambiguity); this keeps the yaw variance honest so the magnetometer can
  // pull it back.
  double vo_turn_sigma = 0.3;
  // A fix outside the gate is tried once more against the prediction made
  // without the frame's VO step (constant velocity and yaw rate, the no-VO
  // noise below); inside that gate, the VO step is taken for the failure
  // (a planar twin's translation, a broken chain's step length) and the fix
  // is applied to that prediction. Off: the track keeps a wrong VO step and
  // rejects the right fixes until the streak ends it.
  bool undo_vo_on_rejected_fix = true;
  // Storey look-alikes (see GpsHeightCheck) that pass the 4-dof gate: a fix
  // one storey off in height and right otherwise is diluted over four dof
  // (a single component up to 4.03 sigma passes 16.25), so the height
  // innovation is also gated alone (1 dof; 9.0: 3 sigma), in the undo path
  // too. 0: off. Without it small frame 58 and zurich flight_03 frame 134
  // (3.4 and 2.8 m low, 3.4 sigma of height) enter through the undo path and
  // 14 and 16 wrong frames follow them.
  double height_gate_chi2 = 9.0;
  // A VO step whose horizontal direction turns more than max_step_turn_deg
  // from the last step's, both faster than step_turn_min_speed_m_per_s, is
  // taken for a failed five-point (zurich flight_03 frame 144: a planar
  // twin flew 1.2 m backwards), not a manoeuvre: the frame is predicted
  // without VO. Never twice in a row: then the drone did turn. 180: off.
  double max_step_turn_deg = 120.0;
  double step_turn_min_speed_m_per_s = 1.0;
  // A vanishing-point tilt correction (UpdateVertical) also corrects the
  // frame's VO step of the camera centre along the five-point's own
  // rotation/translation correlation (VoIncrement::cam2_in_cam1_per_rotation):
  // in front of a facade a climb taken for a pitch leaves the height right
  // only while the tilt is wrong, so correcting the tilt alone moves the
  // height off. At most vertical_coupling_max_sigma sigma of the step's own
  // rotation noise is put on the step (a larger correction is older tilt
  // error, not this step's).
  bool vertical_couples_translation = true;
  double vertical_coupling_max_sigma = 3.0;
  double vertical_coupling_max_turn_deg = 10.0;  // the step's direction moves at most this much
  // Without VO: constant velocity and yaw rate from the last VO step, with this noise.
  double no_vo_speed_sigma_m_per_s = 1.5;
  double no_vo_yaw_rate_sigma_deg_per_s = 30.0;  // a drone turns up to ~30 deg/s

  std::string Check() const;  // empty if valid, else the reason
};

// The VO of one frame against the previous (runtime/odometry.h).
struct VoIncrement {
  bool rotation_valid = false;     // cam2_from_cam1 usable
  bool translation_valid = false;  // cam2_in_cam1 usable (false: no parallax or failure)
  Mat3 cam2_from_cam1 = Mat3::Identity();
  Mat3 rotation_covariance = Mat3::Zero();    // of omega (rad^2), R' = R exp(omega)
  Vec3 cam2_in_cam1 = Vec3::Zero();           // centre of camera 2 in camera 1, VO units
  Mat3 cam2_in_cam1_covariance = Mat3::Zero();  // VO units^2
  double scale_relative_variance = 0;         // of this step's unit against the chain (adds to s)
  // How the estimate's camera-centre motion co-varies with its rotation:
  // d cam2_in_cam1 / d omega (VO units per rad, camera-1 axes), the
  // regression C_c,omega C_omega,omega^-1 of the five-point's covariance.
  // Large in a narrow view of a near-planar scene, where a pitch and a climb
  // move the image alike; used when another sensor corrects the rotation
  // (Tracker::UpdateVertical). Zero: unknown.
  Mat3 cam2_in_cam1_per_rotation = Mat3::Zero();
};

enum class TrackState : uint8_t {
  kWaiting = 0,   // no fix yet (or lost): the next fix starts
  kInitialising,  // one fix, waiting for a second to fix the scale
  kTracking,
};
const char* ToString(TrackState state);

enum class FixDecision : uint8_t {
  kAccepted = 0,
  kRejected,      // outside the gate
  kInitialised,   // started (or restarted) the track
  kPending,       // kept as the first of the two initialising fixes
};
const char* ToString(FixDecision decision);

// Catches vertical look-alikes: a facade's storeys matched one or more
// floors off give a fix that is consistent in itself, often with many
// inliers and a small covariance, but metres too high or low; a run of them
// can out-vote a good track through the rejected-streak rule. The GPS height
// is useless as an absolute height in a street canyon (10-20 m too high) but
// its error wanders slowly, so "GPS height minus fix height" stays within a
// few metres over a few seconds. A fix passes if that difference is within
// 3 sigma (sigma_m with the fix's own height variance) of the median of the
// last kWindow fixes that passed; the first kMinSamples fixes pass. If
// kResetStreak fixes in a row fail and agree with each other, the reference
// was wrong (or the GPS bias jumped): the window restarts from them.
// Measured on zurich's six flights without tracking (docs/tracking.md):
// 3 of 1035 good fixes fail, 18 of 29 fixes more than 2 m off in height do.
class GpsHeightCheck {
 public:
  static constexpr int kWindow = 15;
  static constexpr int kMinSamples = 5;
  static constexpr int kResetStreak = 8;

  explicit GpsHeightCheck(double sigma_m = 1.6) : sigma_m_(sigma_m) {}
  // gps_minus_fix_m: the frame's GPS height minus the fix's U; fix_var_u: the
  // fix's U variance (m^2). Records the value; false if the fix fails.
  bool Check(double gps_minus_fix_m, double fix_var_u);
  int samples() const { return count_; }

 private:
  double Median(const double* values, int n) const;  // n <= kResetStreak or kWindow
  double sigma_m_;
  double window_[kWindow] = {};  // ring of the passing fixes' differences
  int count_ = 0;                // filled entries (<= kWindow)
  int next_ = 0;
  double failed_[kResetStreak] = {};  // the current run of failing fixes
  int failed_count_ = 0;
};

class Tracker {
 public:
  static constexpr int kMaxStreak = 16;
  static constexpr int kMaxMagStreak = 8;  // the largest mag_streak_reset

  Tracker(const TrackerOptions& options, const Mat3& body_from_cam);

  // Advances to t_s with the VO between the previous frame and this one
  // (or without it, if its step turns back: max_step_turn_deg).
  void Predict(double t_s, const VoIncrement& vo);
  // A global fix at the current time (call after Predict of its frame).
  // enu_yaw_covariance in m^2, m*deg, deg^2 (docs/dataset.md#poses).
  // gps_enu (nullable): the frame's GPS fix in world coordinates, for the
  // start gate (E, N) and the GPS height check (U). A fix failing the
  // height check is rejected without counting toward a rejected streak.
  FixDecision UpdateFix(const Pose& world_from_cam, const Mat4& enu_yaw_covariance,
                        const Vec3* gps_enu = nullptr);
  // Magnetometer body yaw in degrees; false if not tracking or gated out.
  bool UpdateMagnetometer(double mag_yaw_deg);
  // The world's up measured in camera axes (runtime/vertical.h, the
  // frame's vertical vanishing point) with its covariance (rad^2): pitch and
  // roll move toward it by the variances (tilt_variance against the
  // measurement's largest), gated at vertical_gate_chi2. The tilt variance
  // never drops below the measurement's: consecutive frames see the same
  // edges, so their errors do not average out. False if not tracking or
  // gated out.
  bool UpdateVertical(const Vec3& up_in_cam, const Mat3& covariance);
  // The track's up in camera axes and the gate (rad) to look for it in.
  Vec3 predicted_up_in_cam() const;
  double vertical_search_gate_rad() const;
  // Forgets the track (keeps the scale memory).
  void Lose();

  TrackState state() const { return state_; }
  bool tracking() const { return state_ == TrackState::kTracking; }
  // Valid while tracking.
  Pose world_from_cam() const;
  Vec3 position() const { return x_.head<3>(); }
  double yaw_deg() const { return RadToDeg(x_(3)); }
  double scale() const { return x_(4); }
  double mag_bias_deg() const { return RadToDeg(x_(5)); }
  // World (E, N, U) velocity of the last VO steps, m/s.
  Vec3 velocity() const { return velocity_m_per_s_; }
  // Variance of the propagated pitch/roll (rad^2) and the horizontal
  // distance flown since they were last taken from a fix (m).
  double tilt_variance() const { return tilt_var_; }
  // (E, N, U, yaw) covariance in m^2, m*deg, deg^2.
  Mat4 EnuYawCovariance() const;
  const Mat6& covariance() const { return P_; }
  int rejected_streak() const { return rejected_streak_; }
  // Mahalanobis distance^2 of the last fix offered to UpdateFix (infinity
  // if its height alone was outside height_gate_chi2).
  double last_fix_chi2() const { return last_fix_chi2_; }
  // VO steps dropped because a fix contradicted them (undo_vo_on_rejected_fix).
  int vo_steps_undone() const { return vo_steps_undone_; }
  // Fixes rejected by the GPS height check.
  int height_rejections() const { return height_rejections_; }
  // VO steps refused for turning back (max_step_turn_deg).
  int vo_steps_refused() const { return vo_steps_refused_; }
  // Fixes rejected while tracking because their height alone was outside
  // height_gate_chi2 (the 4-dof distance may have passed).
  int height_gate_rejections() const { return height_gate_rejections_; }
  int vertical_updates() const { return vertical_updates_; }
  int vertical_rejections() const { return vertical_rejections_; }

 private:
  void StartTrack(const Pose& world_from_cam, const Mat4& cov_rad, double scale, double scale_var);
  void CheckLoss();
  // True if the VO step's horizontal direction turns back against the last
  // step's (max_step_turn_deg); records it for the never-twice rule.
  bool StepTurnsBack(double dt, const VoIncrement& vo);
  // Raises the posterior's position and yaw variances to the model floor.
  void ApplyModelFloor();
  bool InsideGpsGate(const Vec3& position, const Mat4& cov_rad, const Vec3* gps_enu) const;
  // True when the last max_rejected_streak rejected fixes agree with each other.
  bool StreakAgrees() const;

  // What Predict changes, to redo a prediction without its VO step.
  struct PredictState {
    double t_s = 0;
    Vec6 x = Vec6::Zero();
    Mat6 P = Mat6::Identity();
    double pitch_deg = 0, roll_deg = 0, tilt_var = 0, tilt_distance_m = 0;
    Vec3 velocity_m_per_s = Vec3::Zero();
    double yaw_rate_rad_per_s = 0;
  };
  PredictState SaveState() const;
  void RestoreState(const PredictState& s);

  TrackerOptions o_;
  Mat3 body_from_cam_;
  bool can_undo_vo_ = false;       // the last Predict used VO and no fix came since
  PredictState before_vo_;         // the state before that Predict
  int vo_steps_undone_ = 0;
  bool last_step_refused_ = false;  // the last Predict's VO step turned back and was not used
  int vo_steps_refused_ = 0;
  int height_gate_rejections_ = 0;
  GpsHeightCheck height_check_;
  int height_rejections_ = 0;
  int vertical_updates_ = 0, vertical_rejections_ = 0;
  // The last Predict's VO step, for UpdateVertical's coupling: metres of
  // position per rad of world rotation of camera 2 (s W1 K W1^T), the step's
  // tilt variance; valid until the next Predict or a vertical update.
  Mat3 step_position_per_rotation_ = Mat3::Zero();
  double step_tilt_var_ = 0;
  double step_length_m_ = 0;
  bool step_coupling_valid_ = false;
  TrackState state_ = TrackState::kWaiting;
  double t_s_ = 0;
  bool have_time_ = false;
  Vec6 x_ = Vec6::Zero();
  Mat6 P_ = Mat6::Identity();
  double pitch_deg_ = 0, roll_deg_ = 0;  // body attitude besides the filtered yaw
  double tilt_var_ = 0;                  // their variance, rad^2
  double tilt_distance_m_ = 0;           // horizontal distance since they came from a fix
  double last_fix_t_s_ = 0;
  int rejected_streak_ = 0;
  double last_fix_chi2_ = 0;
  int mag_streak_ = 0;                      // gated-out magnetometer readings in a row
  double mag_streak_nu_[kMaxMagStreak] = {};  // their innovations (rad)
  // The rejected fixes of the current streak (a ring of the last kMaxStreak):
  // innovation (fix minus track), the fix's covariance and the track's.
  struct RejectedFix {
    Vec3 innovation = Vec3::Zero();
    Mat3 fix_covariance = Mat3::Zero();
    Mat3 track_covariance = Mat3::Zero();
  };
  RejectedFix streak_[kMaxStreak];
  Vec3 velocity_m_per_s_ = Vec3::Zero();  // from the last VO steps, for frames without VO
  double yaw_rate_rad_per_s_ = 0;
  // Scale memory across losses.
  bool have_scale_ = false;
  double scale_ = 1, scale_var_ = 1;
  // Magnetometer bias memory across losses.
  bool bias_known_ = false;
  double bias_rad_ = 0, bias_var_ = 0;
  // Initialisation: the first fix and the VO path since (world, VO units).
  Pose init_pose_;
  Mat4 init_cov_rad_ = Mat4::Zero();
  double init_t_s_ = 0;
  Mat3 init_world_from_cam_ = Mat3::Identity();  // propagated by VO
  Vec3 init_vo_path_ = Vec3::Zero();
  double init_vo_var_ = 0;  // VO units^2 along the path
  bool init_vo_broken_ = false;
};

}  // namespace mavloc
