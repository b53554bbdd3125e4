// WorkerPool: every task runs once on one worker, for any pool and task count, many runs
// in a row (the spinning hand-off between runs) and runs after the workers went to sleep (the
// blocking hand-off); a run allocates nothing on any thread; bad sizes refused; the one reading
// of a thread-count option (resolve_threads).
#include "srtc/core/worker_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/core/threads.hpp"
#include "testing/allocation_counter.hpp"

namespace srtc {
namespace {

TEST(WorkerPool, EveryTaskRunsOnceOnAWorkerOfThePool) {
  for (int n_workers = 1; n_workers <= 4; ++n_workers) {
    WorkerPool pool(n_workers);
    ASSERT_EQ(pool.size(), n_workers);
    for (int repeat = 0; repeat < 50; ++repeat)
      for (int n_tasks = 0; n_tasks <= 9; ++n_tasks) {
        std::vector<std::atomic<int>> runs(static_cast<std::size_t>(n_tasks));
        std::vector<std::atomic<int>> worker(static_cast<std::size_t>(n_tasks));
        std::vector<std::thread::id> thread_of_worker(static_cast<std::size_t>(n_workers));
        std::atomic<int> thread_mismatch{0};
        std::vector<std::atomic<bool>> seen(static_cast<std::size_t>(n_workers));
        auto body = [&](int t, int w) {
          runs[t].fetch_add(1);
          worker[t] = w;
          // A worker index is one thread for the whole run: its first task records the thread.
          bool expected = false;
          if (seen[w].compare_exchange_strong(expected, true))
            thread_of_worker[w] = std::this_thread::get_id();
          else if (thread_of_worker[w] != std::this_thread::get_id())
            ++thread_mismatch;
        };
        pool.run(n_tasks, body);
        for (int t = 0; t < n_tasks; ++t) {
          EXPECT_EQ(runs[t].load(), 1) << n_workers << " workers, task " << t << " of " << n_tasks;
          EXPECT_TRUE(worker[t].load() >= 0 && worker[t].load() < n_workers) << n_workers << " workers, task " << t;
        }
        EXPECT_EQ(thread_mismatch.load(), 0);
        // Worker 0 is the calling thread.
        if (seen[0].load()) {
          EXPECT_EQ(thread_of_worker[0], std::this_thread::get_id());
        }
      }
  }
}

TEST(WorkerPool, TasksOfOneRunOverlapOnDifferentThreads) {
  // Two tasks that each wait for the other can only finish when they run at the same time.
  WorkerPool pool(2);
  std::atomic<int> arrived{0};
  std::atomic<bool> both{true};
  auto body = [&](int, int) {
    ++arrived;
    for (long spin = 0; arrived.load() < 2; ++spin)
      if (spin > 2'000'000'000L) {
        both = false;
        return;
      }
  };
  pool.run(2, body);
  EXPECT_TRUE(both.load());
  EXPECT_EQ(arrived.load(), 2);
}

TEST(WorkerPool, RunsAfterTheWorkersSleptCompleteEveryTask) {
  // Pauses of several kSpin between runs: the workers stop spinning and block, and each run must
  // wake them (a lost wake-up would hang here or leave a task undone). Back-to-back runs between
  // the pauses take the spinning path.
  WorkerPool pool(3);
  std::vector<std::atomic<int>> runs(8);
  auto body = [&](int t, int) { runs[static_cast<std::size_t>(t)].fetch_add(1); };
  int expected = 0;
  for (int round = 0; round < 20; ++round) {
    std::this_thread::sleep_for(3 * WorkerPool::kSpin);
    for (int r = 0; r < 1 + round % 3; ++r, ++expected) pool.run(8, body);
  }
  for (std::size_t t = 0; t < runs.size(); ++t) EXPECT_EQ(runs[t].load(), expected) << "task " << t;
}

TEST(Threads, ZeroOrNegativeMeansEveryCoreAndAPositiveCountIsKept) {
  const unsigned cores = std::thread::hardware_concurrency();
  const int all = cores > 0 ? static_cast<int>(cores) : 1;
  EXPECT_EQ(resolve_threads(0), all);
  EXPECT_EQ(resolve_threads(-3), all);
  EXPECT_EQ(resolve_threads(1), 1);
  EXPECT_EQ(resolve_threads(7), 7);
}

TEST(WorkerPool, ARunAllocatesNothingOnAnyThread) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  WorkerPool pool(3);
  std::vector<double> out(6, 0.0);
  auto body = [&](int t, int) { out[static_cast<std::size_t>(t)] += t + 0.5; };
  pool.run(6, body);  // first hand-off
  srtc::testing::AllocationWindow window(srtc::testing::CountedThreads::kAll);
  for (int r = 0; r < 500; ++r) pool.run(6, body);
  const long n = window.close();
  EXPECT_EQ(n, 0) << "heap allocations in 500 runs of a 3-worker pool";
  EXPECT_DOUBLE_EQ(out[5], 501 * 5.5);
}

TEST(WorkerPool, AWorkerCountOutOfRangeIsRefusedByValue) {
  for (int n : {0, -1, WorkerPool::kMaxWorkers + 1}) {
    try {
      WorkerPool pool(n);
      ADD_FAILURE() << "accepted n_workers = " << n;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("n_workers = " + std::to_string(n)), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace srtc
