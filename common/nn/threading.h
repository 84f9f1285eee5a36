// Threading a service controls: NnOptions (from config) and a small fixed thread pool for
// batch parallelism. Layers themselves are single-threaded; a batch is split into contiguous
// chunks of sets, each worker runs Forward/Backward on its chunk with its own caches and its own
// gradient buffer, and the gradients are summed (Params::AddFrom). Eigen's GEMM is also
// multi-threaded when the build has OpenMP (ApplyEigenThreads sets it); without OpenMP it is
// single-threaded and the pool is the only parallelism.
// Thread-safety: ThreadPool::ParallelFor may be called from one thread at a time (it blocks
// until every chunk is done); the pool is destroyed from the thread that owns it.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::nn {

struct NnOptions {
  int threads = 1;        // worker threads for batch-parallel forward/backward, 1..64 (1 = caller only)
  int eigen_threads = 1;  // Eigen's own GEMM threads (effective only with OpenMP), 1..64

  // Keys: threads, eigen_threads.
  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// Sets Eigen::setNbThreads(options.eigen_threads); returns the number Eigen reports.
int ApplyEigenThreads(const NnOptions& options);

// Process-wide, once at start-up of a process that trains or runs batched inference: makes glibc
// keep freed large blocks (per-step activations, gradients) in the heap instead of returning
// them to the OS, so each step does not page-fault its temporaries in again (measured by
// nn_bench: forward+backward at batch 64 about 1.3-1.4x faster). No-op on non-glibc platforms.
void TuneAllocatorForLargeTensors();

class ThreadPool {
 public:
  // threads >= 1; threads - 1 background workers are started (the caller is worker 0).
  explicit ThreadPool(int threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int size() const { return threads_; }
  // Splits [0, n) into at most size() contiguous non-empty chunks and runs
  // fn(worker, begin, end) for each, worker in [0, size()); returns when all are done.
  void ParallelFor(int n, const std::function<void(int worker, int begin, int end)>& fn);

 private:
  void WorkerLoop(int worker);

  int threads_ = 1;
  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable cv_work_, cv_done_;
  const std::function<void(int, int, int)>* fn_ = nullptr;
  int n_ = 0;
  int chunks_ = 0;
  long long generation_ = 0;
  int pending_ = 0;
  bool stop_ = false;
};

}  // namespace rdar::nn
