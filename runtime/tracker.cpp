#include "runtime/tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

namespace mavloc {
namespace {

double WrapRad(double a) {
  a = std::fmod(a + kPi, 2 * kPi);
  if (a < 0) a += 2 * kPi;
  return a - kPi;
}

// (m, deg) covariance -> (m, rad) and back.
Mat4 CovDegToRad(const Mat4& c) {
  Eigen::Vector4d s(1, 1, 1, 1.0 / kDegPerRad);
  return s.asDiagonal() * c * s.asDiagonal();
}

bool PositiveDefinite(const Mat4& c) {
  if (!c.allFinite()) return false;
  const Eigen::LLT<Mat4> llt(c);
  return llt.info() == Eigen::Success;
}

}  // namespace

const char* ToString(TrackState s) {
  switch (s) {
    case TrackState::kWaiting: return "waiting";
    case TrackState::kInitialising: return "initialising";
    case TrackState::kTracking: return "tracking";
  }
  return "?";
}

const char* ToString(FixDecision d) {
  switch (d) {
    case FixDecision::kAccepted: return "accepted";
    case FixDecision::kRejected: return "rejected";
    case FixDecision::kInitialised: return "initialised";
    case FixDecision::kPending: return "pending";
  }
  return "?";
}

std::string TrackerOptions::Check() const {
  if (!(gate_chi2 > 0) || !(mag_gate_chi2 > 0)) return "tracker gates must be > 0";
  if (max_rejected_streak < 1 || max_rejected_streak > Tracker::kMaxStreak)
    return "tracker max_rejected_streak must be in [1, " + std::to_string(Tracker::kMaxStreak) + "]";
  if (!(streak_agreement_chi2 > 0)) return "tracker streak_agreement_chi2 must be > 0";
  if (!(gps_sigma_m >= 0) || !std::isfinite(gps_sigma_m)) return "tracker gps_sigma_m must be >= 0";
  if (!(gps_height_sigma_m >= 0) || !std::isfinite(gps_height_sigma_m))
    return "tracker gps_height_sigma_m must be >= 0";
  if (!(gps_gate_chi2 > 0)) return "tracker gps_gate_chi2 must be > 0";
  if (!(max_gap_s > 0)) return "tracker max_gap_s must be > 0";
  if (!(max_position_sigma_m > 0)) return "tracker max_position_sigma_m must be > 0";
  if (!(height_gate_chi2 >= 0) || !std::isfinite(height_gate_chi2)) return "tracker height_gate_chi2 must be >= 0";
  if (!(max_step_turn_deg > 0 && max_step_turn_deg <= 180)) return "tracker max_step_turn_deg must be in (0, 180]";
  if (!(step_turn_min_speed_m_per_s >= 0) || !std::isfinite(step_turn_min_speed_m_per_s))
    return "tracker step_turn_min_speed_m_per_s must be >= 0";
  if (!(init_min_baseline_m > 0)) return "tracker init_min_baseline_m must be > 0";
  if (!(init_max_direction_diff_deg > 0 && init_max_direction_diff_deg <= 180))
    return "tracker init_max_direction_diff_deg must be in (0, 180]";
  if (!(init_max_span_s > 0)) return "tracker init_max_span_s must be > 0";
  if (!(reinit_scale_inflation >= 1)) return "tracker reinit_scale_inflation must be >= 1";
  const double noises[] = {init_scale_extra_sigma,  mag_noise_deg,         mag_bias_sigma_deg,
                           mag_bias_walk_deg_per_sqrt_s, position_walk_m_per_sqrt_s, yaw_walk_deg_per_sqrt_s,
                           scale_walk_per_sqrt_s,   vo_step_sigma,         vo_yaw_sigma_deg, vo_turn_sigma,
                           model_position_sigma_m, model_yaw_sigma_deg,
                           no_vo_speed_sigma_m_per_s, no_vo_yaw_rate_sigma_deg_per_s};
  for (double v : noises)
    if (!(v >= 0) || !std::isfinite(v)) return "tracker noise parameters must be finite and >= 0";
  if (!(mag_noise_deg > 0)) return "tracker mag_noise_deg must be > 0";
  if (mag_streak_reset < 0 || mag_streak_reset > Tracker::kMaxMagStreak)
    return "tracker mag_streak_reset must be in [0, " + std::to_string(Tracker::kMaxMagStreak) + "]";
  return {};
}

Tracker::Tracker(const TrackerOptions& options, const Mat3& body_from_cam)
    : o_(options), body_from_cam_(body_from_cam), height_check_(options.gps_height_sigma_m) {}

Pose Tracker::world_from_cam() const {
  YawPitchRoll ypr;
  ypr.yaw_deg = RadToDeg(x_(3));
  ypr.pitch_deg = pitch_deg_;
  ypr.roll_deg = roll_deg_;
  Pose p;
  p.world_from_cam = WorldFromBody(ypr) * body_from_cam_;
  p.position = x_.head<3>();
  return p;
}

Mat4 Tracker::EnuYawCovariance() const {
  Eigen::Vector4d s(1, 1, 1, kDegPerRad);
  return s.asDiagonal() * P_.topLeftCorner<4, 4>() * s.asDiagonal();
}

void Tracker::Lose() {
  if (state_ == TrackState::kTracking) {
    have_scale_ = x_(4) > 0;
    scale_ = x_(4);
    scale_var_ = P_(4, 4);
  }
  state_ = TrackState::kWaiting;
  rejected_streak_ = 0;
}

void Tracker::CheckLoss() {
  if (state_ != TrackState::kTracking) return;
  if (t_s_ - last_fix_t_s_ > o_.max_gap_s || !(x_(4) > 0) || !P_.allFinite()) return Lose();
  const Eigen::SelfAdjointEigenSolver<Mat3> eig(P_.topLeftCorner<3, 3>(), Eigen::EigenvaluesOnly);
  if (!(eig.eigenvalues().maxCoeff() <= o_.max_position_sigma_m * o_.max_position_sigma_m)) Lose();
}

bool Tracker::InsideGpsGate(const Vec3& position, const Mat4& cov_rad, const Vec3* gps_enu) const {
  if (gps_enu == nullptr || !(o_.gps_sigma_m > 0) || !gps_enu->head<2>().allFinite()) return true;
  const Eigen::Vector2d d = position.head<2>() - gps_enu->head<2>();
  const Eigen::Matrix2d S = cov_rad.topLeftCorner<2, 2>() + o_.gps_sigma_m * o_.gps_sigma_m * Eigen::Matrix2d::Identity();
  return d.dot(S.ldlt().solve(d)) <= o_.gps_gate_chi2;
}

bool Tracker::StreakAgrees() const {
  const int n = o_.max_rejected_streak;
  if (rejected_streak_ < n) return false;
  const RejectedFix& last = streak_[(rejected_streak_ - 1) % kMaxStreak];
  for (int i = rejected_streak_ - n; i < rejected_streak_ - 1; ++i) {
    const RejectedFix& f = streak_[i % kMaxStreak];
    // fix_i - x_i - (fix_last - x_last): the track's error common to both
    // cancels; what it gained between them is the growth of its covariance.
    const Vec3 d = f.innovation - last.innovation;
    Mat3 growth = last.track_covariance - f.track_covariance;
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(growth);
    growth = eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).asDiagonal() * eig.eigenvectors().transpose();
    const Mat3 S = f.fix_covariance + last.fix_covariance + growth;
    if (!(d.dot(S.ldlt().solve(d)) <= o_.streak_agreement_chi2)) return false;
  }
  return true;
}

