#include "runtime/mavlink/publisher.h"

#include <chrono>
#include <cmath>
#include <limits>

#include <Eigen/Eigenvalues>

#include "runtime/localizer.h"
#include "runtime/odometry.h"

namespace mavloc::mavlink {
namespace {

constexpr double kJumpChi2 = 14.16;            // chi-square 3 dof at 3 sigma (99.73%)
constexpr double kVelocitySigmaFloor = 0.2;    // m/s: the VO step's own noise, which the filter does not estimate
constexpr int kTrackerScaleState = 4;          // Tracker state index of the VO scale
constexpr double kGpsEpochUnixS = 315964800;   // 1980-01-06 00:00:00 UTC
constexpr double kGpsLeapSeconds = 18;         // GPS - UTC since 2017-01-01
constexpr double kSecondsPerWeek = 604800;
constexpr uint8_t kGpsInputSatellites = 10;    // GPS_INPUT must say something; autopilots refuse fewer than 6
constexpr double kGpsInputUserRangeErrorM = 2; // hdop = horizontal accuracy / this

const float kNaN = std::numeric_limits<float>::quiet_NaN();

double UnixTimeOf(SteadyClock::time_point captured) {
  const auto steady_now = SteadyClock::now();
  const auto system_now = std::chrono::system_clock::now();
  const auto at = system_now - std::chrono::duration_cast<std::chrono::system_clock::duration>(steady_now - captured);
  return std::chrono::duration<double>(at.time_since_epoch()).count();
}

}  // namespace

int8_t PoseQuality(const Mat4& c, double max_position_sigma_m) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(c.topLeftCorner<3, 3>());
  const double sigma = std::sqrt(std::max(0.0, eig.eigenvalues().maxCoeff()));
  const double q = 100.0 * (1.0 - sigma / max_position_sigma_m);
  if (!std::isfinite(q)) return 1;
  return static_cast<int8_t>(std::clamp<long>(std::lround(q), 1, 100));
}

void GpsWeekTime(double unix_s, uint16_t* week, uint32_t* week_ms) {
  const double gps_s = unix_s - kGpsEpochUnixS + kGpsLeapSeconds;
  const double w = std::floor(gps_s / kSecondsPerWeek);
  *week = static_cast<uint16_t>(w);
  *week_ms = static_cast<uint32_t>(std::llround((gps_s - w * kSecondsPerWeek) * 1000.0));
}

PosePublisher::PosePublisher(MavlinkLink& link, const WorldConversion& conversion, const PublisherOptions& options)
    : link_(link), conversion_(conversion), options_(options) {}

bool PosePublisher::UpdateOrigin(const PoseRecord& record) {
  const std::optional<GeoPoint> ekf = link_.autopilot_origin();
  if (ekf && !origin_from_autopilot_) {
    const Vec3 world = conversion_.WorldFromWgs84(ekf->lat_deg, ekf->lon_deg, ekf->alt_m);
    const double convergence = GridConvergenceRad(conversion_, ekf->lat_deg, ekf->lon_deg, ekf->alt_m);
    if (world.allFinite() && std::isfinite(convergence)) {
      const bool same = origin_ && (world - origin_->origin_world).norm() <= link_.options().origin_match_m;
      origin_from_autopilot_ = true;
      if (!same) {
        const bool had = origin_.has_value();
        origin_ = LocalNed(world, ekf->lat_deg, ekf->lon_deg, ekf->alt_m, convergence);
        return had;
      }
      return false;
    }
  }
  if (origin_) return false;
  // The first pose is the origin (the autopilot has none to give).
  const Vec3& p = record.world_from_cam.position;
  const double convergence = GridConvergenceRad(conversion_, record.lat_deg, record.lon_deg, p.z());
  origin_ = LocalNed(p, record.lat_deg, record.lon_deg, p.z(), std::isfinite(convergence) ? convergence : 0.0);
  link_.AnnounceOrigin({record.lat_deg, record.lon_deg, p.z()});
  return false;
}

