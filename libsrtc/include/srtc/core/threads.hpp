#pragma once
// The one reading of a thread-count option across srtc:
//   resolve_threads(n) = n                                   for n > 0
//                      = the machine's cores (at least 1)     for n <= 0 ("0 = all cores")
namespace srtc {

/// Threads that an option value n_threads asks for (0 or negative = all cores, >= 1).
int resolve_threads(int n_threads) noexcept;

}  // namespace srtc
