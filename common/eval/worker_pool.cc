#include "common/eval/worker_pool.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <deque>
#include <map>

#include <fmt/format.h>

#include "common/core/log.h"

namespace rdar::eval {
namespace {

volatile sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }

bool WriteAll(int fd, const std::string& s) {
  size_t off = 0;
  while (off < s.size()) {
    const ssize_t n = ::write(fd, s.data() + off, s.size() - off);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    off += static_cast<size_t>(n);
  }
  return true;
}

std::string OneLine(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

constexpr long kIdle = -1;

struct Worker {
  pid_t pid = -1;
  int in = -1, out = -1;  // our ends: write jobs to in, read answers from out
  std::string buf;
  long job = kIdle;       // job index in flight
  int id = 0;
};

Result<Worker> Spawn(const PoolOptions& o, int id) {
  int to_child[2], from_child[2];
  if (::pipe2(to_child, O_CLOEXEC) != 0) return Status::IoError(fmt::format("pipe: {}", std::strerror(errno)));
  if (::pipe2(from_child, O_CLOEXEC) != 0) {
    ::close(to_child[0]);
    ::close(to_child[1]);
    return Status::IoError(fmt::format("pipe: {}", std::strerror(errno)));
  }
  std::vector<char*> argv;
  for (const std::string& a : o.argv) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    for (int fd : {to_child[0], to_child[1], from_child[0], from_child[1]}) ::close(fd);
    return Status::IoError(fmt::format("fork: {}", std::strerror(errno)));
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(1);
    ::dup2(to_child[0], 0);
    ::dup2(from_child[1], 1);
    ::execv(o.program.c_str(), argv.data());
    ::_exit(127);
  }
  ::close(to_child[0]);
  ::close(from_child[1]);
  Worker w;
  w.pid = pid;
  w.in = to_child[1];
  w.out = from_child[0];
  w.id = id;
  return w;
}

// Closes our ends and reaps the process (if not reaped yet).
void Retire(Worker* w) {
  if (w->in >= 0) ::close(w->in);
  if (w->out >= 0) ::close(w->out);
  w->in = w->out = -1;
  if (w->pid > 0) {
    int st = 0;
    ::waitpid(w->pid, &st, 0);
  }
  w->pid = -1;
}

}  // namespace

