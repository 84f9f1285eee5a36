#include "common/sim/abort_context.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstring>
#include <mutex>

namespace rdar::sim {
namespace {

// Plain fields: written by the simulator's thread, read by a signal handler on (in practice) the
// same thread; `valid` is set last, with release order, so a reader on another thread sees a whole
// episode start.
struct Record {
  char scenario[480] = {};
  uint64_t seed = 0;
  bool policy = true;
  SimPhase phase = SimPhase::kIdle;
  StepRecord last;
};
Record g_record;
std::atomic<bool> g_valid{false};
struct sigaction g_previous;
std::once_flag g_installed;

// Async-signal-safe formatting into a fixed buffer.
class Line {
 public:
  void Add(const char* s) {
    while (*s && n_ < sizeof(buf_) - 1) buf_[n_++] = *s++;
  }
  void Add(uint64_t v) {
    char tmp[24];
    int k = 0;
    do {
      tmp[k++] = static_cast<char>('0' + v % 10);
      v /= 10;
    } while (v && k < 24);
    while (k && n_ < sizeof(buf_) - 1) buf_[n_++] = tmp[--k];
  }
  void AddInt(long long v) {
    if (v < 0) {
      Add("-");
      Add(static_cast<uint64_t>(-(v + 1)) + 1);
    } else {
      Add(static_cast<uint64_t>(v));
    }
  }
  // Fixed point with `digits` decimals; non-finite and huge values by name.
  void Add(double v, int digits) {
    if (std::isnan(v)) return Add("nan");
    if (std::isinf(v)) return Add(v < 0 ? "-inf" : "inf");
    if (std::fabs(v) >= 1e15) return Add(v < 0 ? "-huge" : "huge");
    if (v < 0) {
      Add("-");
      v = -v;
    }
    uint64_t scale = 1;
    for (int i = 0; i < digits; ++i) scale *= 10;
    const uint64_t fixed = static_cast<uint64_t>(v * static_cast<double>(scale) + 0.5);
    Add(fixed / scale);
    if (digits == 0) return;
    Add(".");
    uint64_t frac = fixed % scale;
    for (uint64_t d = scale / 10; d > 0; d /= 10) {
      const char c[2] = {static_cast<char>('0' + frac / d), 0};
      Add(c);
      frac %= d;
    }
  }
  const char* data() const { return buf_; }
  size_t size() const { return n_; }

 private:
  char buf_[1024] = {};
  size_t n_ = 0;
};

const char* PhaseName(SimPhase p) {
  switch (p) {
    case SimPhase::kLoad: return "load";
    case SimPhase::kWarmStart: return "warm start";
    case SimPhase::kInsertEgo: return "ego insertion";
    case SimPhase::kStep: return "step";
    case SimPhase::kIdle: break;
  }
  return "no episode";
}

void Format(Line* l) {
  l->Add("sim: SIGABRT during ");
  if (!g_valid.load(std::memory_order_acquire)) {
    l->Add("no recorded episode");
    return;
  }
  const Record& r = g_record;
  const StepRecord& st = r.last;
  l->Add(PhaseName(r.phase));
  l->Add(" of scenario '");
  l->Add(r.scenario);
  l->Add("' seed ");
  l->Add(r.seed);
  l->Add(r.policy ? " (policy ego)" : " (log ego)");
  if (st.step < 0) return;
  l->Add(": step ");
  l->AddInt(st.step);
  l->Add(", SUMO time ");
  l->Add(st.time_s, 1);
  l->Add(" s, ego centre (");
  l->Add(st.x, 2);
  l->Add(", ");
  l->Add(st.y, 2);
  l->Add(") yaw ");
  l->Add(st.yaw_rad, 3);
  l->Add(" rad speed ");
  l->Add(st.speed_mps, 2);
  l->Add(" m/s");
  if (st.has_push) {
    l->Add(", last moveToXY front (");
    l->Add(st.push_x, 2);
    l->Add(", ");
    l->Add(st.push_y, 2);
    l->Add(") angle ");
    l->Add(st.push_angle_deg, 2);
    l->Add(" deg");
  }
}

void OnAbort(int sig, siginfo_t* info, void* uctx) {
  const int saved_errno = errno;
  Line l;
  Format(&l);
  l.Add("\n");
  for (size_t off = 0; off < l.size();) {
    const ssize_t w = ::write(STDERR_FILENO, l.data() + off, l.size() - off);
    if (w <= 0) break;
    off += static_cast<size_t>(w);
  }
  errno = saved_errno;
  // The handler that was there before, if any; else return: abort() then restores the default
  // action and raises SIGABRT again.
  if (g_previous.sa_flags & SA_SIGINFO) {
    if (g_previous.sa_sigaction) g_previous.sa_sigaction(sig, info, uctx);
  } else if (g_previous.sa_handler != SIG_DFL && g_previous.sa_handler != SIG_IGN && g_previous.sa_handler) {
    g_previous.sa_handler(sig);
  }
}

}  // namespace

void InstallAbortContextReport() {
  std::call_once(g_installed, [] {
    struct sigaction sa;
    std::memset(&sa, 0, sizeof(sa));
    sa.sa_sigaction = &OnAbort;
    sa.sa_flags = SA_SIGINFO;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGABRT, &sa, &g_previous);
  });
}

void RecordEpisodeStart(const std::string& scenario, uint64_t seed, bool policy_ego) {
  g_valid.store(false, std::memory_order_relaxed);
  Record& r = g_record;
  const size_t n = std::min(scenario.size(), sizeof(r.scenario) - 1);
  std::memcpy(r.scenario, scenario.data(), n);
  r.scenario[n] = 0;
  r.seed = seed;
  r.policy = policy_ego;
  r.phase = SimPhase::kLoad;
  r.last = StepRecord{};
  g_valid.store(true, std::memory_order_release);
}

void RecordPhase(SimPhase phase) { g_record.phase = phase; }

void RecordStep(const StepRecord& step) {
  g_record.phase = SimPhase::kStep;
  g_record.last = step;
}

std::string AbortContextLine() {
  Line l;
  Format(&l);
  return std::string(l.data(), l.size());
}

}  // namespace rdar::sim