void Tracker::ApplyModelFloor() {
  const double floor_pos = o_.model_position_sigma_m * o_.model_position_sigma_m;
  if (floor_pos > 0) {
    // Adds (floor - lambda) v v^T along every position axis below the floor:
    // a positive semi-definite addition, so P stays a covariance.
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(P_.topLeftCorner<3, 3>());
    for (int i = 0; i < 3; ++i) {
      const double deficit = floor_pos - eig.eigenvalues()(i);
      if (deficit > 0) P_.topLeftCorner<3, 3>() += deficit * eig.eigenvectors().col(i) * eig.eigenvectors().col(i).transpose();
    }
  }
  const double floor_yaw = DegToRad(o_.model_yaw_sigma_deg) * DegToRad(o_.model_yaw_sigma_deg);
  if (P_(3, 3) < floor_yaw) P_(3, 3) = floor_yaw;
}

void Tracker::StartTrack(const Pose& pose, const Mat4& cov_rad, double scale, double scale_var) {
  const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(pose.world_from_cam * body_from_cam_.transpose());
  x_.head<3>() = pose.position;
  x_(3) = DegToRad(ypr.yaw_deg);
  x_(4) = scale;
  // The bias estimate survives a loss (it is constant per flight).
  if (!bias_known_) x_(5) = 0;
  else x_(5) = bias_rad_;
  pitch_deg_ = ypr.pitch_deg;
  roll_deg_ = ypr.roll_deg;
  tilt_var_ = cov_rad(3, 3);
  tilt_distance_m_ = 0;
  P_.setZero();
  P_.topLeftCorner<4, 4>() = cov_rad;
  P_(4, 4) = scale_var;
  const double bias_sigma = DegToRad(o_.mag_bias_sigma_deg);
  P_(5, 5) = bias_known_ ? std::max(bias_var_, 1e-8) : bias_sigma * bias_sigma;
  state_ = TrackState::kTracking;
  last_fix_t_s_ = t_s_;
  rejected_streak_ = 0;
  mag_streak_ = 0;
  have_scale_ = true;
  scale_ = scale;
  scale_var_ = scale_var;
}

