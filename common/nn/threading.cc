#include "common/nn/threading.h"

#include <algorithm>

#include <Eigen/Core>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace rdar::nn {

Status NnOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("threads", &threads));
  RDAR_RETURN_IF_ERROR(s.Read("eigen_threads", &eigen_threads));
  return Status::Ok();
}

Status NnOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("threads", threads, 1, 64));
  RDAR_RETURN_IF_ERROR(CheckRange("eigen_threads", eigen_threads, 1, 64));
  return Status::Ok();
}

int ApplyEigenThreads(const NnOptions& options) {
  Eigen::setNbThreads(options.eigen_threads);
  return Eigen::nbThreads();
}

void TuneAllocatorForLargeTensors() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 256 << 20);  // blocks below 256 MiB come from the heap
  mallopt(M_TRIM_THRESHOLD, 512 << 20);  // and the heap is not trimmed below 512 MiB of free space
#endif
}

ThreadPool::ThreadPool(int threads) : threads_(std::max(1, threads)) {
  for (int w = 1; w < threads_; ++w) workers_.emplace_back([this, w] { WorkerLoop(w); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_work_.notify_all();
  for (std::thread& t : workers_) t.join();
}

namespace {
// Chunk `c` of `chunks` over [0, n): balanced contiguous ranges.
void ChunkRange(int n, int chunks, int c, int* begin, int* end) {
  const int base = n / chunks, extra = n % chunks;
  *begin = c * base + std::min(c, extra);
  *end = *begin + base + (c < extra ? 1 : 0);
}
}  // namespace

void ThreadPool::ParallelFor(int n, const std::function<void(int, int, int)>& fn) {
  if (n <= 0) return;
  const int chunks = std::min(n, threads_);
  if (chunks == 1) {
    fn(0, 0, n);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    fn_ = &fn;
    n_ = n;
    chunks_ = chunks;
    pending_ = chunks - 1;
    ++generation_;
  }
  cv_work_.notify_all();
  int b, e;
  ChunkRange(n, chunks, 0, &b, &e);
  fn(0, b, e);
  std::unique_lock<std::mutex> lock(mu_);
  cv_done_.wait(lock, [this] { return pending_ == 0; });
  fn_ = nullptr;
}

void ThreadPool::WorkerLoop(int worker) {
  long long seen = 0;
  for (;;) {
    const std::function<void(int, int, int)>* fn;
    int n, chunks;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_work_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
      fn = fn_;
      n = n_;
      chunks = chunks_;
    }
    if (worker < chunks) {
      int b, e;
      ChunkRange(n, chunks, worker, &b, &e);
      (*fn)(worker, b, e);
      std::lock_guard<std::mutex> lock(mu_);
      if (--pending_ == 0) cv_done_.notify_one();
    }
  }
}

}  // namespace rdar::nn
