// rdar_eval: closed-loop evaluation of relevance methods (RDAR and the baselines) × k values ×
// evaluation scenario seeds, in parallel over worker processes (libsumo allows one simulation per
// process, so the command re-executes itself with --worker, N times, and hands out jobs over pipes),
// resumable (finished episodes are lines of <out>/episodes.jsonl and are never redone), and the
// report folder <out>/report: Table 1 (Markdown + CSV), metrics against k, complexity, pictures.
// Thin main over common/eval (plan.h, runner.h, report.h).
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/log.h"
#include "common/eval/metrics.h"
#include "common/eval/plan.h"
#include "common/eval/report.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/scenario_files.h"
#include "common/sim/sumo_simulator.h"

namespace fs = std::filesystem;
using namespace rdar;
using namespace rdar::eval;

namespace {

volatile sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }

struct Cli {
  std::string config, out;
  int workers = 0;
  std::vector<std::string> scenarios;
  int seeds = 0;
  int max_episodes = -2;
  std::string backend;
  bool report_only = false, no_pictures = false, worker = false;
};

Status ApplyOverrides(const Cli& c, EvalOptions* o) {
  if (!c.out.empty()) o->out_dir = c.out;
  if (c.workers > 0) o->workers = c.workers;
  if (!c.scenarios.empty()) {
    o->scenarios.clear();
    for (const std::string& s : c.scenarios) o->scenarios.push_back(fs::absolute(s).string());
    o->scenario_sets.clear();
  }
  if (c.seeds > 0) o->seeds_per_scenario = c.seeds;
  if (c.max_episodes >= -1) o->max_episodes = c.max_episodes;
  if (!c.backend.empty()) o->sim.backend = c.backend;
  return o->Validate();
}

Result<std::unique_ptr<sim::Simulator>> MakeSimulator(const EvalOptions& o) {
  if (o.sim.backend == "fake") {
    sim::FakeOptions fo;
    if (o.fake_node) {
      ConfigSection s(o.fake_node, "config", "fake");
      RDAR_RETURN_IF_ERROR(LoadAndValidate(s, &fo));
    }
    RDAR_ASSIGN_OR_RETURN(auto f, sim::FakeSimulator::Create(o.sim, fo));
    return std::unique_ptr<sim::Simulator>(std::move(f));
  }
  sim::SumoOptions so;
  if (o.sumo_node) {
    ConfigSection s(o.sumo_node, "config", "sumo");
    RDAR_RETURN_IF_ERROR(LoadAndValidate(s, &so));
  }
  if (o.state_cache) so.DefaultStateCacheDir(o.out_dir);
  RDAR_ASSIGN_OR_RETURN(auto s, sim::SumoSimulator::Create(o.sim, so));
  return std::unique_ptr<sim::Simulator>(std::move(s));
}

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

// ---- Worker: jobs in on stdin ("J <index>" | "P <dir>"), results out on the original stdout ------

int WorkerMain(const EvalOptions& o) {
  const int out = ::dup(1);
  ::dup2(2, 1);  // SUMO and anything else printing to stdout must not corrupt the protocol
  auto say = [&](const std::string& line) { return WriteAll(out, line + "\n"); };
  auto sim = MakeSimulator(o);
  if (!sim.ok()) {
    say("F " + sim.status().ToString());
    return 1;
  }
  double flops = -1;
  auto policy = MakeDrivingPolicy(o.driving, o.sim.scene, &flops);
  if (!policy.ok()) {
    say("F " + policy.status().ToString());
    return 1;
  }
  auto jobs = BuildJobs(o);
  if (!jobs.ok()) {
    say("F " + jobs.status().ToString());
    return 1;
  }
  JobExecutor exec(o, sim.value().get(), policy.value(), flops);
  std::string line;
  char buf[4096];
  std::string pending;
  for (;;) {
    const size_t nl = pending.find('\n');
    if (nl == std::string::npos) {
      const ssize_t n = ::read(0, buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) return 0;  // master gone or done
      pending.append(buf, static_cast<size_t>(n));
      continue;
    }
    line = pending.substr(0, nl);
    pending.erase(0, nl + 1);
    if (line.rfind("J ", 0) == 0) {
      const long idx = std::strtol(line.c_str() + 2, nullptr, 10);
      if (idx < 0 || static_cast<size_t>(idx) >= jobs->size()) {
        say(fmt::format("E job index {} out of range", idx));
        continue;
      }
      const Job& job = (*jobs)[static_cast<size_t>(idx)];
      auto r = exec.Run(job);
      if (r.ok()) say("R " + ToJsonLine(r.value()));
      else say("E " + r.status().ToString());
    } else if (line.rfind("P ", 0) == 0) {
      auto n = exec.RunPictures(line.substr(2));
      if (n.ok()) say(fmt::format("D {}", n.value()));
      else say("E " + n.status().ToString());
    } else {
      say("E unknown command '" + line + "'");
    }
  }
}