Tracker::PredictState Tracker::SaveState() const {
  PredictState s;
  s.t_s = t_s_;
  s.x = x_;
  s.P = P_;
  s.pitch_deg = pitch_deg_;
  s.roll_deg = roll_deg_;
  s.tilt_var = tilt_var_;
  s.tilt_distance_m = tilt_distance_m_;
  s.velocity_m_per_s = velocity_m_per_s_;
  s.yaw_rate_rad_per_s = yaw_rate_rad_per_s_;
  return s;
}

void Tracker::RestoreState(const PredictState& s) {
  t_s_ = s.t_s;
  x_ = s.x;
  P_ = s.P;
  pitch_deg_ = s.pitch_deg;
  roll_deg_ = s.roll_deg;
  tilt_var_ = s.tilt_var;
  tilt_distance_m_ = s.tilt_distance_m;
  velocity_m_per_s_ = s.velocity_m_per_s;
  yaw_rate_rad_per_s_ = s.yaw_rate_rad_per_s;
}

bool Tracker::StepTurnsBack(double dt, const VoIncrement& vo) {
  bool refuse = false;
  if (state_ == TrackState::kTracking && vo.translation_valid && dt > 0 && !last_step_refused_ &&
      o_.max_step_turn_deg < 180) {
    const Vec2 before = velocity_m_per_s_.head<2>();
    const Vec2 now = (x_(4) / dt * (world_from_cam().world_from_cam * vo.cam2_in_cam1)).head<2>();
    const double v_min = o_.step_turn_min_speed_m_per_s;
    refuse = before.norm() > v_min && now.norm() > v_min &&
             now.dot(before) < std::cos(DegToRad(o_.max_step_turn_deg)) * now.norm() * before.norm();
  }
  last_step_refused_ = refuse;
  if (refuse) ++vo_steps_refused_;
  return refuse;
}

