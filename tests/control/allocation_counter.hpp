#pragma once
// Counts heap allocations (malloc and everything built on it: operator new, Eigen's aligned
// allocator) made by any thread while a counting window is open. The counting replacements of
// malloc/calloc/realloc/aligned allocation are defined once, in controller_test.cpp, and
// forward to glibc's __libc_* implementations.
#include <atomic>

namespace srtc::control::testing {

extern std::atomic<long> g_allocations;
extern std::atomic<bool> g_counting;

/// Opens a counting window on construction; allocations() is the count so far.
class AllocationWindow {
 public:
  AllocationWindow() {
    g_allocations = 0;
    g_counting = true;
  }
  ~AllocationWindow() { g_counting = false; }
  long close() {
    g_counting = false;
    return g_allocations.load();
  }
};

}  // namespace srtc::control::testing
