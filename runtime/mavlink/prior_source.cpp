#include "runtime/mavlink/prior_source.h"

#include <cmath>

namespace mavloc::mavlink {

LinkPriorSource::LinkPriorSource(std::unique_ptr<FrameSource> inner, MavlinkLink& link,
                                 const WorldConversion& conversion)
    : inner_(std::move(inner)), link_(link), conversion_(conversion) {}

std::string LinkPriorSource::Describe() const {
  return inner_->Describe() + ", priors from the autopilot on " + link_.describe();
}

FrameRead LinkPriorSource::Next(Frame* frame) {
  const FrameRead read = inner_->Next(frame);
  if (read != FrameRead::kEnd) FillPriors(frame);
  return read;
}

void LinkPriorSource::FillPriors(Frame* frame) {
  ++counters_.frames;
  const bool live = inner_->live();
  const std::optional<double> t = live ? link_.AutopilotTimeOf(frame->captured) : std::optional<double>(frame->t_s);
  if (!t) return;  // nothing time-stamped from the autopilot yet
  const LinkOptions& o = link_.options();
  const AutopilotPriors p = link_.PriorsAt(*t, live ? o.live_prior_wait_s : o.replay_prior_wait_s);
  if (!frame->gps_lat_deg && p.lat_deg && p.lon_deg) {
    frame->gps_lat_deg = p.lat_deg;
    frame->gps_lon_deg = p.lon_deg;
    if (!frame->gps_height_m && p.alt_m) frame->gps_height_m = p.alt_m;
    ++counters_.gps;
  }
  if (!convergence_known_ && frame->gps_lat_deg && frame->gps_lon_deg) {
    const double c = GridConvergenceRad(conversion_, *frame->gps_lat_deg, *frame->gps_lon_deg,
                                        frame->gps_height_m.value_or(0.0));
    if (std::isfinite(c)) {
      convergence_rad_ = c;
      convergence_known_ = true;
    }
  }
  if (!frame->mag_yaw_deg && p.true_yaw_rad) {
    frame->mag_yaw_deg = WrapDeg180(RadToDeg(*p.true_yaw_rad + convergence_rad_));
    ++counters_.yaw;
  }
  if (!frame->agl_m && p.agl_m) {
    frame->agl_m = p.agl_m;
    ++counters_.agl;
  }
}

}  // namespace mavloc::mavlink