void Tracker::Predict(double t_s, const VoIncrement& vo_in) {
  static const VoIncrement kNoVo;  // both branches lvalues: no copy of the increment
  const VoIncrement& vo = StepTurnsBack(have_time_ ? t_s - t_s_ : 0.0, vo_in) ? kNoVo : vo_in;
  can_undo_vo_ = state_ == TrackState::kTracking && have_time_ && (vo.rotation_valid || vo.translation_valid);
  if (can_undo_vo_) before_vo_ = SaveState();
  double dt = have_time_ ? t_s - t_s_ : 0.0;
  if (!(dt >= 0)) dt = 0;
  t_s_ = t_s;
  have_time_ = true;

  if (state_ == TrackState::kInitialising) {
    if (vo.translation_valid) {
      const Vec3 v = init_world_from_cam_ * vo.cam2_in_cam1;
      init_vo_path_ += v;
      const Vec3 u = v.norm() > 0 ? Vec3(v / v.norm()) : Vec3::Zero();
      init_vo_var_ += u.dot(init_world_from_cam_ * vo.cam2_in_cam1_covariance * init_world_from_cam_.transpose() * u) +
                      o_.vo_step_sigma * o_.vo_step_sigma * v.squaredNorm() +
                      vo.scale_relative_variance * init_vo_path_.squaredNorm();
    } else if (!vo.rotation_valid) {
      init_vo_broken_ = true;  // the path between the fixes is unknown
    }
    if (vo.rotation_valid) init_world_from_cam_ = init_world_from_cam_ * vo.cam2_from_cam1.transpose();
    return;
  }
  if (state_ != TrackState::kTracking) return;

  const Mat3 W = world_from_cam().world_from_cam;
  Mat6 F = Mat6::Identity();
  Mat6 Q = Mat6::Zero();
  const double s = x_(4);
  step_coupling_valid_ = false;
  const double tilt_var_before = tilt_var_;
  if (vo.rotation_valid) {
    const Mat3 W_new = W * vo.cam2_from_cam1.transpose();
    const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(W_new * body_from_cam_.transpose());
    const double dyaw = WrapRad(DegToRad(ypr.yaw_deg) - x_(3));
    x_(3) = WrapRad(x_(3) + dyaw);
    if (dt > 0) yaw_rate_rad_per_s_ = dyaw / dt;
    pitch_deg_ = ypr.pitch_deg;
    roll_deg_ = ypr.roll_deg;
    // omega perturbs camera 1: the world rotation vector is -W omega, and
    // yaw (clockwise) changes by its Up component.
    const Vec3 g = W.transpose() * Vec3::UnitZ();
    const double vo_yaw = DegToRad(o_.vo_yaw_sigma_deg);
    const double turn = o_.vo_turn_sigma * dyaw;
    Q(3, 3) += g.dot(vo.rotation_covariance * g) + vo_yaw * vo_yaw + turn * turn;
    // Pitch and roll take the rotation noise about the two other axes.
    // A turn's rotation error (vo_turn_sigma) is not only about the vertical.
    tilt_var_ += 0.5 * (vo.rotation_covariance.trace() - g.dot(vo.rotation_covariance * g)) + vo_yaw * vo_yaw +
                 turn * turn;
  } else {
    x_(3) = WrapRad(x_(3) + yaw_rate_rad_per_s_ * dt);
    const double r = DegToRad(o_.no_vo_yaw_rate_sigma_deg_per_s) * dt;
    Q(3, 3) += r * r;
    tilt_var_ += r * r;  // without VO the attitude is unknown as fast: the next fix's tilt takes over
  }
  if (vo.translation_valid) {
    const Vec3 v = W * vo.cam2_in_cam1;  // world axes, VO units
    x_.head<3>() += s * v;
    // A tilt error delta climbs by delta per metre flown: coherent over the
    // distance D since the fix, so the height variance grows to D^2 tilt_var.
    const double h = s * v.head<2>().norm();
    Q(2, 2) += tilt_var_ * ((tilt_distance_m_ + h) * (tilt_distance_m_ + h) - tilt_distance_m_ * tilt_distance_m_);
    tilt_distance_m_ += h;
    F.block<3, 1>(0, 3) = s * Vec3(v.y(), -v.x(), 0);
    F.block<3, 1>(0, 4) = v;
    Q.topLeftCorner<3, 3>() += s * s * (W * vo.cam2_in_cam1_covariance * W.transpose()) +
                               (o_.vo_step_sigma * s) * (o_.vo_step_sigma * s) * v * v.transpose();
    Q(4, 4) += s * s * vo.scale_relative_variance;
    if (dt > 0) velocity_m_per_s_ = s * v / dt;
    if (vo.rotation_valid && o_.vertical_couples_translation && vo.cam2_in_cam1_per_rotation.allFinite()) {
      // omega on camera 1 = -W1^T (world rotation of camera 2): dp = -s W1 K W1^T dtheta.
      step_position_per_rotation_ = -s * W * vo.cam2_in_cam1_per_rotation * W.transpose();
      step_tilt_var_ = tilt_var_ - tilt_var_before;
      step_length_m_ = s * vo.cam2_in_cam1.norm();
      step_coupling_valid_ = step_tilt_var_ > 0 && step_position_per_rotation_.allFinite();
    }
  } else if (vo.rotation_valid) {
    // No parallax: (almost) no translation; half the no-VO noise.
    const double q = 0.5 * o_.no_vo_speed_sigma_m_per_s * dt;
    Q.topLeftCorner<3, 3>() += q * q * Mat3::Identity();
    velocity_m_per_s_.setZero();
  } else {
    x_.head<3>() += velocity_m_per_s_ * dt;
    const double q = o_.no_vo_speed_sigma_m_per_s * dt;
    Q.topLeftCorner<3, 3>() += q * q * Mat3::Identity();
  }
  const double pw = o_.position_walk_m_per_sqrt_s, yw = DegToRad(o_.yaw_walk_deg_per_sqrt_s);
  const double sw = o_.scale_walk_per_sqrt_s * s, bw = DegToRad(o_.mag_bias_walk_deg_per_sqrt_s);
  Q.topLeftCorner<3, 3>() += pw * pw * dt * Mat3::Identity();
  Q(3, 3) += yw * yw * dt;
  Q(4, 4) += sw * sw * dt;
  Q(5, 5) += bw * bw * dt;
  P_ = F * P_ * F.transpose() + Q;
  P_ = 0.5 * (P_ + P_.transpose());
  CheckLoss();
}

