// Fixed worker threads for real-time loops (see worker_pool.hpp).
#include "srtc/core/worker_pool.hpp"

#include <chrono>
#include <string>

#include "srtc/core/error.hpp"

namespace srtc {

WorkerPool::WorkerPool(int n_workers) : n_workers_(n_workers) {
  if (n_workers < 1 || n_workers > kMaxWorkers)
    throw InvalidArgument("WorkerPool: n_workers = " + std::to_string(n_workers) + " (expected 1 to " +
                          std::to_string(kMaxWorkers) + ", the calling thread included)");
  threads_.reserve(static_cast<std::size_t>(n_workers - 1));
  for (int w = 1; w < n_workers; ++w) threads_.emplace_back([this, w] { work(w); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_.store(true, std::memory_order_release);
  }
  start_.notify_all();
  for (auto& t : threads_) t.join();
}

namespace {

/// Spins until ready() for at most WorkerPool::kSpin; true when it became ready.
template <class Ready>
bool spin_until(const Ready& ready) noexcept {
  const auto end = std::chrono::steady_clock::now() + WorkerPool::kSpin;
  for (int i = 0;; ++i) {
    if (ready()) return true;
    if ((i & 63) == 63 && std::chrono::steady_clock::now() >= end) return false;
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
  }
}

}  // namespace

void WorkerPool::run_share(int worker) noexcept {
  for (int t = next_task_.fetch_add(1, std::memory_order_relaxed); t < n_tasks_;
       t = next_task_.fetch_add(1, std::memory_order_relaxed))
    (*body_)(t, worker);
}

void WorkerPool::run(int n_tasks, TaskRef body) noexcept {
  if (n_tasks <= 0) return;
  if (n_workers_ == 1 || n_tasks == 1) {
    for (int t = 0; t < n_tasks; ++t) body(t, 0);
    return;
  }
  n_tasks_ = n_tasks;
  next_task_.store(0, std::memory_order_relaxed);
  body_ = &body;
  pending_.store(n_workers_ - 1, std::memory_order_relaxed);
  {
    // Under the lock so that a worker between its predicate check and its sleep cannot miss it.
    std::lock_guard<std::mutex> lock(mutex_);
    generation_.fetch_add(1, std::memory_order_release);
  }
  start_.notify_all();
  run_share(0);
  const auto done = [this] { return pending_.load(std::memory_order_acquire) == 0; };
  if (!spin_until(done)) {
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, done);
  }
  body_ = nullptr;
}

void WorkerPool::work(int worker) noexcept {
  std::uint64_t seen = 0;
  const auto ready = [&] {
    return stop_.load(std::memory_order_acquire) || generation_.load(std::memory_order_acquire) != seen;
  };
  for (;;) {
    if (!spin_until(ready)) {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, ready);
    }
    if (stop_.load(std::memory_order_acquire)) return;
    seen = generation_.load(std::memory_order_acquire);
    run_share(worker);  // n_tasks_ and body_ are stable until every worker has reported
    if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
      std::lock_guard<std::mutex> lock(mutex_);  // the caller is spinning, or waiting under the lock
      done_.notify_one();
    }
  }
}

}  // namespace srtc
