// Counting replacements of the glibc allocation functions (see allocation_counter.hpp).
#include "testing/allocation_counter.hpp"

#include <csignal>
#include <cstddef>
#include <cstdlib>

namespace srtc::testing {
std::atomic<long> g_allocations{0};
thread_local bool g_counting = false;
std::atomic<bool> g_counting_all_threads{false};
}  // namespace srtc::testing

#if SRTC_ALLOCATION_COUNTER_AVAILABLE
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
void __libc_free(void*);
}


namespace {
/// SRTC_ALLOCATION_TRAP=1 in the environment: a counted allocation raises SIGTRAP, so that a
/// debugger (`gdb -ex run --args build/bin/srtc_sim_test --gtest_filter=...`) stops at it with
/// the allocating call on the stack.
bool trap_allocations() {
  static const bool trap = [] {
    const char* v = std::getenv("SRTC_ALLOCATION_TRAP");
    return v != nullptr && v[0] == '1';
  }();
  return trap;
}
inline void count_allocation() {
  if (srtc::testing::g_counting || srtc::testing::g_counting_all_threads.load(std::memory_order_relaxed)) {
    ++srtc::testing::g_allocations;
    if (trap_allocations()) std::raise(SIGTRAP);
  }
}
}  // namespace

extern "C" {
void* malloc(size_t n) {
  count_allocation();
  return __libc_malloc(n);
}
void* calloc(size_t n, size_t s) {
  count_allocation();
  return __libc_calloc(n, s);
}
void* realloc(void* p, size_t n) {
  count_allocation();
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
void* memalign(size_t a, size_t n) {
  count_allocation();
  return __libc_memalign(a, n);
}
void* aligned_alloc(size_t a, size_t n) {
  count_allocation();
  return __libc_memalign(a, n);
}
int posix_memalign(void** p, size_t a, size_t n) {
  count_allocation();
  *p = __libc_memalign(a, n);
  return *p ? 0 : 12;  // ENOMEM
}
}
#endif  // SRTC_ALLOCATION_COUNTER_AVAILABLE