Status WorkerPool::Run(const std::vector<PoolJob>& jobs, const std::function<void(const PoolEvent&)>& on_event,
                       const std::function<bool()>& stop) {
  std::deque<long> queue;
  for (size_t i = 0; i < jobs.size(); ++i) queue.push_back(static_cast<long>(i));
  unanswered_ = jobs.size();
  std::vector<Worker> workers;
  Status result = Status::Ok();
  auto shut_down = [&](bool terminate) {
    for (Worker& w : workers) {
      if (terminate && w.pid > 0) ::kill(w.pid, SIGTERM);
      Retire(&w);
    }
  };
  const int n_workers = static_cast<int>(std::min<size_t>(static_cast<size_t>(std::max(0, opt_.workers)), jobs.size()));
  for (int i = 0; i < n_workers; ++i) {
    auto w = Spawn(opt_, i);
    if (!w.ok()) {
      shut_down(true);
      return w.status();
    }
    workers.push_back(w.value());
  }
  auto answer = [&](Worker& w, PoolEvent::Kind kind, std::string text) {
    PoolEvent e;
    e.kind = kind;
    e.job = static_cast<size_t>(w.job);
    e.text = std::move(text);
    e.worker = w.id;
    --unanswered_;
    on_event(e);
  };
  auto dispatch = [&](Worker& w) {
    if (w.pid < 0 || w.job != kIdle || queue.empty()) return;
    w.job = queue.front();
    queue.pop_front();
    WriteAll(w.in, "J " + OneLine(jobs[static_cast<size_t>(w.job)].payload) + "\n");
  };
  std::map<long, int> deaths;
  for (Worker& w : workers) dispatch(w);
  bool stopped = false;
  while (result.ok()) {
    if (stop && stop()) {
      stopped = true;
      break;
    }
    std::vector<pollfd> pfds;
    std::vector<Worker*> who;
    for (Worker& w : workers)
      if (w.pid > 0 && w.job != kIdle) {
        pfds.push_back({w.out, POLLIN, 0});
        who.push_back(&w);
      }
    if (pfds.empty()) break;
    const int n = ::poll(pfds.data(), pfds.size(), 1000);
    if (n < 0 && errno == EINTR) continue;
    for (size_t i = 0; i < pfds.size(); ++i) {
      if (!(pfds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      Worker& w = *who[i];
      char buf[65536];
      const ssize_t r = ::read(w.out, buf, sizeof buf);
      if (r <= 0) {  // the worker died (e.g. an assertion abort): its job runs again on a fresh worker
        int st = 0;
        ::waitpid(w.pid, &st, 0);
        w.pid = -1;
        Retire(&w);
        const std::string why = WIFSIGNALED(st) ? fmt::format("worker died (signal {})", WTERMSIG(st))
                                                : fmt::format("worker exited ({})", WEXITSTATUS(st));
        log::Warn("worker {}: {}{}", w.id, why, w.buf.empty() ? "" : ": " + w.buf);
        if (++deaths[w.job] > jobs[static_cast<size_t>(w.job)].retries) answer(w, PoolEvent::kLost, why);
        else queue.push_front(w.job);
        w.job = kIdle;
        w.buf.clear();
        if (!queue.empty()) {
          auto nw = Spawn(opt_, w.id);
          if (nw.ok()) {
            w = nw.value();
            dispatch(w);
          } else {
            log::Warn("worker {}: not restarted: {}", w.id, nw.status().ToString());
          }
        }
        continue;
      }
      w.buf.append(buf, static_cast<size_t>(r));
      size_t nl;
      while ((nl = w.buf.find('\n')) != std::string::npos) {
        const std::string line = w.buf.substr(0, nl);
        w.buf.erase(0, nl + 1);
        const std::string text = line.size() > 2 ? line.substr(2) : "";
        if (line.rfind("F ", 0) == 0) {
          result = Status::Unavailable(fmt::format("worker {} cannot start: {}", w.id, text));
          break;
        }
        if (w.job == kIdle) {
          log::Warn("worker {}: answer without a job: {}", w.id, line);
          continue;
        }
        if (line.rfind("R ", 0) == 0) answer(w, PoolEvent::kDone, text);
        else if (line.rfind("E ", 0) == 0) answer(w, PoolEvent::kFailed, text);
        else {
          log::Warn("worker {}: unknown answer: {}", w.id, line);
          continue;
        }
        w.job = kIdle;
        if (stop && stop()) break;
        dispatch(w);
      }
    }
  }
  shut_down(stopped || !result.ok());
  if (stopped) return Status::Aborted(fmt::format("stopped with {} jobs unanswered", unanswered_));
  return result;
}

PoolWorker PoolWorker::FromStdio() {
  const int out = ::dup(1);
  ::dup2(2, 1);
  return PoolWorker(0, out);
}

bool PoolWorker::Say(char tag, const std::string& text) { return WriteAll(out_, std::string(1, tag) + " " + OneLine(text) + "\n"); }

void PoolWorker::Fatal(const Status& why) { Say('F', why.ToString()); }

int PoolWorker::Serve(const std::function<Result<std::string>(const std::string& payload)>& handle) {
  char buf[4096];
  std::string pending;
  for (;;) {
    const size_t nl = pending.find('\n');
    if (nl == std::string::npos) {
      const ssize_t n = ::read(in_, buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) return 0;  // the master is gone or done
      pending.append(buf, static_cast<size_t>(n));
      continue;
    }
    const std::string line = pending.substr(0, nl);
    pending.erase(0, nl + 1);
    if (line.rfind("J ", 0) != 0) {
      Say('E', "unknown command '" + line + "'");
      continue;
    }
    auto r = handle(line.substr(2));
    if (r.ok()) Say('R', r.value());
    else Say('E', r.status().ToString());
  }
}

void InstallStopSignals() {
  signal(SIGINT, OnSignal);
  signal(SIGTERM, OnSignal);
  signal(SIGPIPE, SIG_IGN);
}

bool StopSignalled() { return g_stop != 0; }

}  // namespace rdar::eval
