#include "common/testing/testing.h"

#include "common/core/json.h"

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

extern char** environ;

namespace rdar::testing {

ChildProcess::ChildProcess(std::vector<std::string> argv, const std::string& log_path, std::vector<std::string> extra_env)
    : log_path_(log_path) {
  std::vector<char*> args;
  for (auto& a : argv) args.push_back(a.data());
  args.push_back(nullptr);
  std::vector<std::string> env_store;
  for (char** e = environ; *e; ++e) env_store.emplace_back(*e);
  for (auto& e : extra_env) env_store.push_back(e);
  std::vector<char*> env;
  for (auto& e : env_store) env.push_back(e.data());
  env.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  if (!log_path.empty()) {
    posix_spawn_file_actions_addopen(&fa, 1, log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
  }
  pid_t pid = -1;
  if (posix_spawn(&pid, args[0], &fa, nullptr, args.data(), env.data()) == 0) pid_ = pid;
  posix_spawn_file_actions_destroy(&fa);
}

ChildProcess::~ChildProcess() {
  if (pid_ > 0 && Running()) Stop(SIGKILL, 5.0);
}

ChildProcess::ChildProcess(ChildProcess&& o) noexcept { *this = std::move(o); }
ChildProcess& ChildProcess::operator=(ChildProcess&& o) noexcept {
  if (this != &o) {
    if (pid_ > 0 && Running()) Stop(SIGKILL, 5.0);
    pid_ = o.pid_;
    exit_code_ = o.exit_code_;
    log_path_ = std::move(o.log_path_);
    o.pid_ = -1;
  }
  return *this;
}

bool ChildProcess::Running() {
  if (pid_ <= 0 || exit_code_ >= 0) return false;
  int st = 0;
  pid_t r = waitpid(pid_, &st, WNOHANG);
  if (r == 0) return true;
  if (r == pid_) exit_code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return false;
}

int ChildProcess::Wait(double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (Running()) {
    if (std::chrono::steady_clock::now() >= deadline) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return exit_code_;
}

int ChildProcess::Stop(int sig, double timeout_s) {
  if (Running()) kill(pid_, sig);
  return Wait(timeout_s);
}

std::string ChildProcess::ReadLog() const { return ReadFile(log_path_); }

int FreeTcpPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  int port = -1;
  if (bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 && getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  close(fd);
  return port;
}

int FreeDomainId() {
  // Domains 100..229 for tests; the pid spreads concurrent test binaries.
  return 100 + static_cast<int>(getpid() % 130);
}

std::string MakeTempDir(const std::string& stem) {
  static std::mt19937_64 rng(std::random_device{}() ^ static_cast<uint64_t>(getpid()));
  const char* base = std::getenv("TEST_TMPDIR");
  std::filesystem::path root = base ? base : std::filesystem::temp_directory_path();
  std::filesystem::path p = root / ("rdar_" + stem + "_" + std::to_string(getpid()) + "_" + std::to_string(rng() % 1000000));
  std::filesystem::create_directories(p);
  return p.string();
}

transport::ExperimentOptions LoopbackExperiment(const std::string& stem) {
  transport::ExperimentOptions o;
  o.domain_id = FreeDomainId();
  o.topic_prefix = stem + "_" + std::to_string(getpid());
  o.run_dir = MakeTempDir(stem);
  return o;
}

void WriteFile(const std::string& path, const std::string& text) {
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

std::string ReadFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

int CountShmFiles() {
  int n = 0;
  std::error_code ec;
  for (auto& e : std::filesystem::directory_iterator("/dev/shm", ec)) {
    if (e.path().filename().string().rfind("fastrtps_", 0) == 0) ++n;
  }
  return n;
}

std::vector<std::string> ShmFiles() {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto& e : std::filesystem::directory_iterator("/dev/shm", ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("fastrtps_", 0) == 0 || n.rfind("sem.fastrtps_", 0) == 0) out.push_back(n);
  }
  return out;
}

namespace {

bool IsParticipantSegment(const std::string& n) {
  // "fastrtps_port<N>" files are the per-port listening queues (and their "sem.…_mutex"
  // semaphores) Fast DDS keeps for reuse (removed by `fastdds shm clean`), and "_el" are their locks.
  return n.find("_el") == std::string::npos && n.find("fastrtps_port") == std::string::npos;
}

// /dev/shm names mapped by process `pid` (every live process when pid ≤ 0).
std::set<std::string> MappedShm(pid_t pid) {
  std::set<std::string> mapped;
  auto read = [&mapped](const std::filesystem::path& proc) {
    std::ifstream maps(proc / "maps");
    std::string line;
    while (std::getline(maps, line)) {
      auto pos = line.find("/dev/shm/");
      if (pos != std::string::npos) mapped.insert(line.substr(pos + 9));
    }
  };
  if (pid > 0) {
    read(std::filesystem::path("/proc") / std::to_string(pid));
    return mapped;
  }
  std::error_code ec;
  for (auto& p : std::filesystem::directory_iterator("/proc", ec)) read(p.path());
  return mapped;
}

}  // namespace

std::vector<std::string> LeakedShmFiles(const std::vector<std::string>& before) {
  std::set<std::string> old(before.begin(), before.end());
  std::vector<std::string> fresh;
  for (auto& n : ShmFiles()) {
    if (!old.count(n) && IsParticipantSegment(n)) fresh.push_back(n);
  }
  if (fresh.empty()) return fresh;
  return UnmappedShmFiles(fresh);
}

std::vector<std::string> ShmSegmentsMappedBy(pid_t pid) {
  std::vector<std::string> out;
  for (const auto& n : MappedShm(pid)) {
    if (n.rfind("fastrtps_", 0) == 0 && IsParticipantSegment(n)) out.push_back(n);
  }
  return out;
}

std::vector<std::string> UnmappedShmFiles(const std::vector<std::string>& names) {
  const std::set<std::string> mapped = MappedShm(-1);
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& n : names) {
    if (!mapped.count(n) && std::filesystem::exists(std::filesystem::path("/dev/shm") / n, ec)) out.push_back(n);
  }
  return out;
}

std::vector<std::string> ReleasedShmFiles(const std::vector<std::string>& names) {
  const std::set<std::string> mapped = MappedShm(-1);
  std::vector<std::string> out;
  for (const auto& n : names) {
    if (!mapped.count(n)) out.push_back(n);
  }
  return out;
}

bool UdpPortBound(pid_t pid, int port) {
  // Lines: "sl local_address rem_address st ...", local_address = HEXIP:HEXPORT.
  for (const char* table : {"udp", "udp6"}) {
    std::ifstream f("/proc/" + std::to_string(pid) + "/net/" + table);
    std::string line;
    std::getline(f, line);  // header
    while (std::getline(f, line)) {
      std::istringstream in(line);
      std::string sl, local;
      in >> sl >> local;
      const auto colon = local.rfind(':');
      if (colon != std::string::npos && std::stoi(local.substr(colon + 1), nullptr, 16) == port) return true;
    }
  }
  return false;
}

bool WaitFor(const std::function<bool()>& pred, double timeout_s, double poll_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::duration<double>(poll_s));
  }
  return pred();
}

