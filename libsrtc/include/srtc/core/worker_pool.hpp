#pragma once
// A fixed set of worker threads for real-time loops: started once (set-up), then
//   run(n_tasks, body)  =  body(t, w) for t = 0 .. n_tasks - 1, each task once, on worker w
// with the calling thread as worker 0, returning when every task is done. The workers take the
// next task from a shared counter (a worker that the machine's load delays takes fewer), so which
// worker runs a task is not fixed: a body that writes per-task outputs and uses per-worker
// scratch gives the same result for any number of workers. run() allocates nothing and takes no lock while
// the tasks execute: the closed loop's frame stays allocation-free (tests/sim/closed_loop_test.cpp).
// Hand-off: an idle worker spins on the run counter for kSpin before it sleeps on a condition
// variable, and the caller spins as long for the workers to finish, so the runs of one frame
// (the PWFS issues one per group of modulation points) do not pay a thread wake-up each, while a
// pool between frames sleeps. One run at a time: run() is not re-entrant and must be called
// from one thread; body must not throw (it is noexcept for the workers).
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <type_traits>
#include <utility>
#include <vector>

namespace srtc {

/// A non-owning reference to a callable void(int task, int worker) (no allocation, no copy).
class TaskRef {
 public:
  template <class F, class = std::enable_if_t<!std::is_same_v<std::decay_t<F>, TaskRef>>>
  TaskRef(F& f) noexcept  // NOLINT: implicit by design, like std::function_ref
      : object_(static_cast<void*>(&f)), call_([](void* o, int t, int w) { (*static_cast<F*>(o))(t, w); }) {}
  void operator()(int task, int worker) const { call_(object_, task, worker); }

 private:
  void* object_;
  void (*call_)(void*, int, int);
};

class WorkerPool {
 public:
  /// n_workers >= 1 (the calling thread included; n_workers - 1 threads are started). Throws
  /// InvalidArgument for n_workers < 1 or above kMaxWorkers.
  explicit WorkerPool(int n_workers);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  static constexpr int kMaxWorkers = 256;
  /// How long an idle worker (and the caller waiting for the workers) spins before it sleeps.
  static constexpr std::chrono::microseconds kSpin{200};
  int size() const noexcept { return n_workers_; }
  /// body(t, w) once for every task t in [0, n_tasks), w in [0, size()) the worker that runs it;
  /// returns when all are done. n_tasks <= 0 does nothing.
  void run(int n_tasks, TaskRef body) noexcept;

 private:
  void work(int worker) noexcept;
  void run_share(int worker) noexcept;

  int n_workers_ = 1;
  std::mutex mutex_;  // guards the sleeps (start_, done_), not the counters
  std::condition_variable start_, done_;
  std::atomic<std::uint64_t> generation_{0};  // incremented per run (release: publishes the run)
  std::atomic<int> pending_{0};               // workers (threads) still running the current generation
  std::atomic<bool> stop_{false};
  int n_tasks_ = 0;
  std::atomic<int> next_task_{0};
  TaskRef* body_ = nullptr;
  std::vector<std::thread> threads_;  // last: started once the members above exist
};

}  // namespace srtc