// ---- Master ---------------------------------------------------------------------------------------

struct Worker {
  pid_t pid = -1;
  int in = -1, out = -1;  // our ends: write jobs to in, read results from out
  std::string buf;
  long job = -1;          // job index in flight (-1 idle, -2 pictures)
  int id = 0;
};

Result<Worker> Spawn(const std::vector<std::string>& args, int id) {
  int to_child[2], from_child[2];
  if (::pipe2(to_child, O_CLOEXEC) != 0 || ::pipe2(from_child, O_CLOEXEC) != 0)
    return Status::IoError(fmt::format("pipe: {}", std::strerror(errno)));
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) return Status::IoError(fmt::format("fork: {}", std::strerror(errno)));
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(1);
    ::dup2(to_child[0], 0);
    ::dup2(from_child[1], 1);
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv("/proc/self/exe", argv.data());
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

std::string Eta(double s) {
  if (!(s >= 0) || s > 1e7) return "?";
  const int t = static_cast<int>(s);
  return t >= 3600 ? fmt::format("{}h{:02d}m", t / 3600, t / 60 % 60) : fmt::format("{}m{:02d}s", t / 60, t % 60);
}

Status WriteReport(const EvalOptions& o, const std::vector<EpisodeRecord>& records, bool measure_complexity) {
  const std::string dir = o.out_dir + "/report";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Status::IoError(fmt::format("{}: {}", dir, ec.message()));
  ReportInputs in;
  in.stats = Aggregate(records);
  in.table_k = o.table_k;
  in.paired = PairedCollisions(records, o.table_k, {"no_filter", "closest"});
  if (o.curve_episodes >= 0) {
    RDAR_ASSIGN_OR_RETURN(auto subset, CurveRecords(o, records));
    in.curve_stats = Aggregate(subset);
  }
  if (measure_complexity && !o.complexity_ns.empty()) {
    double flops = -1;
    RDAR_ASSIGN_OR_RETURN(auto policy, MakeDrivingPolicy(o.driving, o.sim.scene, &flops));
    std::vector<std::unique_ptr<RelevanceScorer>> owned;
    std::vector<RelevanceScorer*> scorers;
    for (const MethodOptions& m : o.methods) {
      if (m.kind == "no_filter") continue;
      RDAR_ASSIGN_OR_RETURN(auto s, MakeScorer(m, o.sim.scene, policy, flops));
      scorers.push_back(s.get());
      owned.push_back(std::move(s));
    }
    if (!scorers.empty()) {
      RDAR_ASSIGN_OR_RETURN(in.complexity, MeasureComplexity(scorers, o.sim.scene, o.complexity_ns, o.complexity_reps));
      RDAR_RETURN_IF_ERROR(WriteComplexityCsv(in.complexity, dir + "/complexity.csv"));
      RDAR_RETURN_IF_ERROR(WriteComplexityPlot(in.complexity, dir + "/complexity.png"));
    }
  }
  RDAR_RETURN_IF_ERROR(WriteTable1Markdown(in, dir + "/table1.md"));
  RDAR_RETURN_IF_ERROR(WriteTable1Csv(in, dir + "/table1.csv"));
  RDAR_RETURN_IF_ERROR(WritePairedCsv(in, dir + "/paired.csv"));
  RDAR_RETURN_IF_ERROR(WriteAllStatsCsv(in, dir + "/metrics_vs_k.csv"));
  Status fig = WriteMetricsVsK(in, dir + "/metrics_vs_k.png");
  if (!fig.ok()) log::Warn("metrics-vs-k figure not written: {}", fig.ToString());
  return Status::Ok();
}

