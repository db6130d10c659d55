// The run loop of mavloc-localize: frames from a FrameSource through the
// FrontEnd and the Localizer into the PosesSink, one row per input frame in
// input order, with per-stage timing counters.
//
// threads = 1: capture, front end and solver in turn on the calling thread.
// threads = 2: a producer thread captures, undistorts and extracts features
//   of frame k+1 into a fixed ring of PreparedFrame slots (allocated at
//   start-up, profile.ring_slots of them) while the calling thread matches
//   and solves frame k. The producer waits for a free slot (it never drops a
//   frame: every frame gets a row). A live frame's deadline starts when the
//   source delivers it, so a frame that waited in the ring past its deadline
//   is over_budget at once and costs the solver nothing: a late frame never
//   delays the next one by more than the check. A recorded source (a flight
//   folder) is read ahead faster than a camera would deliver:
//   its frames do not count the time they waited in the ring (as if
//   captured just in time), else a slow solver would turn whole flights
//   over_budget.
//
// Determinism: features depend on the image only, the solver runs frames in
// input order and carries only its last pose between them, and each frame's
// RNG is seeded from (seed, frame_id). So the output does not depend on
// thread timing except through deadlines that are actually hit; with
// budget_ms = 0 (unlimited, mavloc-localize --deterministic) two runs give
// identical poses.csv apart from the wall-time column `ms`.
//
// Ending early: when options.interrupt becomes nonzero (a signal,
// runtime/interrupt.h) no further frame is read; the frames already read get
// their rows. The first failed write of the sink is reported on stderr at
// once and, unless options.keep_going_without_output, ends the run the same
// way (nothing else would see the poses).
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

#include "runtime/budget.h"
#include "runtime/frame_source.h"
#include "runtime/localizer.h"
#include "runtime/odometry.h"
#include "runtime/pose_output.h"
#include "runtime/poses_sink.h"
#include "runtime/profile.h"

namespace mavloc {

struct PipelineStats {
  long long frames = 0;
  long long by_status[8] = {};  // indexed by PoseStatus
  long long by_source[3] = {};  // indexed by PoseSource (none, global, tracked)
  long long rows_written = 0;
  long long write_errors = 0;
  int interrupted_by = 0;  // the signal that ended the run early, 0 if none
  double wall_s = 0;
};

struct PipelineOptions {
  int threads = 2;
  int ring_slots = 3;
  int max_logged_messages = 10;  // bad-frame messages printed to stderr, then only counted
  bool verbose = false;          // one line per frame on stderr
  PoseOutput* output = nullptr;  // also gets every row (nullable): the autopilot link
  const std::atomic<int>* interrupt = nullptr;  // nonzero: end after the frames already read
  bool keep_going_without_output = false;       // a failed sink does not end the run (the autopilot link)
};

// A recorded source's frame taken by the solver at `now`: its capture time
// and deadline move by the time it waited since `prepared` (the front end's
// end), as if the camera had delivered it just in time. No-op before
// preparation or for a frame taken at once.
void ForgetTimeInTheRing(PreparedFrame* frame, SteadyClock::time_point now);

// Runs until the source ends. The caller closes the sink. Throws only for
// errors that stop the whole run (none per frame).
// tracking (nullable): visual odometry before Solve() and the filter after
// it, in input order on the solver thread (runtime/odometry.h).
PipelineStats RunPipeline(FrameSource& source, FrontEnd& front, Localizer& localizer, PosesSink& sink,
                          const RuntimeProfile& profile, const PipelineOptions& options, TimingCounters* counters,
                          TrackingStage* tracking = nullptr);

}  // namespace mavloc
