// rdar_eval: closed-loop evaluation of relevance methods (RDAR and the baselines) × k values ×
// evaluation scenario seeds, in parallel over worker processes (libsumo allows one simulation per
// process, so the command re-executes itself with --worker, N times, and hands out jobs over pipes),
// resumable (finished episodes are lines of <out>/episodes.jsonl and are never redone), and the
// report folder <out>/report: Table 1 (Markdown + CSV), metrics against k, complexity, pictures.
// Thin main over common/eval (plan.h, runner.h, worker_pool.h).
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/log.h"
#include "common/eval/plan.h"
#include "common/eval/worker_pool.h"
#include "common/sim/scenario_files.h"
#include "common/sim/sumo_home.h"

namespace fs = std::filesystem;
using namespace rdar;
using namespace rdar::eval;

namespace {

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

// ---- Worker: the jobs' payloads are "<job index>" or "pictures <dir>" ------------------------------

constexpr const char* kPicturesJob = "pictures ";

int WorkerMain(const EvalOptions& o) {
  PoolWorker worker = PoolWorker::FromStdio();  // SUMO printing to stdout must not corrupt the protocol
  auto sim = MakeEvalSimulator(o);
  if (!sim.ok()) {
    worker.Fatal(sim.status());
    return 1;
  }
  double flops = -1;
  auto policy = MakeDrivingPolicy(o.driving, o.sim.scene, &flops);
  if (!policy.ok()) {
    worker.Fatal(policy.status());
    return 1;
  }
  auto jobs = BuildJobs(o);
  if (!jobs.ok()) {
    worker.Fatal(jobs.status());
    return 1;
  }
  JobExecutor exec(o, sim.value().get(), policy.value(), flops);
  return worker.Serve([&](const std::string& payload) -> Result<std::string> {
    if (payload.rfind(kPicturesJob, 0) == 0) {
      RDAR_ASSIGN_OR_RETURN(int frames, exec.RunPictures(payload.substr(std::strlen(kPicturesJob))));
      return std::to_string(frames);
    }
    const long idx = std::strtol(payload.c_str(), nullptr, 10);
    if (idx < 0 || static_cast<size_t>(idx) >= jobs->size()) return Status::OutOfRange(fmt::format("job index {} out of range", idx));
    RDAR_ASSIGN_OR_RETURN(EpisodeRecord r, exec.Run((*jobs)[static_cast<size_t>(idx)]));
    return ToJsonLine(r);
  });
}

// ---- Master ---------------------------------------------------------------------------------------

std::string Eta(double s) {
  if (!(s >= 0) || s > 1e7) return "?";
  const int t = static_cast<int>(s);
  return t >= 3600 ? fmt::format("{}h{:02d}m", t / 3600, t / 60 % 60) : fmt::format("{}m{:02d}s", t / 60, t % 60);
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
  // One fflush per record: the line reaches the file in one write, so a killed run leaves at most
  // a torn last line (dropped when resumed).
  std::FILE* results = std::fopen(results_path.c_str(), "ae");
  if (!results) {
    fmt::print(stderr, "error: {}: cannot open for appending: {}\n", results_path, std::strerror(errno));
    return 1;
  }
  std::setvbuf(results, nullptr, _IOFBF, 1 << 20);
  InstallStopSignals();
  // The pool's job list: the episodes left, then the picture episode.
  std::vector<PoolJob> pool_jobs;
  for (long idx : queue) pool_jobs.push_back({std::to_string(idx), o.retries});
  if (want_pictures) pool_jobs.push_back({kPicturesJob + pic_dir, 0});
  size_t finished = 0, failed = 0;
  const auto t0 = std::chrono::steady_clock::now();
  WorkerPool pool({"/proc/self/exe", worker_args, o.workers});
  auto record = [&](const EpisodeRecord& r) {
    std::fputs((ToJsonLine(r) + "\n").c_str(), results);
    std::fflush(results);
    records.push_back(r);
    ++finished;
    if (r.failed()) ++failed;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const size_t left = pool.unanswered() - (want_pictures ? 1 : 0);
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
  auto on_event = [&](const PoolEvent& e) {
    if (want_pictures && e.job + 1 == pool_jobs.size()) {  // the picture episode
      want_pictures = false;
      if (e.kind == PoolEvent::kDone) fmt::print(stderr, "pictures: {} frames in {}\n", e.text, pic_dir);
      else if (e.kind == PoolEvent::kFailed) log::Warn("pictures: {}", e.text);
      return;
    }
    const long idx = queue[e.job];
    if (e.kind == PoolEvent::kDone) {
      auto rec = FromJsonLine(e.text);
      if (rec.ok()) record(rec.value());
      else log::Warn("worker {}: bad result line: {}", e.worker, rec.status().ToString());
      return;
    }
    if (e.kind == PoolEvent::kFailed) log::Warn("job {} ({}): {}", idx, (*jobs)[static_cast<size_t>(idx)].Key(o), e.text);
    record(failed_record(idx, e.text));
  };
  const Status run = pool.Run(pool_jobs, on_event, [] { return StopSignalled(); });
  std::fclose(results);
  if (!run.ok()) {
    if (run.kind() != ErrorKind::kAborted) fmt::print(stderr, "error: {}\n", run.message());
    fmt::print(stderr, "rdar_eval: stopped; {} episodes recorded in {} (run again to resume)\n", already + finished, results_path);
    return run.kind() == ErrorKind::kAborted ? 130 : 1;
  }
  Status rep = WriteReportFolder(o, records);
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
      "(table1.md/.csv, table1_by_scenario.md, metrics_vs_k.png/.csv, complexity.png/.csv, pictures/)."};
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