int MasterMain(const EvalOptions& o, const Cli& cli, const std::vector<std::string>& worker_args) {
  std::error_code ec;
  fs::create_directories(o.out_dir, ec);
  if (ec) {
    fmt::print(stderr, "error: {}: {}\n", o.out_dir, ec.message());
    return 1;
  }
  const std::string results_path = o.out_dir + "/episodes.jsonl";
  int torn = 0;
  auto existing = ReadResults(results_path, &torn);
  if (!existing.ok()) {
    fmt::print(stderr, "error: {}\n", existing.status().ToString());
    return 1;
  }
  if (torn > 0) {  // rewrite without the torn tail so appends start on a fresh line
    std::string tmp = results_path + ".tmp";
    {
      std::ofstream f(tmp, std::ios::trunc);
      for (const EpisodeRecord& r : existing.value()) f << ToJsonLine(r) << "\n";
    }
    fs::rename(tmp, results_path, ec);
    log::Warn("{}: dropped a torn last line (killed run)", results_path);
  }
  std::vector<EpisodeRecord> records = existing.value();
  std::set<std::string> done;
  for (const EpisodeRecord& r : records) done.insert(r.Key());
  auto jobs = BuildJobs(o);
  if (!jobs.ok()) {
    fmt::print(stderr, "error: {}\n", jobs.status().ToString());
    return 1;
  }
  std::deque<long> queue;
  for (size_t i = 0; i < jobs->size(); ++i)
    if (!done.count((*jobs)[i].Key(o))) queue.push_back(static_cast<long>(i));
  const size_t total = jobs->size(), already = total - queue.size();
  if (!cli.report_only && !queue.empty()) {
    // Refuse a scenario that does not load or a method whose weights are missing before any job
    // starts (otherwise every job of it fails, one by one).
    ScenarioProbe probe;
    if (o.sim.backend == "sumo") probe = [](const std::string& sc) { return sim::ProbeSumoScenario(sc); };
    if (Status s = Preflight(o, probe); !s.ok()) {
      fmt::print(stderr, "error: {}\n", s.ToString());
      return 2;
    }
  }
  auto episodes = EvalEpisodes(o);
  fmt::print(stderr, "rdar_eval: {} methods, k in [{}], {} scenario seeds: {} jobs (incl. log runs), {} already done, {} to run on {} workers\n",
             o.methods.size(), fmt::join(o.ks, ","), episodes.ok() ? episodes->size() : 0, total, already, queue.size(),
             queue.empty() ? 0 : std::min<size_t>(static_cast<size_t>(o.workers), queue.size()));
  const std::string pic_dir = o.out_dir + "/report/pictures";
  bool want_pictures = !cli.no_pictures && o.pictures.frames > 0 && !fs::exists(pic_dir + "/frame_000.png");
  if (cli.report_only) {
    queue.clear();
    want_pictures = false;
  }
  const int fd = ::open(results_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) {
    fmt::print(stderr, "error: {}: cannot open for appending: {}\n", results_path, std::strerror(errno));
    return 1;
  }
  signal(SIGINT, OnSignal);
  signal(SIGTERM, OnSignal);
  signal(SIGPIPE, SIG_IGN);
  std::vector<Worker> workers;
  const int n_workers = static_cast<int>(std::min<size_t>(static_cast<size_t>(o.workers), queue.size() + (want_pictures ? 1 : 0)));
  for (int i = 0; i < n_workers; ++i) {
    auto w = Spawn(worker_args, i);
    if (!w.ok()) {
      fmt::print(stderr, "error: {}\n", w.status().ToString());
      return 1;
    }
    workers.push_back(w.value());
  }
  std::map<long, int> attempts;
  size_t finished = 0, failed = 0;
  int exit_code = 0;
  const auto t0 = std::chrono::steady_clock::now();
  auto record = [&](const EpisodeRecord& r) {
    WriteAll(fd, ToJsonLine(r) + "\n");
    records.push_back(r);
    ++finished;
    if (r.failed()) ++failed;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const size_t left = queue.size() + std::count_if(workers.begin(), workers.end(), [](const Worker& w) { return w.job >= 0; });
    fmt::print(stderr, "[{}/{}] {} k={} {} seed {}: {} steps, {}{}{}{}progress {:.0f} m, comfort {:.2f} ({:.1f} s) — {} failed, ETA {}\n",
               already + finished, total, r.method, r.k == kAllAgents ? std::string("all") : std::to_string(r.k),
               fs::path(r.scenario).filename().string(), r.seed, r.steps, r.collision ? "COLLISION " : "", r.off_road ? "OFF-ROAD " : "",
               r.red_light ? "RED " : "", r.stop_line ? "STOP-LINE " : "", r.progress_m, r.comfort_mean, r.wall_s, failed,
               Eta(el / finished * left));
  };
  auto failed_record = [&](long idx, const std::string& why) {
    const Job& j = (*jobs)[static_cast<size_t>(idx)];
    EpisodeRecord r;
    r.method = j.kind == Job::kLog ? kLogMethod : o.methods[static_cast<size_t>(j.method)].Label();
    r.k = j.kind == Job::kLog ? kAllAgents : j.k;
    r.scenario = j.scenario;
    r.seed = j.seed;
    r.done_reason = "sim_error: " + why;
    return r;
  };
  auto dispatch = [&](Worker& w) {
    if (w.pid < 0 || w.job != -1) return;
    if (!queue.empty()) {
      w.job = queue.front();
      queue.pop_front();
      WriteAll(w.in, fmt::format("J {}\n", w.job));
    } else if (want_pictures) {
      want_pictures = false;
      w.job = -2;
      WriteAll(w.in, fmt::format("P {}\n", pic_dir));
    }
  };
  for (Worker& w : workers) dispatch(w);
  while (!g_stop) {
    std::vector<pollfd> pfds;
    std::vector<Worker*> who;
    for (Worker& w : workers)
      if (w.pid > 0 && w.job != -1) {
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
      if (r <= 0) {  // worker died (e.g. a SUMO assertion abort): retry its job on a fresh worker
        int st = 0;
        ::waitpid(w.pid, &st, 0);
        w.pid = -1;
        Retire(&w);
        const std::string why = WIFSIGNALED(st) ? fmt::format("worker died (signal {})", WTERMSIG(st)) : fmt::format("worker exited ({})", WEXITSTATUS(st));
        log::Warn("worker {}: {}{}", w.id, why, w.buf.empty() ? "" : ": " + w.buf);
        if (w.job >= 0) {
          if (++attempts[w.job] > o.retries) record(failed_record(w.job, why));
          else queue.push_front(w.job);
        }
        w.job = -1;
        w.buf.clear();
        if (!queue.empty()) {
          auto nw = Spawn(worker_args, w.id);
          if (nw.ok()) {
            w = nw.value();
            dispatch(w);
          }
        }
        continue;
      }
      w.buf.append(buf, static_cast<size_t>(r));
      size_t nl;
      while ((nl = w.buf.find('\n')) != std::string::npos) {
        const std::string line = w.buf.substr(0, nl);
        w.buf.erase(0, nl + 1);
        if (line.rfind("R ", 0) == 0) {
          auto rec = FromJsonLine(line.substr(2));
          if (rec.ok()) record(rec.value());
          else log::Warn("worker {}: bad result line: {}", w.id, rec.status().ToString());
        } else if (line.rfind("D ", 0) == 0) {
          fmt::print(stderr, "pictures: {} frames in {}\n", line.substr(2), pic_dir);
        } else if (line.rfind("E ", 0) == 0) {
          if (w.job >= 0) {
            log::Warn("job {} ({}): {}", w.job, (*jobs)[static_cast<size_t>(w.job)].Key(o), line.substr(2));
            record(failed_record(w.job, line.substr(2)));
          } else {
            log::Warn("pictures: {}", line.substr(2));
          }
        } else if (line.rfind("F ", 0) == 0) {
          fmt::print(stderr, "error: worker {} cannot start: {}\n", w.id, line.substr(2));
          g_stop = 1;
          exit_code = 1;
        }
        if (line.rfind("R ", 0) == 0 || line.rfind("D ", 0) == 0 || line.rfind("E ", 0) == 0) {
          w.job = -1;
          dispatch(w);
        }
      }
    }
  }
  for (Worker& w : workers) {
    if (g_stop && w.pid > 0) ::kill(w.pid, SIGTERM);
    Retire(&w);
  }
  ::close(fd);
  if (g_stop) {
    fmt::print(stderr, "rdar_eval: stopped; {} episodes recorded in {} (run again to resume)\n", already + finished, results_path);
    return exit_code ? exit_code : 130;
  }
  Status rep = WriteReport(o, records, true);
  if (!rep.ok()) {
    fmt::print(stderr, "error: report: {}\n", rep.ToString());
    return 1;
  }
  fmt::print(stderr, "rdar_eval: {} episodes ({} failed this run) in {}; report in {}/report\n", records.size(), failed, results_path,
             o.out_dir);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  CLI::App app{
      "Closed-loop evaluation of relevance methods (RDAR, closest-k, random-k, attribution, no filter) over k values and "
      "evaluation scenario seeds, in parallel worker processes, resumable; writes <out>/episodes.jsonl and <out>/report/ "
      "(table1.md/.csv, metrics_vs_k.png/.csv, complexity.png/.csv, pictures/)."};
  Cli cli;
  app.add_option("--config", cli.config, "YAML config (configs/eval.yaml documents every key)")->required()->check(CLI::ExistingFile);
  app.add_option("--out", cli.out, "run folder (overrides eval.out_dir); an existing one is resumed");
  app.add_option("--workers", cli.workers, "worker processes (overrides eval.workers)")->check(CLI::Range(1, 256));
  app.add_option("--scenario", cli.scenarios, "evaluate on this SUMO scenario instead (.sumocfg, scenario dir or net; repeatable)");
  app.add_option("--seeds", cli.seeds, "episode seeds per --scenario (overrides eval.seeds_per_scenario)")->check(CLI::Range(1, 1000000));
  app.add_option("--max-episodes", cli.max_episodes, "use only the first n scenario seeds (-1: all)")->check(CLI::Range(-1, 100000000));
  app.add_option("--backend,--simulator", cli.backend, "sumo | fake (overrides sim.backend; --simulator is its old name)")->check(CLI::IsMember({"sumo", "fake"}));
  app.add_flag("--report-only", cli.report_only, "only rebuild the report from <out>/episodes.jsonl");
  app.add_flag("--no-pictures", cli.no_pictures, "skip the scene-picture episode");
  app.add_flag("--worker", cli.worker, "internal: run as a worker process (jobs on stdin)")->group("");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging(cli.worker ? "rdar_eval_worker" : "rdar_eval");
  auto o = EvalOptions::LoadFile(cli.config);
  if (!o.ok()) {
    fmt::print(stderr, "error: {}\n", o.status().ToString());
    return 2;
  }
  if (Status s = ApplyOverrides(cli, &o.value()); !s.ok()) {
    fmt::print(stderr, "error: {}\n", s.ToString());
    return 2;
  }
  if (cli.worker) return WorkerMain(o.value());
  std::vector<std::string> worker_args(argv, argv + argc);
  worker_args.push_back("--worker");
  return MasterMain(o.value(), cli, worker_args);
}