void ForEachJsonLine(const std::string& path, const std::function<void(const Json&)>& f) {
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    const Json j = ParseJson(line);
    if (!j.is_discarded() && j.is_object()) f(j);  // a line being written is skipped
  }
}

namespace {
bool From(const Json& j, const std::string& role, const std::string& id) {
  return j.value("role", "") == role && j.value("id", "") == id;
}
}  // namespace

double LastMonitorMetric(const std::string& jsonl, const std::string& role, const std::string& id, const std::string& metric) {
  double v = -1;
  ForEachJsonLine(jsonl, [&](const Json& j) {
    if (j.value("type", "") != "throughput" || !From(j, role, id)) return;
    auto m = j.find("metrics");
    if (m == j.end() || !m->is_object()) return;
    auto x = m->find(metric);
    if (x != m->end() && x->is_number()) v = x->get<double>();
  });
  return v;
}

bool MonitorSaw(const std::string& jsonl, const std::string& role, const std::string& id) {
  bool seen = false;
  ForEachJsonLine(jsonl, [&](const Json& j) { seen = seen || From(j, role, id); });
  return seen;
}

std::string BinaryPath(const std::string& name) {
#ifdef RDAR_BINARY_DIR
  return std::string(RDAR_BINARY_DIR) + "/bin/" + name;
#else
  return "bin/" + name;
#endif
}

}  // namespace rdar::testing
