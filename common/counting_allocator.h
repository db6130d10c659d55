// A counting global operator new / delete, for the programs that prove the
// runtime's zero-allocation discipline (tests/runtime_test.cpp) and measure
// allocations per frame (mavloc-bench). It REPLACES the global allocation
// functions, so include it in exactly one .cpp of such a program, never in a
// library or a header.
//
//   mavloc::counting_allocator::Start();  ...  long long n = mavloc::counting_allocator::Stop();
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <new>

namespace mavloc::counting_allocator {
namespace detail {
inline std::atomic<bool> counting{false};
inline std::atomic<long long> count{0};
inline void* Alloc(std::size_t n) {
  if (counting.load(std::memory_order_relaxed)) count.fetch_add(1, std::memory_order_relaxed);
  void* p = std::malloc(n ? n : 1);
  if (!p) throw std::bad_alloc();
  return p;
}
inline void* AlignedAlloc(std::size_t n, std::align_val_t a) {
  if (counting.load(std::memory_order_relaxed)) count.fetch_add(1, std::memory_order_relaxed);
  const std::size_t align = std::max(static_cast<std::size_t>(a), sizeof(void*));
  void* p = nullptr;
  if (posix_memalign(&p, align, n ? n : 1) != 0) throw std::bad_alloc();
  return p;
}
}  // namespace detail

// Resets the count and starts counting (all threads).
inline void Start() {
  detail::count = 0;
  detail::counting = true;
}
// Stops counting; returns the allocations since Start().
inline long long Stop() {
  detail::counting = false;
  return detail::count.load();
}
}  // namespace mavloc::counting_allocator

void* operator new(std::size_t n) { return mavloc::counting_allocator::detail::Alloc(n); }
void* operator new[](std::size_t n) { return mavloc::counting_allocator::detail::Alloc(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return mavloc::counting_allocator::detail::Alloc(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return mavloc::counting_allocator::detail::Alloc(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t n, std::align_val_t a) { return mavloc::counting_allocator::detail::AlignedAlloc(n, a); }
void* operator new[](std::size_t n, std::align_val_t a) { return mavloc::counting_allocator::detail::AlignedAlloc(n, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