bool PosePublisher::Jumped(const PoseRecord& record, const Vec3& ned, const Mat6& covariance, bool new_track) const {
  if (!have_previous_) return false;
  if (new_track) return true;
  const double dt = record.t_s - previous_t_s_;
  const Vec3 predicted = previous_ned_ + previous_velocity_ * std::max(0.0, dt);
  const Vec3 d = ned - predicted;
  const Eigen::Matrix3d s = previous_position_covariance_ + covariance.topLeftCorner<3, 3>();
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(s);
  if (ldlt.info() != Eigen::Success) return false;
  return d.dot(ldlt.solve(d)) > kJumpChi2;
}

void PosePublisher::Publish(const PreparedFrame& frame, const PoseRecord& record, const TrackingStage* tracking) {
  if (!record.has_pose || record.status != PoseStatus::kOk) return;
  const bool origin_changed = UpdateOrigin(record);
  const LocalNed& origin = *origin_;
  const Mat3 world_from_body = record.world_from_cam.world_from_cam * options_.body_from_cam.transpose();
  const Vec3 ned = origin.NedFromWorld(record.world_from_cam.position);
  const Mat3 ned_from_frd = origin.NedFromFrd(world_from_body);

  const Tracker* tracker = tracking && tracking->tracker().tracking() ? &tracking->tracker() : nullptr;
  const double tilt_sigma = DegToRad(link_.options().tilt_sigma_deg);
  const double tilt_variance = tracker ? tracker->tilt_variance() : tilt_sigma * tilt_sigma;
  const Mat6 covariance = NedPoseCovariance(record.covariance, origin.convergence_rad, tilt_variance);

  Vec3 velocity_ned = Vec3::Constant(std::numeric_limits<double>::quiet_NaN());
  double velocity_variance = std::numeric_limits<double>::quiet_NaN();
  if (tracker) {
    velocity_ned = origin.ned_from_world * tracker->velocity();
    const double scale = tracker->scale();
    const double relative_scale_variance = tracker->covariance()(kTrackerScaleState, kTrackerScaleState) / (scale * scale);
    velocity_variance = velocity_ned.squaredNorm() * relative_scale_variance + kVelocitySigmaFloor * kVelocitySigmaFloor;
  }

  // A track started again after one was lost (the first start is no reset).
  const bool new_track = had_track_ && tracking && tracking->last_had_fix() &&
                         tracking->last_fix_decision() == FixDecision::kInitialised;
  if (origin_changed || Jumped(record, ned, covariance, new_track)) ++reset_counter_;
  if (tracker) had_track_ = true;

  switch (link_.options().output) {
    case OutputKind::kOdometry: SendOdometry(record, ned, ned_from_frd, covariance, velocity_ned, velocity_variance); break;
    case OutputKind::kVision: SendVision(record, ned, ned_from_frd, covariance); break;
    case OutputKind::kGps: SendGpsInput(frame, record, ned_from_frd, velocity_ned); break;
  }
  link_.NotePose();
  ++published_;
  have_previous_ = true;
  previous_t_s_ = record.t_s;
  previous_ned_ = ned;
  previous_velocity_ = velocity_ned.allFinite() ? velocity_ned : Vec3::Zero();
  previous_position_covariance_ = covariance.topLeftCorner<3, 3>();
}

void PosePublisher::SendOdometry(const PoseRecord& record, const Vec3& ned, const Mat3& ned_from_frd,
                                 const Mat6& covariance, const Vec3& velocity_ned, double velocity_variance) {
  Odometry m;
  m.time_usec = static_cast<uint64_t>(std::llround(std::max(0.0, record.t_s) * 1e6));
  m.frame_id = kMavFrameLocalFrd;
  m.child_frame_id = kMavFrameBodyFrd;
  m.x = static_cast<float>(ned.x());
  m.y = static_cast<float>(ned.y());
  m.z = static_cast<float>(ned.z());
  Quat q(ned_from_frd);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1;
  m.q[0] = static_cast<float>(q.w());
  m.q[1] = static_cast<float>(q.x());
  m.q[2] = static_cast<float>(q.y());
  m.q[3] = static_cast<float>(q.z());
  // child_frame_id BODY_FRD: the velocity in body axes.
  const Vec3 v_frd = ned_from_frd.transpose() * velocity_ned;
  m.vx = static_cast<float>(v_frd.x());
  m.vy = static_cast<float>(v_frd.y());
  m.vz = static_cast<float>(v_frd.z());
  m.rollspeed = m.pitchspeed = m.yawspeed = kNaN;  // not estimated
  UpperTriangle(covariance, m.pose_covariance);
  for (float& v : m.velocity_covariance) v = 0;
  if (std::isfinite(velocity_variance)) {
    // Upper-triangle diagonal entries of (vx, vy, vz); the angular rates are unknown.
    m.velocity_covariance[0] = m.velocity_covariance[6] = m.velocity_covariance[11] =
        static_cast<float>(velocity_variance);
    m.velocity_covariance[15] = m.velocity_covariance[18] = m.velocity_covariance[20] = kNaN;
  } else {
    m.velocity_covariance[0] = kNaN;  // the definition's "unknown"
  }
  m.reset_counter = reset_counter_;
  m.estimator_type = kMavEstimatorTypeVision;
  m.quality = PoseQuality(record.covariance, options_.max_position_sigma_m);
  link_.Send(m);
}

