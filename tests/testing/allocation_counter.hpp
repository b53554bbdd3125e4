#pragma once
// Counts heap allocations (malloc and everything built on it: operator new, Eigen's aligned
// allocator) made by the thread that opened a counting window while it is open, to prove that a
// real-time path allocates nothing. Worker threads of FFTW and OpenBLAS are not counted: whether
// they allocate depends on the machine's load (ctest -j2 made such a count flaky), not on srtc. The counting replacements of malloc/calloc/realloc/aligned allocation are in
// allocation_counter.cpp and forward to glibc's __libc_* functions; a test binary gets them as
// soon as it uses AllocationWindow.
#include <atomic>

// Under AddressSanitizer malloc and free belong to ASan: replacing them with glibc's would mix two
// heaps (glibc aborts at exit: "munmap_chunk(): invalid pointer"), so the counter is not built
// and the allocation tests skip themselves (they run in the normal build).
#if defined(__SANITIZE_ADDRESS__)
#define SRTC_ALLOCATION_COUNTER_AVAILABLE 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SRTC_ALLOCATION_COUNTER_AVAILABLE 0
#endif
#endif
#ifndef SRTC_ALLOCATION_COUNTER_AVAILABLE
#define SRTC_ALLOCATION_COUNTER_AVAILABLE 1
#endif
/// First line of a test that counts allocations: skips it where the counter is not available.
#define SRTC_REQUIRE_ALLOCATION_COUNTER()                                                       \
  do {                                                                                          \
    if (!SRTC_ALLOCATION_COUNTER_AVAILABLE) GTEST_SKIP() << "no allocation counter under ASan"; \
  } while (0)

namespace srtc::testing {

extern std::atomic<long> g_allocations;
extern thread_local bool g_counting;
/// Counts the allocations of every thread (srtc's own workers: a WorkerPool), not only the
/// window's; for tests whose other threads are all srtc's (no BLAS or FFTW worker threads).
extern std::atomic<bool> g_counting_all_threads;

enum class CountedThreads { kThisThread, kAll };

/// Opens a counting window on construction; close() stops counting and returns the count.
class AllocationWindow {
 public:
  explicit AllocationWindow(CountedThreads threads = CountedThreads::kThisThread) {
    g_allocations = 0;
    g_counting = true;
    if (threads == CountedThreads::kAll) g_counting_all_threads = true;
  }
  ~AllocationWindow() { stop(); }
  long close() {
    stop();
    return g_allocations.load();
  }

 private:
  static void stop() {
    g_counting = false;
    g_counting_all_threads = false;
  }
};

}  // namespace srtc::testing
