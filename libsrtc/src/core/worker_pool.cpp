// Fixed worker threads for real-time loops (see worker_pool.hpp).
#include "srtc/core/worker_pool.hpp"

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
    stop_ = true;
  }
  start_.notify_all();
  for (auto& t : threads_) t.join();
}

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
  {
    std::lock_guard<std::mutex> lock(mutex_);
    n_tasks_ = n_tasks;
    next_task_.store(0, std::memory_order_relaxed);
    body_ = &body;
    pending_ = n_workers_ - 1;
    ++generation_;
  }
  start_.notify_all();
  run_share(0);
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [this] { return pending_ == 0; });
  body_ = nullptr;
}

void WorkerPool::work(int worker) noexcept {
  std::uint64_t seen = 0;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
    }
    run_share(worker);  // n_tasks_ and body_ are stable until every worker has reported
    bool last = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last = --pending_ == 0;
    }
    if (last) done_.notify_one();
  }
}

}  // namespace srtc
