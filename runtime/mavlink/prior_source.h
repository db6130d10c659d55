// A frame source whose frames take their priors from the autopilot: the
// GPS fix, the heading and the height above ground that a flight folder's
// frames.csv gives (gps_lat/lon/height, mag_yaw_deg, agl_m), from
// GPS_RAW_INT (or GLOBAL_POSITION_INT), ATTITUDE and a downward
// DISTANCE_SENSOR, paired with each frame by time. A value the wrapped
// source already has (frames.csv) is kept; the link fills only what is
// missing, so a live V4L2 run needs no log file.
//
// Pairing: a live frame's capture time is taken into the autopilot's clock
// (runtime/mavlink/link.h); a recorded frame's t_s is taken as the
// autopilot's time since boot (a replay against an autopilot or simulator
// that plays the same flight). The frame waits for the autopilot's clock
// to pass its time by prior_margin_s (LinkOptions live_prior_wait_s,
// replay_prior_wait_s; a live frame by default takes the samples at hand),
// never on a silent link.
//
// Heading: ATTITUDE's yaw is from true north, mag_yaw_deg from grid north;
// the difference is the meridian convergence at the first GPS position.
#pragma once

#include <memory>
#include <string>

#include "runtime/frame_source.h"
#include "runtime/mavlink/link.h"
#include "runtime/mavlink/local_ned.h"

namespace mavloc::mavlink {

struct PriorCounters {
  long long frames = 0, gps = 0, yaw = 0, agl = 0;
};

class LinkPriorSource : public FrameSource {
 public:
  LinkPriorSource(std::unique_ptr<FrameSource> inner, MavlinkLink& link, const WorldConversion& conversion);

  FrameRead Next(Frame* frame) override;
  std::string Describe() const override;
  const CameraInfo* camera() const override { return inner_->camera(); }
  long long expected_frames() const override { return inner_->expected_frames(); }
  bool live() const override { return inner_->live(); }

  const PriorCounters& counters() const { return counters_; }

 private:
  void FillPriors(Frame* frame);

  std::unique_ptr<FrameSource> inner_;
  MavlinkLink& link_;
  const WorldConversion& conversion_;
  bool convergence_known_ = false;
  double convergence_rad_ = 0;
  PriorCounters counters_;
};

}  // namespace mavloc::mavlink
