#include "common/testing/testing.h"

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

std::vector<std::string> LeakedShmFiles(const std::vector<std::string>& before) {
  std::set<std::string> old(before.begin(), before.end());
  std::vector<std::string> fresh;
  for (auto& n : ShmFiles()) {
    // Only participant memory segments count: "fastrtps_port<N>" files are the per-port listening
    // queues (and their "sem.…_mutex" semaphores) Fast DDS keeps for reuse (removed by
    // `fastdds shm clean`), and "_el" are their locks.
    if (!old.count(n) && n.find("_el") == std::string::npos && n.find("fastrtps_port") == std::string::npos) fresh.push_back(n);
  }
  if (fresh.empty()) return fresh;
  std::set<std::string> mapped;
  std::error_code ec;
  for (auto& p : std::filesystem::directory_iterator("/proc", ec)) {
    std::ifstream maps(p.path() / "maps");
    std::string line;
    while (std::getline(maps, line)) {
      auto pos = line.find("/dev/shm/");
      if (pos != std::string::npos) mapped.insert(line.substr(pos + 9));
    }
  }
  std::vector<std::string> leaked;
  for (auto& n : fresh) {
    if (!mapped.count(n)) leaked.push_back(n);
  }
  return leaked;
}

std::string BinaryPath(const std::string& name) {
#ifdef RDAR_BINARY_DIR
  return std::string(RDAR_BINARY_DIR) + "/bin/" + name;
#else
  return "bin/" + name;
#endif
}

}  // namespace rdar::testing
