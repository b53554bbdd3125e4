// The thread-count option's one reading (see threads.hpp).
#include "srtc/core/threads.hpp"

#include <thread>

namespace srtc {

int resolve_threads(int n_threads) noexcept {
  if (n_threads > 0) return n_threads;
  const unsigned h = std::thread::hardware_concurrency();
  return h > 0 ? static_cast<int>(h) : 1;
}

}  // namespace srtc