void PosePublisher::SendVision(const PoseRecord& record, const Vec3& ned, const Mat3& ned_from_frd,
                               const Mat6& covariance) {
  VisionPositionEstimate m;
  m.usec = static_cast<uint64_t>(std::llround(std::max(0.0, record.t_s) * 1e6));
  m.x = static_cast<float>(ned.x());
  m.y = static_cast<float>(ned.y());
  m.z = static_cast<float>(ned.z());
  const Vec3 rpy = RollPitchYawFromNedFrd(ned_from_frd);
  m.roll = static_cast<float>(rpy.x());
  m.pitch = static_cast<float>(rpy.y());
  m.yaw = static_cast<float>(rpy.z());
  UpperTriangle(covariance, m.covariance);
  m.reset_counter = reset_counter_;
  link_.Send(m);
}

void PosePublisher::SendGpsInput(const PreparedFrame& frame, const PoseRecord& record, const Mat3& ned_from_frd,
                                 const Vec3& velocity_ned) {
  GpsInput m;
  m.time_usec = static_cast<uint64_t>(std::llround(std::max(0.0, record.t_s) * 1e6));
  GpsWeekTime(UnixTimeOf(frame.captured), &m.time_week, &m.time_week_ms);
  // A global fix the tracker took (or any fix without a tracker) is a 3D
  // fix; a pose carried by the tracker between fixes is a 2D one.
  m.fix_type = record.source == PoseSource::kGlobal ? kGpsFixType3d : kGpsFixType2d;
  m.lat = static_cast<int32_t>(std::llround(record.lat_deg * 1e7));
  m.lon = static_cast<int32_t>(std::llround(record.lon_deg * 1e7));
  m.alt = static_cast<float>(record.world_from_cam.position.z());
  const Mat4& c = record.covariance;
  m.horiz_accuracy = static_cast<float>(std::sqrt(std::max(0.0, c(0, 0) + c(1, 1))));
  m.vert_accuracy = static_cast<float>(std::sqrt(std::max(0.0, c(2, 2))));
  m.hdop = static_cast<float>(m.horiz_accuracy / kGpsInputUserRangeErrorM);
  m.vdop = static_cast<float>(m.vert_accuracy / kGpsInputUserRangeErrorM);
  if (velocity_ned.allFinite()) {
    m.vn = static_cast<float>(velocity_ned.x());
    m.ve = static_cast<float>(velocity_ned.y());
    m.vd = static_cast<float>(velocity_ned.z());
    m.speed_accuracy = static_cast<float>(kVelocitySigmaFloor);
  } else {
    m.ignore_flags = kGpsInputIgnoreVelHoriz | kGpsInputIgnoreVelVert | kGpsInputIgnoreSpeedAccuracy;
  }
  m.satellites_visible = kGpsInputSatellites;
  const double yaw_deg = std::fmod(RadToDeg(RollPitchYawFromNedFrd(ned_from_frd).z()) + 360.0, 360.0);
  const long yaw_cd = std::lround(yaw_deg * 100.0) % 36000;
  m.yaw = static_cast<uint16_t>(yaw_cd == 0 ? 36000 : yaw_cd);  // 0 would mean "no yaw"
  link_.Send(m);
}

}  // namespace mavloc::mavlink