double GpsHeightCheck::Median(const double* values, int n) const {
  constexpr int kMax = kWindow > kResetStreak ? kWindow : kResetStreak;
  double sorted[kMax];
  n = std::clamp(n, 1, kMax);
  std::copy(values, values + n, sorted);
  std::sort(sorted, sorted + n);
  return n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
}

bool GpsHeightCheck::Check(double d, double fix_var_u) {
  if (!(sigma_m_ > 0) || !std::isfinite(d)) return true;
  bool pass = true;
  if (count_ >= kMinSamples) {
    const double gate = 3.0 * std::sqrt(sigma_m_ * sigma_m_ + std::max(0.0, fix_var_u));
    pass = std::abs(d - Median(window_, count_)) <= gate;
  }
  if (!pass) {
    failed_[failed_count_++] = d;
    if (failed_count_ < kResetStreak) return false;
    // A full run of failures: restart the window from it if it agrees with
    // itself (each within 3 sigma of its median), else forget the oldest.
    const double m = Median(failed_, failed_count_);
    bool agree = true;
    for (int i = 0; i < failed_count_; ++i) agree = agree && std::abs(failed_[i] - m) <= 3.0 * sigma_m_;
    if (!agree) {
      std::copy(failed_ + 1, failed_ + failed_count_, failed_);
      --failed_count_;
      return false;
    }
    count_ = 0;
    next_ = 0;
    for (int i = 0; i < failed_count_; ++i) {
      window_[next_] = failed_[i];
      next_ = (next_ + 1) % kWindow;
      ++count_;
    }
    failed_count_ = 0;
    return true;
  }
  failed_count_ = 0;
  window_[next_] = d;
  next_ = (next_ + 1) % kWindow;
  count_ = std::min(count_ + 1, kWindow);
  return true;
}

