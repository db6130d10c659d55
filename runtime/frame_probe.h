// A frame-boundary probe for tools that watch the process from outside: the
// pipeline calls FrameDone after each frame's output row. mavloc_frame_done
// is a weak symbol that nothing in mavloc defines; a preloaded library may
// (the allocation counter of tests/support/alloc_counter.h closes one
// frame's count there). Without one the call is a null check.
#pragma once

extern "C" void mavloc_frame_done(long long frame_id) __attribute__((weak));

namespace mavloc {
inline void FrameDone(long long frame_id) {
  if (mavloc_frame_done) mavloc_frame_done(frame_id);
}
}  // namespace mavloc
