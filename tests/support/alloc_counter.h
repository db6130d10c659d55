// The heap allocation counter of the test suite and the benchmarks: a shared
// library (libmavloc_alloc_counter.so) that interposes the C allocation
// functions (malloc, calloc, realloc, posix_memalign, aligned_alloc,
// memalign, valloc) and so sees every heap allocation of the process:
// operator new (libstdc++ calls malloc), OpenCV's fastMalloc, Eigen's
// aligned allocations, the C libraries'.
//
// Two ways to use it:
// - In process: a test or benchmark links the library and brackets code with
//   Start() / Stop().
// - From outside: LD_PRELOAD=libmavloc_alloc_counter.so with
//   MAVLOC_ALLOC_COUNTS=<file> on any program. Each call of the frame probe
//   mavloc_frame_done (runtime/frame_probe.h: the pipeline calls it after
//   each output row) closes one frame's count; at exit the file gets one
//   line per frame: "frame_id allocations decoder_allocations", and last
//   "# whole run allocations decoder_allocations" (from start to exit).
// In both, allocations made by the image codec libraries (libjpeg /
// libturbojpeg, libpng, zlib: told by the caller's address) are counted
// apart, as the decoder's.
//
// Under AddressSanitizer its runtime owns malloc and nothing is counted:
// Available() says so (tests skip).
#pragma once

namespace mavloc::alloc_counter {

// True when the interposition works in this process (a probe allocation is seen).
bool Available();
// Resets the counts and starts counting (all threads).
void Start();
// Stops counting; returns the allocations since Start(), those of the image
// codec libraries excepted.
long long Stop();
// The image codec libraries' allocations between the last Start() and Stop().
long long DecoderAllocations();

}  // namespace mavloc::alloc_counter
