#include "runtime/mavlink/autopilot_link.h"

#include <cstdio>

#include "common/error.h"

namespace mavloc::mavlink {

AutopilotLink::AutopilotLink(const AutopilotLinkArgs& args, const TileGeoTransform& geo_transform,
                             double max_position_sigma_m, const CameraInfo& camera)
    : conversion_(geo_transform) {
  LinkOptions options;
  if (!ParseOutputKind(args.output, &options.output))
    throw InputError(args.spec, "--mavlink-out must be odometry, vision or gps, not '" + args.output + "'");
  options.system_id = args.system_id;
  options.component_id = args.component_id;
  link_ = std::make_unique<MavlinkLink>(OpenTransport(args.spec), options);
  PublisherOptions publish;
  publish.max_position_sigma_m = max_position_sigma_m;
  publish.body_from_cam = camera.body_from_cam;
  publisher_ = std::make_unique<PosePublisher>(*link_, conversion_, publish);
  link_->Start();
  std::fprintf(stderr, "mavloc-localize: mavlink on %s, sending %s as system %s, component %d\n",
               link_->describe().c_str(), ToString(options.output),
               args.system_id > 0 ? std::to_string(args.system_id).c_str() : "(the autopilot's, else 1)",
               args.component_id);
}

AutopilotLink::~AutopilotLink() {
  if (link_) link_->Stop();
}

std::unique_ptr<FrameSource> AutopilotLink::WrapSource(std::unique_ptr<FrameSource> source) {
  auto wrapped = std::make_unique<LinkPriorSource>(std::move(source), *link_, conversion_);
  priors_ = wrapped.get();
  return wrapped;
}

void AutopilotLink::Finish() {
  link_->Stop();
  std::fprintf(stderr, "mavloc-localize: mavlink: %s\n", link_->Summary().c_str());
  if (priors_) {
    const PriorCounters& c = priors_->counters();
    std::fprintf(stderr, "mavloc-localize: mavlink: priors from the autopilot for %lld frames: gps %lld, yaw %lld, agl %lld\n",
                 c.frames, c.gps, c.yaw, c.agl);
  }
  const std::optional<LocalNed>& o = publisher_->origin();
  if (o)
    std::fprintf(stderr,
                 "mavloc-localize: mavlink: %lld poses sent, local origin %.7f %.7f %.2f m (convergence %.4f deg), "
                 "reset counter %d\n",
                 publisher_->published(), o->origin_lat_deg, o->origin_lon_deg, o->origin_alt_m,
                 RadToDeg(o->convergence_rad), publisher_->reset_counter());
}

}  // namespace mavloc::mavlink