FixDecision Tracker::UpdateFix(const Pose& pose, const Mat4& cov_deg, const Vec3* gps_enu) {
  const Mat4 R = CovDegToRad(cov_deg);
  if (!PositiveDefinite(R) || !pose.position.allFinite() || !pose.world_from_cam.allFinite()) {
    last_fix_chi2_ = 0;
    return FixDecision::kRejected;
  }
  const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(pose.world_from_cam * body_from_cam_.transpose());
  const double yaw = DegToRad(ypr.yaw_deg);
  last_fix_chi2_ = 0;

  if (gps_enu != nullptr && std::isfinite((*gps_enu)(2)) &&
      !height_check_.Check((*gps_enu)(2) - pose.position(2), R(2, 2))) {
    ++height_rejections_;
    return FixDecision::kRejected;
  }
  if (state_ != TrackState::kTracking && !InsideGpsGate(pose.position, R, gps_enu)) return FixDecision::kRejected;
  if (state_ == TrackState::kWaiting) {
    if (have_scale_) {
      StartTrack(pose, R, scale_, scale_var_ * o_.reinit_scale_inflation * o_.reinit_scale_inflation);
      return FixDecision::kInitialised;
    }
    state_ = TrackState::kInitialising;
  } else if (state_ == TrackState::kInitialising) {
    const Vec3 baseline = pose.position - init_pose_.position;
    const double b = baseline.norm(), L = init_vo_path_.norm();
    const double span = t_s_ - init_t_s_;
    bool replace = init_vo_broken_ || span > o_.init_max_span_s;
    if (!replace && b >= o_.init_min_baseline_m) {
      const double cos_angle = L > 0 ? baseline.dot(init_vo_path_) / (b * L) : -1;
      if (L > 0 && cos_angle >= std::cos(DegToRad(o_.init_max_direction_diff_deg))) {
        const double s = b / L;
        const Vec3 u = baseline / b;
        const double var_b = u.dot((init_cov_rad_.topLeftCorner<3, 3>() + R.topLeftCorner<3, 3>()) * u);
        const double var_s = var_b / (L * L) + s * s * init_vo_var_ / (L * L) +
                             (o_.init_scale_extra_sigma * s) * (o_.init_scale_extra_sigma * s);
        StartTrack(pose, R, s, var_s);
        if (span > 0) velocity_m_per_s_ = baseline / span;
        return FixDecision::kInitialised;
      }
      replace = true;  // the fixes disagree with the VO: start again from the newer one
    }
    if (!replace) return FixDecision::kPending;
  } else {
    // ---- tracking: gated update ----
    Eigen::Vector4d nu;
    auto innovation = [&](const Tracker& t, Eigen::Vector4d* n) {
      n->head<3>() = pose.position - t.x_.head<3>();
      (*n)(3) = WrapRad(yaw - t.x_(3));
      return Eigen::LDLT<Mat4>(t.P_.topLeftCorner<4, 4>() + R);
    };
    // The 4-dof distance, or infinity if the height alone is outside its gate.
    auto distance = [&](const Tracker& t, const Eigen::Vector4d& n, const Eigen::LDLT<Mat4>& l) {
      if (o_.height_gate_chi2 > 0 && !(n(2) * n(2) <= o_.height_gate_chi2 * (t.P_(2, 2) + R(2, 2))))
        return std::numeric_limits<double>::infinity();
      return n.dot(l.solve(n));
    };
    Eigen::LDLT<Mat4> ldlt = innovation(*this, &nu);
    double d2 = distance(*this, nu, ldlt);
    if (!(d2 <= o_.gate_chi2) && o_.undo_vo_on_rejected_fix && can_undo_vo_) {
      // Was it the frame's VO step? Predict this frame again without it, on
      // a copy (fixed-size members: no allocation), and keep the copy if the
      // fix fits it.
      Tracker trial = *this;
      trial.RestoreState(before_vo_);
      trial.Predict(t_s_, VoIncrement{});
      Eigen::Vector4d nu_without;
      const Eigen::LDLT<Mat4> ldlt_without = innovation(trial, &nu_without);
      const double d2_without = distance(trial, nu_without, ldlt_without);
      if (trial.state_ == TrackState::kTracking && d2_without <= o_.gate_chi2) {
        const int undone = vo_steps_undone_ + 1;
        *this = trial;
        vo_steps_undone_ = undone;
        ldlt = innovation(*this, &nu);
        d2 = d2_without;
      }
    }
    can_undo_vo_ = false;
    last_fix_chi2_ = d2;
    if (!(d2 <= o_.gate_chi2)) {
      if (std::isinf(d2)) ++height_gate_rejections_;
      RejectedFix& r = streak_[rejected_streak_ % kMaxStreak];
      r.innovation = nu.head<3>();
      r.fix_covariance = R.topLeftCorner<3, 3>();
      r.track_covariance = P_.topLeftCorner<3, 3>();
      ++rejected_streak_;
      if (StreakAgrees()) Lose();
      return FixDecision::kRejected;
    }
    const Eigen::Matrix<double, 6, 4> K = P_.leftCols<4>() * ldlt.solve(Mat4::Identity());
    x_ += K * nu;
    x_(3) = WrapRad(x_(3));
    Mat6 IKH = Mat6::Identity();
    IKH.leftCols<4>() -= K;
    P_ = IKH * P_ * IKH.transpose() + K * R * K.transpose();
    P_ = 0.5 * (P_ + P_.transpose());
    ApplyModelFloor();
    // Pitch and roll: the fix's and the VO-propagated ones averaged by
    // their variances (the fix's yaw variance as proxy for its tilt's).
    // Taking the fix's alone lets one weak fix (59 inliers, 4 deg yaw
    // sigma, 13 deg pitch error) set a wrong tilt that VO carries for 24
    // frames.
    const double w = tilt_var_ / std::max(tilt_var_ + R(3, 3), 1e-18);
    pitch_deg_ += w * WrapDeg180(ypr.pitch_deg - pitch_deg_);
    roll_deg_ += w * WrapDeg180(ypr.roll_deg - roll_deg_);
    tilt_var_ = std::max(tilt_var_ * (1.0 - w), 1e-12);
    tilt_distance_m_ = 0;
    rejected_streak_ = 0;
    last_fix_t_s_ = t_s_;
    scale_ = x_(4);
    scale_var_ = P_(4, 4);
    bias_known_ = true;
    bias_rad_ = x_(5);
    bias_var_ = P_(5, 5);
    return FixDecision::kAccepted;
  }
  // A new first fix for the initialisation.
  init_pose_ = pose;
  init_cov_rad_ = R;
  init_t_s_ = t_s_;
  init_world_from_cam_ = pose.world_from_cam;
  init_vo_path_.setZero();
  init_vo_var_ = 0;
  init_vo_broken_ = false;
  return FixDecision::kPending;
}

