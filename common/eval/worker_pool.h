// A pool of worker processes that runs a list of jobs: the master starts N copies of a worker
// command, hands each idle worker the next job as one line on its stdin and reads its answer as one
// line from its stdout, until every job is answered. Used by rdar_eval because libsumo allows one
// simulation per process. Each job is answered exactly once: done (the worker's reply), failed (the
// worker's error), or lost (its worker died on it more times than the job's retries; a job whose
// worker dies is otherwise run again, first, on a fresh worker). The master stops cleanly on request
// (a signal): workers are sent SIGTERM and reaped, no job is answered twice.
//
// Protocol, one line each way: master → worker "J <payload>"; worker → master "R <reply>" (done),
// "E <error>" (failed) or, once instead of any answer, "F <error>" (the worker cannot start: the
// pool stops). Newlines inside a payload, reply or error are sent as spaces.
// Thread-safety: none; a WorkerPool and a PoolWorker are used by one thread. The signal helpers
// are async-signal-safe.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::eval {

struct PoolJob {
  std::string payload;  // one line, the worker's input
  int retries = 0;      // runs again after its worker died, at most this many times
};

struct PoolEvent {
  enum Kind { kDone, kFailed, kLost } kind = kDone;
  size_t job = 0;    // index into the job list
  std::string text;  // kDone: the reply; kFailed: the worker's error; kLost: how the worker ended
  int worker = 0;    // the worker slot that answered (0..workers-1)
};

struct PoolOptions {
  std::string program = "/proc/self/exe";  // the worker executable (this program by default)…
  std::vector<std::string> argv;           // …and its argv (argv[0] included)
  int workers = 1;                         // at most this many at once (and never more than the jobs)
};

class WorkerPool {
 public:
  explicit WorkerPool(PoolOptions options) : opt_(std::move(options)) {}
  // Runs every job, in list order (a retried job goes first), calling on_event once per answered
  // job. `stop` is asked at least once a second and after every answer; when it returns true the
  // workers are terminated and Aborted is returned (the jobs not yet answered are not). Unavailable
  // when a worker reports "F" (its error in the message), IoError when a worker cannot be started.
  Status Run(const std::vector<PoolJob>& jobs, const std::function<void(const PoolEvent&)>& on_event,
             const std::function<bool()>& stop);
  // Jobs of the current Run not answered yet (queued or running).
  size_t unanswered() const { return unanswered_; }

 private:
  PoolOptions opt_;
  size_t unanswered_ = 0;
};

// The worker side of the protocol.
class PoolWorker {
 public:
  // Takes the process's stdin and stdout for the protocol; stdout then writes to stderr, so that a
  // library printing to stdout cannot corrupt the answers. Call first, before anything prints.
  static PoolWorker FromStdio();
  PoolWorker(int in_fd, int out_fd) : in_(in_fd), out_(out_fd) {}
  // Tells the master that this worker cannot start ("F").
  void Fatal(const Status& why);
  // Answers job lines until the master closes the pipe: `handle`'s value is the reply, its error
  // the job's error. Returns 0 (the process exit code).
  int Serve(const std::function<Result<std::string>(const std::string& payload)>& handle);

 private:
  bool Say(char tag, const std::string& text);
  int in_, out_;
};

// SIGINT and SIGTERM set a flag (and SIGPIPE is ignored, so that a dead worker's pipe gives an
// error instead of killing the master); StopSignalled() reads it.
void InstallStopSignals();
bool StopSignalled();

}  // namespace rdar::eval
