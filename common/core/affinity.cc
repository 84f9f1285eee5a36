#include "common/core/affinity.h"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <string>

#include <pthread.h>
#include <sched.h>
#include <sys/types.h>

#include <fmt/format.h>

namespace rdar {
namespace {
cpu_set_t One(int cpu) {
  cpu_set_t s;
  CPU_ZERO(&s);
  CPU_SET(cpu, &s);
  return s;
}
}  // namespace

Result<std::vector<int>> AllowedCpus() {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0)
    return Status::Internal(fmt::format("sched_getaffinity failed: {}", std::strerror(errno)));
  std::vector<int> out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &allowed)) out.push_back(c);
  if (out.empty()) return Status::Internal("sched_getaffinity: no CPU allowed");
  return out;
}

Result<int> NthAllowedCpu(int n) {
  if (n < 0) return Status::InvalidArgument(fmt::format("CPU index {} is negative", n));
  RDAR_ASSIGN_OR_RETURN(std::vector<int> cpus, AllowedCpus());
  return cpus[static_cast<size_t>(n) % cpus.size()];
}

Status PinThisThreadTo(int cpu) {
  if (cpu < 0 || cpu >= CPU_SETSIZE) return Status::InvalidArgument(fmt::format("CPU {} out of range", cpu));
  const cpu_set_t one = One(cpu);
  if (const int e = pthread_setaffinity_np(pthread_self(), sizeof(one), &one); e != 0)
    return Status::Internal(fmt::format("pthread_setaffinity_np(CPU {}) failed: {}", cpu, std::strerror(e)));
  return Status::Ok();
}

Result<int> PinAllThreadsTo(int cpu) {
  RDAR_RETURN_IF_ERROR(PinThisThreadTo(cpu));  // first: threads it creates from now on inherit it
  const cpu_set_t one = One(cpu);
  int pinned = 0;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/proc/self/task", ec)) {
    const std::string name = e.path().filename().string();
    char* end = nullptr;
    const long tid = std::strtol(name.c_str(), &end, 10);
    if (end == name.c_str() || *end != '\0') continue;
    if (sched_setaffinity(static_cast<pid_t>(tid), sizeof(one), &one) != 0) {
      if (errno == ESRCH) continue;  // the thread ended meanwhile
      return Status::Internal(fmt::format("sched_setaffinity(thread {}, CPU {}) failed: {}", tid, cpu, std::strerror(errno)));
    }
    ++pinned;
  }
  if (ec) return Status::Internal(fmt::format("cannot list /proc/self/task: {}", ec.message()));
  return pinned;
}

Status UnpinThisThread(const std::vector<int>& cpus) {
  cpu_set_t s;
  CPU_ZERO(&s);
  for (int c : cpus)
    if (c >= 0 && c < CPU_SETSIZE) CPU_SET(c, &s);
  if (CPU_COUNT(&s) == 0) return Status::InvalidArgument("no CPU to run on");
  if (const int e = pthread_setaffinity_np(pthread_self(), sizeof(s), &s); e != 0)
    return Status::Internal(fmt::format("pthread_setaffinity_np failed: {}", std::strerror(e)));
  return Status::Ok();
}

}  // namespace rdar
