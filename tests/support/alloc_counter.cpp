#include "tests/support/alloc_counter.h"

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <dlfcn.h>
#include <fcntl.h>
#include <unistd.h>

// glibc's allocator under its internal names: the interposed functions call
// them, so nothing here recurses.
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
void* __libc_valloc(size_t);
}

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long long> g_count{0};

// Per-frame mode (MAVLOC_ALLOC_COUNTS): fixed tables, no allocation of our own.
constexpr int kMaxFrames = 1 << 16;
struct FrameCount {
  long long frame_id, allocations, decoder_allocations;
};
FrameCount g_frames[kMaxFrames];
std::atomic<int> g_frame_count{0};
std::atomic<long long> g_decoder_count{0};
bool g_per_frame = false;
char g_report_path[4096];

// Whether the allocation was made by an image codec library (the caller is
// in libjpeg, libturbojpeg, libpng or zlib). dladdr allocates nothing.
bool FromDecoder(const void* caller) {
  Dl_info info;
  if (!dladdr(caller, &info) || !info.dli_fname) return false;
  const char* base = std::strrchr(info.dli_fname, '/');
  base = base ? base + 1 : info.dli_fname;
  return std::strstr(base, "jpeg") || std::strstr(base, "libpng") || std::strncmp(base, "libz.", 5) == 0;
}

inline void Count(const void* caller) {
  if (!g_counting.load(std::memory_order_relaxed)) return;
  if (FromDecoder(caller))
    g_decoder_count.fetch_add(1, std::memory_order_relaxed);
  else
    g_count.fetch_add(1, std::memory_order_relaxed);
}

void WriteReport() {
  g_counting = false;
  const int fd = open(g_report_path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return;
  char line[96];
  const int n = std::min(g_frame_count.load(), kMaxFrames);
  long long total = 0, decoder = 0;
  for (int i = 0; i < n; ++i) {
    const int len = std::snprintf(line, sizeof line, "%lld %lld %lld\n", g_frames[i].frame_id,
                                  g_frames[i].allocations, g_frames[i].decoder_allocations);
    total += g_frames[i].allocations;
    decoder += g_frames[i].decoder_allocations;
    if (write(fd, line, static_cast<size_t>(len)) != len) break;
  }
  // What came after the last frame (or the whole run, when nothing calls the probe).
  const int len = std::snprintf(line, sizeof line, "# whole run %lld %lld\n", total + g_count.load(),
                                decoder + g_decoder_count.load());
  if (write(fd, line, static_cast<size_t>(len)) != len) {
  }
  close(fd);
}

__attribute__((constructor)) void StartFromEnvironment() {
  const char* path = std::getenv("MAVLOC_ALLOC_COUNTS");
  if (!path || !*path || std::strlen(path) >= sizeof g_report_path) return;
  std::strcpy(g_report_path, path);
  g_per_frame = true;
  std::atexit(WriteReport);
  g_counting = true;
}

}  // namespace

extern "C" {

__attribute__((visibility("default"))) void mavloc_frame_done(long long frame_id) {
  if (!g_per_frame) return;
  const int i = g_frame_count.fetch_add(1);
  if (i >= kMaxFrames) return;
  g_frames[i] = {frame_id, g_count.exchange(0), g_decoder_count.exchange(0)};
}

__attribute__((visibility("default"))) void* malloc(size_t size) {
  Count(__builtin_return_address(0));
  return __libc_malloc(size);
}
__attribute__((visibility("default"))) void* calloc(size_t count, size_t size) {
  Count(__builtin_return_address(0));
  return __libc_calloc(count, size);
}
__attribute__((visibility("default"))) void* realloc(void* p, size_t size) {
  Count(__builtin_return_address(0));
  return __libc_realloc(p, size);
}
__attribute__((visibility("default"))) void* memalign(size_t alignment, size_t size) {
  Count(__builtin_return_address(0));
  return __libc_memalign(alignment, size);
}
__attribute__((visibility("default"))) void* aligned_alloc(size_t alignment, size_t size) {
  Count(__builtin_return_address(0));
  return __libc_memalign(alignment, size);
}
__attribute__((visibility("default"))) int posix_memalign(void** out, size_t alignment, size_t size) {
  Count(__builtin_return_address(0));
  if (alignment < sizeof(void*) || (alignment & (alignment - 1)) != 0) return EINVAL;
  void* p = __libc_memalign(alignment, size);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
__attribute__((visibility("default"))) void* valloc(size_t size) {
  Count(__builtin_return_address(0));
  return __libc_valloc(size);
}

}  // extern "C"

namespace mavloc::alloc_counter {

bool Available() {
  const bool was = g_counting.exchange(true);
  const long long before = g_count.load();
  void* volatile p = std::malloc(16);
  std::free(p);
  const bool seen = g_count.load() != before;
  if (seen) g_count.fetch_sub(1);
  g_counting = was;
  return seen;
}

void Start() {
  g_count = 0;
  g_decoder_count = 0;
  g_counting = true;
}

long long Stop() {
  g_counting = false;
  return g_count.load();
}

long long DecoderAllocations() { return g_decoder_count.load(); }

}  // namespace mavloc::alloc_counter
