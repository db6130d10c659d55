#include "runtime/odometry.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "runtime/localizer.h"
#include "runtime/profile_bindings.h"

namespace mavloc {
namespace {

constexpr float kNoDepth = std::numeric_limits<float>::quiet_NaN();
constexpr double kTiltCheckChi2 = 11.83;  // 2 dof, 3 sigma (99.73%)

// The VO's own stream, distinct from the Localizer's (seed, frame_id) one.
uint64_t OdometrySeed(uint64_t seed, long long frame_id) {
  uint64_t s = (seed + 0x5851F42D4C957F2Dull) ^ (static_cast<uint64_t>(frame_id) * 0x9E3779B97F4A7C15ull);
  RandomU64(s);
  return s;
}

MatcherOptions OdometryMatcherOptions(const OdometryOptions& o, int capacity) {
  MatcherOptions m;
  m.kernel = o.match_kernel;
  m.descriptor_bytes = kDescriptorStrideBytes;  // padding is zero on both sides: any feature type
  m.ratio = o.match_ratio;
  m.mutual_check = true;
  m.max_distance_bits = o.match_max_distance_bits;
  m.max_query = std::max(1, capacity);
  m.max_db_per_cutout = std::max(1, capacity);
  return m;
}

}  // namespace

std::string OdometryOptions::Check() const {
  if (!(match_ratio > 0 && match_ratio <= 1)) return "vo match_ratio must be in (0, 1]";
  if (match_max_distance_bits < 1) return "vo match_max_distance_bits must be >= 1";
  if (!(max_flow_px > 0)) return "vo max_flow_px must be > 0";
  if (min_matches < 5) return "vo min_matches must be >= 5";
  if (!(max_frame_gap_s > 0)) return "vo max_frame_gap_s must be > 0";
  if (min_shared_points < 3) return "vo min_shared_points must be >= 3";
  if (!(max_step_ratio > 1)) return "vo max_step_ratio must be > 1";
  if (!(chain_break_relative_sigma >= 0)) return "vo chain_break_relative_sigma must be >= 0";
  if (!(min_unchained_inlier_ratio >= 0 && min_unchained_inlier_ratio <= 1))
    return "vo min_unchained_inlier_ratio must be in [0, 1]";
  const std::string r = relative.Check();
  return r.empty() ? r : "vo " + r;
}

FrameOdometry::FrameOdometry(int max_keypoints, const PinholeCamera& undistorted, const OdometryOptions& options)
    : options_(options),
      camera_(undistorted),
      capacity_(std::max(1, max_keypoints)),
      matcher_(OdometryMatcherOptions(options, capacity_)),
      estimator_(capacity_),
      previous_(capacity_),
      previous_xy_(2 * static_cast<size_t>(capacity_)),
      previous_depth_(capacity_, kNoDepth),
      current_depth_(capacity_, kNoDepth),
      matches_(capacity_),
      x1_(capacity_),
      x2_(capacity_),
      match_query_(capacity_),
      match_db_(capacity_),
      inlier_mask_(capacity_),
      ratios_(capacity_) {
  options_.relative.focal_px = 0.5 * (camera_.fx + camera_.fy);
}

void FrameOdometry::Reset() {
  have_previous_ = false;
  previous_depths_valid_ = false;
  previous_motion_valid_ = false;
}

VoIncrement FrameOdometry::Process(const FeatureSet& features, double t_s, SteadyTime deadline, uint64_t& rng,
                                   const VerticalPair* vertical) {
  info_ = OdometryInfo{};
  VoIncrement vo;
  const int n_cur = std::min(features.size(), capacity_);
  std::fill(current_depth_.begin(), current_depth_.begin() + n_cur, kNoDepth);
  bool depths_valid_next = false;
  bool motion_valid_next = false;
  const double dt = t_s - previous_t_s_;
  const bool usable = have_previous_ && dt >= 0 && dt <= options_.max_frame_gap_s && previous_.size() >= 5 &&
                      n_cur >= 5 && previous_.type() == features.type();
  if (usable) {
    DescriptorSpan span;
    span.data = previous_.descriptors();
    span.count = previous_.size();
    span.stride_bytes = kDescriptorStrideBytes;
    span.xy = previous_xy_.data();
    const MatchReport mr = matcher_.Match(features.descriptors(), n_cur, kDescriptorStrideBytes, &span, 1,
                                          matches_.data(), capacity_, deadline);
    const Keypoint* cur = features.keypoints();
    const Keypoint* prev = previous_.keypoints();
    const double max_flow2 = options_.max_flow_px * options_.max_flow_px;
    int m = 0;
    for (int k = 0; k < mr.matches; ++k) {
      const DescriptorMatch& dm = matches_[static_cast<size_t>(k)];
      const Keypoint& a = prev[dm.db];
      const Keypoint& b = cur[dm.query];
      const double fx = b.x - a.x, fy = b.y - a.y;
      if (fx * fx + fy * fy > max_flow2) continue;
      x1_[static_cast<size_t>(m)] = Vec2((a.x - camera_.cx) / camera_.fx, (a.y - camera_.cy) / camera_.fy);
      x2_[static_cast<size_t>(m)] = Vec2((b.x - camera_.cx) / camera_.fx, (b.y - camera_.cy) / camera_.fy);
      match_query_[static_cast<size_t>(m)] = dm.query;
      match_db_[static_cast<size_t>(m)] = dm.db;
      ++m;
    }
    info_.matches = m;
    if (m >= options_.min_matches) {
      RelativeMotion prior;  // identity rotation, no translation: "turned little"
      prior.translation.setZero();
      if (previous_motion_valid_) prior = previous_motion_;
      const RelativePoseResult res = estimator_.Estimate(x1_.data(), x2_.data(), m, options_.relative, deadline, rng,
                                                         inlier_mask_.data(), &prior, vertical);
      info_.status = res.status;
      info_.vertical_used = res.vertical_used;
      info_.ambiguous = res.ambiguous;
      info_.inliers = res.num_inliers;
      if (res.status == RelativePoseStatus::kOk) {
        const Mat3& R = res.motion.rotation;
        const Vec3& t = res.motion.translation;
        int shared = 0;
        const double sin_min_parallax = std::sin(DegToRad(options_.min_parallax_deg));
        for (int i = 0; i < m; ++i) {
          if (!inlier_mask_[static_cast<size_t>(i)]) continue;
          double d1 = 0, d2 = 0;
          const Vec3 h1(x1_[static_cast<size_t>(i)].x(), x1_[static_cast<size_t>(i)].y(), 1.0);
          const Vec3 h2(x2_[static_cast<size_t>(i)].x(), x2_[static_cast<size_t>(i)].y(), 1.0);
          if (!TriangulateDepths(R, t, h1, h2, &d1, &d2) || !(d1 > 0) || !(d2 > 0)) continue;
          // Depths from nearly parallel rays are too noisy (and skewed) for the ratio.
          const Vec3 r1 = R * h1;
          if (r1.cross(h2).norm() < sin_min_parallax * r1.norm() * h2.norm()) continue;
          current_depth_[static_cast<size_t>(match_query_[static_cast<size_t>(i)])] = static_cast<float>(d2);
          const float before = previous_depth_[static_cast<size_t>(match_db_[static_cast<size_t>(i)])];
          if (previous_depths_valid_ && std::isfinite(before)) ratios_[static_cast<size_t>(shared++)] = before / static_cast<float>(d1);
        }
        info_.shared_points = shared;
        double ratio = 1, rel_var = options_.chain_break_relative_sigma * options_.chain_break_relative_sigma;
        bool kept = false;
        if (shared >= options_.min_shared_points) {
          float* r = ratios_.data();
          std::nth_element(r, r + shared / 2, r + shared);
          const double med = r[shared / 2];
          if (med >= 1.0 / options_.max_step_ratio && med <= options_.max_step_ratio) {
            for (int i = 0; i < shared; ++i) r[i] = std::abs(r[i] - static_cast<float>(med));
            std::nth_element(r, r + shared / 2, r + shared);
            const double mad = r[shared / 2];
            const double rel_sigma = 1.4826 * mad / med / std::sqrt(static_cast<double>(shared));
            ratio = med;
            // The points share the motions' errors: a wrong translation
            // direction biases every depth alike, so the directions'
            // uncertainty of both steps adds to the ratio's own spread.
            const double t_var = res.covariance_valid ? res.translation_covariance.trace() : 0.01;
            rel_var = rel_sigma * rel_sigma + t_var + previous_translation_var_;
            kept = true;
          }
        }
        // Fused in the log domain with constant speed (the drone's speed
        // changes little between frames): one bad three-view ratio (a
        // wrong planar twin, few shared points) must not rescale the rest
        // of the chain.
        const double cv_ratio = previous_step_dt_s_ > 0 && dt > 0 ? dt / previous_step_dt_s_ : 1.0;
        const double var_cv = options_.speed_change_sigma * options_.speed_change_sigma;
        const double var_obs = rel_var + options_.ratio_floor_sigma * options_.ratio_floor_sigma;
        // An observed ratio far from constant speed is taken for a failure
        // of the three-view estimate (gate 2.5 sigma), not a real change.
        if (kept && std::abs(std::log(ratio / cv_ratio)) > 2.5 * std::sqrt(var_obs + var_cv)) {
          kept = false;
          rel_var = options_.chain_break_relative_sigma * options_.chain_break_relative_sigma;
        }
        if (kept) {
          const double w = var_cv / (var_obs + var_cv);
          ratio = std::exp(w * std::log(ratio) + (1 - w) * std::log(cv_ratio));
          rel_var = var_obs * var_cv / (var_obs + var_cv);
        } else {
          ratio = cv_ratio;
        }
        const double step = previous_step_vo_ * ratio;
        info_.chain_kept = kept;
        if (!kept && res.num_inliers < options_.min_unchained_inlier_ratio * m) {
          // Neither the step nor its depths: vo stays invalid, and the next
          // frame starts a new chain (depths_valid_next stays false). The
          // motion before it stays the prior that resolves the next step's
          // planar twin (without it, "turned little" picked the wrong twin
          // in zurich flight_07's turn: 35 deg of yaw in three frames).
          info_.distrusted = true;
          motion_valid_next = previous_motion_valid_;
        } else {
          info_.step_ratio = step / previous_step_vo_;
          vo.rotation_valid = true;
          vo.translation_valid = true;
          vo.cam2_from_cam1 = R;
          const Vec3 c = -(R.transpose() * t);
          vo.cam2_in_cam1 = step * c;
          if (res.covariance_valid) {
            vo.rotation_covariance = res.covariance.topLeftCorner<3, 3>();
            vo.cam2_in_cam1_covariance = step * step * (R.transpose() * res.translation_covariance * R);
            Mat3 k;
            if (CentreMotionPerRotation(res, &k)) vo.cam2_in_cam1_per_rotation = step * k;
          } else {
            const double r = DegToRad(0.5);
            vo.rotation_covariance = r * r * Mat3::Identity();
            vo.cam2_in_cam1_covariance = 0.01 * step * step * Mat3::Identity();
          }
          vo.scale_relative_variance = rel_var;
          previous_step_vo_ = step;
          previous_step_dt_s_ = dt;
          depths_valid_next = true;
          motion_valid_next = true;
          previous_motion_ = res.motion;
          previous_translation_var_ = res.covariance_valid ? res.translation_covariance.trace() : 0.01;
        }
      } else if (res.status == RelativePoseStatus::kNoParallax) {
        vo.rotation_valid = true;
        vo.cam2_from_cam1 = res.motion.rotation;
        if (res.covariance_valid) vo.rotation_covariance = res.covariance.topLeftCorner<3, 3>();
        motion_valid_next = true;
        previous_motion_.rotation = res.motion.rotation;
        previous_motion_.translation.setZero();
      }
    }
  }

  // This frame becomes the previous one.
  previous_.Clear(features.type());
  const Keypoint* kp = features.keypoints();
  for (int i = 0; i < n_cur; ++i) {
    previous_.Push(kp[i], features.descriptor(i), kDescriptorStrideBytes);
    previous_xy_[2 * static_cast<size_t>(i)] = kp[i].x;
    previous_xy_[2 * static_cast<size_t>(i) + 1] = kp[i].y;
  }
  std::swap(previous_depth_, current_depth_);
  previous_depths_valid_ = depths_valid_next;
  previous_motion_valid_ = motion_valid_next;
  previous_t_s_ = t_s;
  have_previous_ = true;
  return vo;
}

bool FixTiltAgreesWithVertical(const Pose& fix, double fix_yaw_var_deg2, const VerticalEstimate& vertical,
                               double fix_tilt_sigma_rad) {
  if (!vertical.valid) return true;
  const Vec3 fix_up = fix.world_from_cam.transpose() * Vec3::UnitZ();
  const double angle = std::acos(std::clamp(fix_up.dot(vertical.up_in_cam), -1.0, 1.0));
  const double yaw_var = DegToRad(1.0) * DegToRad(1.0) * std::max(0.0, fix_yaw_var_deg2);
  const double var = vertical.sigma_rad * vertical.sigma_rad + yaw_var + fix_tilt_sigma_rad * fix_tilt_sigma_rad;
  return angle * angle <= kTiltCheckChi2 * var;
}

OdometryOptions OdometryOptionsFromProfile(const RuntimeProfile& p) {
  OdometryOptions o = OptionsFromProfile<OdometryOptions>(p);
  o.match_kernel = MatcherKernelFromName(p.match_kernel);
  // The threshold is taken as 3 sigma of the Sampson residual: the
  // Jacobian covariance is consistent then (tests/tracking_test.cpp).
  o.relative.sigma_px = p.vo_max_error_px / 3.0;
  o.relative.ransac.max_iterations = p.vo_max_ransac_iterations;
  o.relative.ransac.min_iterations = std::min(o.relative.ransac.min_iterations, p.vo_max_ransac_iterations);
  o.relative.ransac.confidence = 0.99;
  o.min_matches = std::max(p.vo_min_inliers, 5);
  return o;
}

TrackingStage::TrackingStage(const RuntimeProfile& profile, const CameraInfo& camera,
                             const PinholeCamera& undistorted, const TileGeoTransform& geo_transform)
    : seed_(profile.seed),
      feeds_prior_(profile.tracker_prior),
      use_vertical_(profile.tracker_vertical),
      vo_vertical_(profile.vo_vertical),
      fix_tilt_sigma_rad_(DegToRad(profile.fix_tilt_sigma_deg)),
      min_inliers_(profile.min_inliers),
      undistorted_(undistorted),
      nominal_up_in_cam_((WorldFromBody(YawPitchRoll{}) * camera.body_from_cam).transpose() * Vec3::UnitZ()),
      geo_transform_(geo_transform),
      odometry_(profile.max_keypoints, undistorted, OdometryOptionsFromProfile(profile)),
      tracker_(OptionsFromProfile<TrackerOptions>(profile), camera.body_from_cam) {}

void TrackingStage::RunOdometry(const PreparedFrame& frame, StageTimes* times) {
  StageClock clock;
  vo_ = VoIncrement{};
  vo_ran_ = true;
  // The frame's vertical vanishing point, searched around the previous
  // frame's (the up in camera axes changes only with the tilt, not the
  // yaw), else the track's, else a level body's.
  last_vertical_ = VerticalEstimate{};
  // The front end sampled edges only if the profile uses the vanishing point
  // (RuntimeProfile::UsesVanishingPoint).
  if (!frame.bad && frame.vertical_edges.count > 0) {
    Vec3 predicted = nominal_up_in_cam_;
    double gate = DegToRad(15.0);
    if (previous_vertical_.valid) {
      predicted = previous_vertical_.up_in_cam;
      gate = 3.0 * previous_vertical_.sigma_rad + DegToRad(5.0);
    } else if (tracker_.tracking()) {
      predicted = tracker_.predicted_up_in_cam();
      gate = tracker_.vertical_search_gate_rad() + DegToRad(5.0);
    }
    last_vertical_ = vertical_.Estimate(frame.vertical_edges, undistorted_, predicted, gate);
  }
  if (frame.bad || frame.over_budget || frame.features.size() == 0) {
    odometry_.Reset();
  } else {
    uint64_t rng = OdometrySeed(seed_, frame.frame_id);
    VerticalPair pair;
    const bool have_pair = vo_vertical_ && previous_vertical_.valid && last_vertical_.valid;
    if (have_pair) {
      pair.up1 = previous_vertical_.up_in_cam;
      pair.cov1 = previous_vertical_.covariance;
      pair.up2 = last_vertical_.up_in_cam;
      pair.cov2 = last_vertical_.covariance;
    }
    vo_ = odometry_.Process(frame.features, frame.t_s, frame.deadline.at, rng, have_pair ? &pair : nullptr);
  }
  previous_vertical_ = last_vertical_;
  clock.Lap(times, Stage::kOdometry);
}

std::string TrackingStage::Summary() const {
  const int accepted = fix_decisions(FixDecision::kAccepted), rejected = fix_decisions(FixDecision::kRejected);
  const int started = fix_decisions(FixDecision::kInitialised), pending = fix_decisions(FixDecision::kPending);
  const Tracker& t = tracker_;
  char line[512];
  std::snprintf(line, sizeof line,
                "fixes %d: %d accepted, %d started a track, %d kept to start one, %d rejected (%d on their height "
                "alone, %d by the GPS height check); %d refused for their tilt; VO steps: %d undone for a fix, %d "
                "not used for turning back; vanishing point: %d applied, %d gated out",
                accepted + rejected + started + pending, accepted, started, pending, rejected,
                t.height_gate_rejections(), t.height_rejections(), tilt_rejections_, t.vo_steps_undone(),
                t.vo_steps_refused(), t.vertical_updates(), t.vertical_rejections());
  return line;
}

void TrackingStage::Fuse(const PreparedFrame& frame, PoseRecord* record, StageTimes* times) {
  StageClock clock;
  if (!vo_ran_) {
    vo_ = VoIncrement{};
    last_vertical_ = VerticalEstimate{};
  }
  vo_ran_ = false;
  tracker_.Predict(frame.t_s, vo_);
  // A frame that could not be read is reported as bad_frame, never with the
  // predicted pose: an autopilot must not take a prediction for a measurement.
  last_vertical_applied_ = false;
  last_had_fix_ = false;
  last_decision_ = FixDecision::kPending;
  if (!frame.bad) UpdateAndWriteRecord(frame, record);
  const double before = (*times)[Stage::kTracking];
  clock.Lap(times, Stage::kTracking);
  record->ms += (*times)[Stage::kTracking] - before;
}

void TrackingStage::UpdateAndWriteRecord(const PreparedFrame& frame, PoseRecord* record) {
  if (use_vertical_ && last_vertical_.valid)
    last_vertical_applied_ = tracker_.UpdateVertical(last_vertical_.up_in_cam, last_vertical_.covariance);
  last_had_fix_ = record->status == PoseStatus::kOk && record->source == PoseSource::kGlobal && record->has_pose;
  // The tilt check while tracking: a refused fix leaves the frame its
  // tracked pose. Before a track exists a refused fix leaves the frame
  // without any pose, and the vanishing point of one frame is wrong now and
  // then, so there only a weak fix (fewer than twice min_inliers) is
  // checked: tiny's first fix, 13-16 inliers, 10 deg off in tilt, is
  // refused; its frame 4, 42 inliers and 1.5 deg off, which the vanishing
  // point contradicted, is kept.
  const bool weak_fix = record->inliers < 2 * min_inliers_;
  if (last_had_fix_ && fix_tilt_sigma_rad_ > 0 && last_vertical_.valid && (tracker_.tracking() || weak_fix) &&
      !FixTiltAgreesWithVertical(record->world_from_cam, record->covariance(3, 3), last_vertical_,
                                 fix_tilt_sigma_rad_)) {
    record->status = PoseStatus::kImplausible;  // rewritten below with the tracked pose
    record->has_pose = false;
    last_had_fix_ = false;
    ++tilt_rejections_;
  }
  if (last_had_fix_) {
    Vec3 gps = Vec3::Zero();  // read only when have_gps
    const bool have_gps = GpsFixInWorld(geo_transform_, frame, &gps) == GpsFix::kInTile;
    if (!frame.gps_height_m) gps(2) = std::numeric_limits<double>::quiet_NaN();  // no height check then
    last_decision_ = tracker_.UpdateFix(record->world_from_cam, record->covariance, have_gps ? &gps : nullptr);
    ++fix_decisions_[static_cast<int>(last_decision_)];
  }
  if (frame.mag_yaw_deg) tracker_.UpdateMagnetometer(*frame.mag_yaw_deg);
  Vec3 llh = Vec3::Zero();
  // A tracked pose outside the tile's extent has no lat/lon: the tile cannot vouch for it.
  if (tracker_.tracking() && !geo_transform_.Wgs84FromWorld(tracker_.world_from_cam().position, &llh)) {
    record->has_pose = false;
    record->status = PoseStatus::kImplausible;
    record->source = PoseSource::kNone;
  } else if (tracker_.tracking()) {
    const bool applied =
        last_had_fix_ && (last_decision_ == FixDecision::kAccepted || last_decision_ == FixDecision::kInitialised);
    const Pose pose = tracker_.world_from_cam();
    record->has_pose = true;
    record->status = PoseStatus::kOk;
    record->source = applied ? PoseSource::kGlobal : PoseSource::kTracked;
    record->world_from_cam = pose;
    record->lat_deg = llh.x();
    record->lon_deg = llh.y();
    record->yaw_deg = WrapDeg180(tracker_.yaw_deg());
    record->covariance = tracker_.EnuYawCovariance();
    if (!applied) {
      record->inliers = 0;
      record->cutout.clear();
    }
  }
}

}  // namespace mavloc
