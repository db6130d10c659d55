// Sends every frame's pose (status ok, global or tracked) to the autopilot
// as ODOMETRY, VISION_POSITION_ESTIMATE or GPS_INPUT (docs/companion.md
// lists every field). Runs on the solver thread inside the pipeline
// (runtime/pose_output.h); the message leaves within the Publish call.
//
// Local origin: the autopilot's EKF origin if it has reported one
// (GPS_GLOBAL_ORIGIN) by the first pose; else the first pose's position,
// announced with SET_GPS_GLOBAL_ORIGIN so that an autopilot without GPS
// takes it. An EKF origin reported later that differs from the one in use
// by more than origin_match_m replaces it (and counts as a reset).
//
// reset_counter (ODOMETRY, VISION_POSITION_ESTIMATE) goes up when the
// pose jumps: the tracker started a new track after losing one, the
// origin changed, or the position moved from the previous pose's
// (predicted with its velocity) by more than the 3-dof 3-sigma gate of both
// covariances.
#pragma once

#include <optional>

#include "common/dataset_io.h"
#include "runtime/mavlink/link.h"
#include "runtime/mavlink/local_ned.h"
#include "runtime/pose_output.h"

namespace mavloc::mavlink {

struct PublisherOptions {
  double max_position_sigma_m = 10;  // the profile's: quality 0 at this position 1-sigma, 100 at zero
  Mat3 body_from_cam = BodyFromCamDefault();
};

// The quality 1..100 of a fix: 100 (1 - sigma / max_sigma), sigma the
// largest position axis's 1-sigma.
int8_t PoseQuality(const Mat4& enu_yaw_covariance, double max_position_sigma_m);

// GPS week and milliseconds of the week of a UTC time (UNIX seconds),
// with the 18 leap seconds of GPS time since 2017.
void GpsWeekTime(double unix_s, uint16_t* week, uint32_t* week_ms);

class PosePublisher : public PoseOutput {
 public:
  PosePublisher(MavlinkLink& link, const WorldConversion& conversion, const PublisherOptions& options);

  void Publish(const PreparedFrame& frame, const PoseRecord& record, const TrackingStage* tracking) override;

  long long published() const { return published_; }
  int reset_counter() const { return reset_counter_; }
  const std::optional<LocalNed>& origin() const { return origin_; }

 private:
  // The origin in use for this pose (chosen, or replaced by the autopilot's); true if it changed.
  bool UpdateOrigin(const PoseRecord& record);
  bool Jumped(const PoseRecord& record, const Vec3& ned, const Mat6& covariance, bool new_track) const;
  void SendOdometry(const PoseRecord& record, const Vec3& ned, const Mat3& ned_from_frd, const Mat6& covariance,
                    const Vec3& velocity_ned, double velocity_variance);
  void SendVision(const PoseRecord& record, const Vec3& ned, const Mat3& ned_from_frd, const Mat6& covariance);
  void SendGpsInput(const PreparedFrame& frame, const PoseRecord& record, const Mat3& ned_from_frd,
                    const Vec3& velocity_ned);

  MavlinkLink& link_;
  const WorldConversion& conversion_;
  PublisherOptions options_;
  std::optional<LocalNed> origin_;
  bool origin_from_autopilot_ = false;
  bool had_track_ = false;  // the tracker has tracked during this run
  uint8_t reset_counter_ = 0;
  long long published_ = 0;
  // The previous pose sent, for the jump test.
  bool have_previous_ = false;
  double previous_t_s_ = 0;
  Vec3 previous_ned_ = Vec3::Zero();
  Vec3 previous_velocity_ = Vec3::Zero();
  Eigen::Matrix3d previous_position_covariance_ = Eigen::Matrix3d::Zero();
};

}  // namespace mavloc::mavlink
