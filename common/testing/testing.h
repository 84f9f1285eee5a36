// Test support for multi-process tests: child processes that are always killed (RAII), a free
// DDS domain id per test run, temporary folders, and an ExperimentOptions for loopback tests.
// Not thread-safe: use from the test's main thread.
#pragma once

#include <string>
#include <vector>

#include <sys/types.h>

#include "common/transport/experiment.h"

namespace rdar::testing {

// A child process started with posix_spawn; stdout+stderr go to `log_path` (or are inherited).
// The destructor sends SIGKILL if it is still running and reaps it.
class ChildProcess {
 public:
  ChildProcess() = default;
  ChildProcess(std::vector<std::string> argv, const std::string& log_path, std::vector<std::string> extra_env = {});
  ~ChildProcess();
  ChildProcess(ChildProcess&& o) noexcept;
  ChildProcess& operator=(ChildProcess&& o) noexcept;

  bool started() const { return pid_ > 0; }
  pid_t pid() const { return pid_; }
  bool Running();
  // Sends `sig`; then waits up to timeout_s for exit. Returns the exit code (128+signal if killed),
  // or -1 if it did not exit in time.
  int Stop(int sig, double timeout_s);
  // Waits up to timeout_s for exit; exit code as in Stop, -1 on time-out.
  int Wait(double timeout_s);
  const std::string& log_path() const { return log_path_; }
  std::string ReadLog() const;

 private:
  pid_t pid_ = -1;
  int exit_code_ = -1;
  std::string log_path_;
};

// A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then closed).
int FreeTcpPort();
// A domain id unlikely to collide with other tests or experiments on the machine (from the pid).
int FreeDomainId();
// A fresh folder under the test temp dir.
std::string MakeTempDir(const std::string& stem);
// Loopback experiment options on a free domain with a unique prefix.
transport::ExperimentOptions LoopbackExperiment(const std::string& stem);
// Writes `text` to `path` (creating parent folders).
void WriteFile(const std::string& path, const std::string& text);
std::string ReadFile(const std::string& path);
// Names of Fast DDS SHM files in /dev/shm created by process `pid`'s segments are not traceable;
// this counts all fastrtps_* entries, for before/after comparisons.
int CountShmFiles();
// Fast DDS SHM files in /dev/shm now (names only).
std::vector<std::string> ShmFiles();
// Segment files (not the shared per-port queue files) that are not in `before` and that no live
// process maps: segments leaked by a process that has exited (robust to other processes using SHM
// at the same time).
std::vector<std::string> LeakedShmFiles(const std::vector<std::string>& before);
// Path of a built binary (build/bin/<name>).
std::string BinaryPath(const std::string& name);

}  // namespace rdar::testing