Vec3 Tracker::predicted_up_in_cam() const { return world_from_cam().world_from_cam.transpose() * Vec3::UnitZ(); }

double Tracker::vertical_search_gate_rad() const {
  // 3 sigma of the propagated tilt, at least 2 deg (the measurement's own
  // spread and a tilt variance that is a little optimistic), at most 15.
  return std::clamp(3.0 * std::sqrt(tilt_var_), DegToRad(2.0), DegToRad(15.0));
}

bool Tracker::UpdateVertical(const Vec3& up_in_cam, const Mat3& covariance) {
  if (state_ != TrackState::kTracking || !up_in_cam.allFinite() || !(up_in_cam.norm() > 0) ||
      !covariance.allFinite())
    return false;
  const Mat3 W = world_from_cam().world_from_cam;
  const Vec3 up_w = (W * up_in_cam).normalized();
  // The rotation taking the measured up (in the track's world axes) onto
  // the true up: a horizontal rotation vector, up_w x e_z = (up_y, -up_x, 0).
  const Vec3 delta(up_w.y(), -up_w.x(), 0.0);
  const double angle = std::atan2(delta.norm(), up_w.z());
  const Mat3 cov_w = W * covariance * W.transpose();
  const double meas_var =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(cov_w.topLeftCorner<2, 2>()).eigenvalues()(1);
  if (!(meas_var > 0)) return false;
  const double total = tilt_var_ + meas_var;
  if (!(angle * angle <= o_.vertical_gate_chi2 * total)) {
    ++vertical_rejections_;
    return false;
  }
  const double w = tilt_var_ / total;
  if (angle > 1e-12) {
    if (step_coupling_valid_) {
      // The part of the correction this frame's VO step can own moves its
      // camera-centre step along the step's rotation/translation correlation.
      const double owned = std::min(w * angle, o_.vertical_coupling_max_sigma * std::sqrt(step_tilt_var_));
      Vec3 dp = step_position_per_rotation_ * (owned * delta.normalized());
      const double max_dp = std::tan(DegToRad(o_.vertical_coupling_max_turn_deg)) * step_length_m_;
      if (dp.norm() > max_dp) dp *= max_dp / dp.norm();
      x_.head<3>() += dp;
      step_coupling_valid_ = false;
    }
    const Mat3 W_new = Eigen::AngleAxisd(w * angle, delta.normalized()).toRotationMatrix() * W;
    const YawPitchRoll ypr = YawPitchRollFromWorldFromBody(W_new * body_from_cam_.transpose());
    pitch_deg_ = ypr.pitch_deg;
    roll_deg_ = ypr.roll_deg;
  }
  tilt_var_ = std::min(tilt_var_, std::max(tilt_var_ * (1.0 - w), meas_var));
  ++vertical_updates_;
  return true;
}

