// A consumer of the solved poses besides poses.csv (the MAVLink link to the
// autopilot, runtime/mavlink/publisher.h): the pipeline hands it every
// frame's row on the solver thread, in input order, right after the row is
// written. Implementations never throw and allocate nothing per frame.
#pragma once

#include "common/dataset_io.h"

namespace mavloc {

struct PreparedFrame;
class TrackingStage;

class PoseOutput {
 public:
  virtual ~PoseOutput() = default;
  // tracking: the filter when the run tracks (nullable).
  virtual void Publish(const PreparedFrame& frame, const PoseRecord& record, const TrackingStage* tracking) = 0;
};

}  // namespace mavloc
