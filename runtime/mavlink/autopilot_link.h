// mavloc-localize's link to the autopilot in one piece (--mavlink ...): the
// transport and link, the prior source around the camera frames and the
// pose publisher the pipeline feeds. See docs/companion.md.
#pragma once

#include <memory>
#include <string>

#include "common/dataset_io.h"
#include "common/geo_transform.h"
#include "runtime/frame_source.h"
#include "runtime/mavlink/link.h"
#include "runtime/mavlink/prior_source.h"
#include "runtime/mavlink/publisher.h"
#include "runtime/mavlink/world_conversion.h"
#include "runtime/pose_output.h"

namespace mavloc::mavlink {

// The command-line settings (--mavlink, --mavlink-out, --mavlink-sysid, --mavlink-compid).
struct AutopilotLinkArgs {
  std::string spec;                 // udp:HOST:PORT or serial:DEVICE:BAUD; empty: no link
  std::string output = "odometry";  // odometry | vision | gps
  int system_id = 0;                // 0: the autopilot's once seen, else 1
  int component_id = kMavCompIdVio;
  bool enabled() const { return !spec.empty(); }
};

class AutopilotLink {
 public:
  // Opens the transport and starts the link (HEARTBEAT at once). Throws
  // InputError for a bad spec, output kind or id, or a port that cannot be opened.
  AutopilotLink(const AutopilotLinkArgs& args, const TileGeoTransform& geo_transform, double max_position_sigma_m,
                const CameraInfo& camera);
  ~AutopilotLink();

  // The source with the autopilot's priors filled in (docs/companion.md).
  std::unique_ptr<FrameSource> WrapSource(std::unique_ptr<FrameSource> source);
  PoseOutput* output() { return publisher_.get(); }
  // Stops the link and prints its summary on stderr.
  void Finish();

 private:
  TileWorldConversion conversion_;
  std::unique_ptr<MavlinkLink> link_;
  std::unique_ptr<PosePublisher> publisher_;
  LinkPriorSource* priors_ = nullptr;  // owned by the pipeline's source
};

}  // namespace mavloc::mavlink