bool Tracker::UpdateMagnetometer(double mag_yaw_deg) {
  if (state_ != TrackState::kTracking || !std::isfinite(mag_yaw_deg)) return false;
  const double r = DegToRad(o_.mag_noise_deg);
  const double nu = WrapRad(DegToRad(mag_yaw_deg) - x_(3) - x_(5));
  Vec6 h = Vec6::Zero();
  h(3) = 1;
  h(5) = 1;
  double S = h.dot(P_ * h) + r * r;
  if (!(nu * nu / S <= o_.mag_gate_chi2)) {
    if (o_.mag_streak_reset <= 0) return false;
    mag_streak_nu_[mag_streak_ % kMaxMagStreak] = nu;
    ++mag_streak_;
    if (mag_streak_ < o_.mag_streak_reset) return false;
    double mean = 0;
    for (int i = 0; i < o_.mag_streak_reset; ++i) mean += mag_streak_nu_[(mag_streak_ - 1 - i) % kMaxMagStreak];
    mean /= o_.mag_streak_reset;
    for (int i = 0; i < o_.mag_streak_reset; ++i)
      if (std::abs(mag_streak_nu_[(mag_streak_ - 1 - i) % kMaxMagStreak] - mean) > 3 * r) return false;
    // They agree: the track's yaw is off by about their mean.
    P_(3, 3) += mean * mean;
    S = h.dot(P_ * h) + r * r;
  }
  mag_streak_ = 0;
  const Vec6 Ph = P_ * h;
  const Vec6 K = Ph / S;
  x_ += K * nu;
  x_(3) = WrapRad(x_(3));
  const Mat6 IKH = Mat6::Identity() - K * h.transpose();
  P_ = IKH * P_ * IKH.transpose() + (r * r) * K * K.transpose();
  P_ = 0.5 * (P_ + P_.transpose());
  bias_known_ = true;
  bias_rad_ = x_(5);
  bias_var_ = P_(5, 5);
  return true;
}

}  // namespace mavloc
