// A clean end on SIGINT, SIGTERM or SIGHUP for mavloc-localize.
//
// The first such signal only sets a flag that the run loop reads between
// frames (runtime/pipeline.h): the frame in flight gets its row, the output
// is finished into place, and the program then ends by the same signal
// (RaiseAgain: the shell sees 128 + N, systemd a clean stop). The handler
// gives the signal back its default action, so a second one ends the process
// at once; the rows written so far are then in the temp file, which the next
// run finishes (runtime/output_file.h).
// SIGXFSZ is ignored: a file size limit is then a failed write like a full
// disk, reported by the sink, not a silent kill.
#pragma once

#include <atomic>

namespace mavloc {

class InterruptFlag {
 public:
  // Installs the handlers (process-wide; call once, from main).
  static void Install();
  // The flag the run loop polls: 0, or the first signal's number.
  static const std::atomic<int>& received();
  // Ends the process by the received signal with its default action.
  [[noreturn]] static void RaiseAgain();
};

}  // namespace mavloc
