// Test support for multi-process tests: child processes that are always killed (RAII), a free
// DDS domain id per test run, temporary folders, and an ExperimentOptions for loopback tests.
// Not thread-safe: use from the test's main thread.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <sys/types.h>

#include <nlohmann/json_fwd.hpp>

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
// Fast DDS participant segments (not the per-port queue files) that process `pid` maps now: its
// own segment and those of the peers it writes to.
std::vector<std::string> ShmSegmentsMappedBy(pid_t pid);
// Those of `names` that still exist in /dev/shm and that no live process maps.
std::vector<std::string> UnmappedShmFiles(const std::vector<std::string>& names);
// Those of `names` that no live process maps (whether a peer has already removed the file or not).
std::vector<std::string> ReleasedShmFiles(const std::vector<std::string>& names);
// Whether a UDP socket is bound to local `port` in the network namespace of process `pid`
// (read from /proc/<pid>/net/udp): a server is listening, without parsing its output.
bool UdpPortBound(pid_t pid, int port);
// Polls `pred` every `poll_s` until it holds or `timeout_s` passes; returns its last value.
bool WaitFor(const std::function<bool()>& pred, double timeout_s, double poll_s = 0.1);
// Calls f for every line of the file that is a complete JSON object (a line still being written
// is skipped): the monitor's --jsonl output, task state files.
void ForEachJsonLine(const std::string& path, const std::function<void(const nlohmann::ordered_json&)>& f);
// The monitor's JSON lines (monitor --jsonl): the latest value of throughput metric `metric` of
// process role/id, or -1 when it has not reported it; and whether any line came from role/id.
double LastMonitorMetric(const std::string& jsonl, const std::string& role, const std::string& id, const std::string& metric);
bool MonitorSaw(const std::string& jsonl, const std::string& role, const std::string& id);
// Path of a built binary (build/bin/<name>).
std::string BinaryPath(const std::string& name);

}  // namespace rdar::testing
