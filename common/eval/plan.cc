#include "common/eval/plan.h"

#include <algorithm>
#include <filesystem>
#include <set>

#include <fmt/format.h>

#include "common/driving/policy_model.h"
#include "common/core/log.h"
#include "common/eval/method_registry.h"
#include "common/eval/metrics.h"
#include "common/eval/report.h"
#include "common/sim/fake_simulator.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"

namespace rdar::eval {
namespace {

Result<const MethodInfo*> InfoOf(const MethodOptions& m) {
  const MethodInfo* info = FindMethod(m.kind);
  if (!info) return Status::InvalidArgument(fmt::format("method '{}': unknown kind '{}'", m.Label(), m.kind));
  return info;
}

}  // namespace

Status PictureJobOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("method", &method));
  RDAR_RETURN_IF_ERROR(s.Read("k", &k));
  RDAR_RETURN_IF_ERROR(s.Read("episode", &episode));
  RDAR_RETURN_IF_ERROR(s.Read("frames", &frames));
  RDAR_RETURN_IF_ERROR(s.Read("every", &every));
  return Status::Ok();
}

Result<EvalOptions> EvalOptions::LoadFile(const std::string& path) {
  EvalOptions o;
  std::string legacy_simulator;
  RDAR_ASSIGN_OR_RETURN(YAML::Node root_node, LoadYamlFile(path));
  if (!root_node.IsMap()) return Status::InvalidArgument(fmt::format("{}: expected a mapping at the top level", path));
  ConfigSection root(root_node, path);
  root.Allow({"methods", "sumo", "fake"});
  auto finish = [&](ConfigSection& s) -> Status {
    Status st = s.Finish();
    return st;
  };
  {
    RDAR_ASSIGN_OR_RETURN(ConfigSection e, root.Section("eval"));
    RDAR_RETURN_IF_ERROR(e.Read("out_dir", &o.out_dir));
    RDAR_RETURN_IF_ERROR(e.Read("workers", &o.workers));
    RDAR_RETURN_IF_ERROR(e.Read("ks", &o.ks));
    RDAR_RETURN_IF_ERROR(e.Read("table_k", &o.table_k));
    RDAR_RETURN_IF_ERROR(e.Read("simulator", &legacy_simulator));  // the old name of sim.backend
    RDAR_RETURN_IF_ERROR(e.Read("scenario_sets", &o.scenario_sets));
    RDAR_RETURN_IF_ERROR(e.Read("scenarios", &o.scenarios));
    RDAR_RETURN_IF_ERROR(e.Read("seeds_per_scenario", &o.seeds_per_scenario));
    RDAR_RETURN_IF_ERROR(e.Read("seed_base", &o.seed_base));
    RDAR_RETURN_IF_ERROR(e.Read("max_episodes", &o.max_episodes));
    RDAR_RETURN_IF_ERROR(e.Read("curve_episodes", &o.curve_episodes));
    RDAR_RETURN_IF_ERROR(e.Read("table_first", &o.table_first));
    RDAR_RETURN_IF_ERROR(e.Read("episode_steps", &o.episode_steps));
    RDAR_RETURN_IF_ERROR(e.Read("action", &o.action));
    RDAR_RETURN_IF_ERROR(e.Read("complexity_ns", &o.complexity_ns));
    RDAR_RETURN_IF_ERROR(e.Read("complexity_reps", &o.complexity_reps));
    RDAR_RETURN_IF_ERROR(e.Read("retries", &o.retries));
    RDAR_RETURN_IF_ERROR(e.Read("state_cache", &o.state_cache));
    RDAR_ASSIGN_OR_RETURN(ConfigSection pics, e.Section("pictures"));
    RDAR_RETURN_IF_ERROR(o.pictures.LoadFrom(pics));
    RDAR_RETURN_IF_ERROR(finish(pics));
    RDAR_RETURN_IF_ERROR(finish(e));
  }
  {
    RDAR_ASSIGN_OR_RETURN(ConfigSection d, root.Section("driving"));
    RDAR_RETURN_IF_ERROR(o.driving.LoadFrom(d));
    RDAR_RETURN_IF_ERROR(finish(d));
  }
  {
    RDAR_ASSIGN_OR_RETURN(ConfigSection s, root.Section("sim"));
    RDAR_RETURN_IF_ERROR(o.sim.LoadFrom(s));
    RDAR_RETURN_IF_ERROR(finish(s));
    RDAR_RETURN_IF_ERROR(sim::ApplyDeprecatedBackend("eval.simulator", legacy_simulator, &o.sim).WithContext(path));
    RDAR_ASSIGN_OR_RETURN(ConfigSection sc, root.Section("scene"));
    RDAR_RETURN_IF_ERROR(o.sim.scene.LoadFrom(sc));
    RDAR_RETURN_IF_ERROR(finish(sc));
  }
  const YAML::Node methods = root_node["methods"];
  if (methods) {
    if (!methods.IsSequence()) return Status::InvalidArgument(fmt::format("{}: key 'methods': expected a list of mappings", path));
    for (size_t i = 0; i < methods.size(); ++i) {
      if (!methods[i].IsMap()) return Status::InvalidArgument(fmt::format("{}: key 'methods[{}]': expected a mapping", path, i));
      ConfigSection m(methods[i], path, fmt::format("methods[{}]", i));
      MethodOptions mo;
      RDAR_RETURN_IF_ERROR(mo.LoadFrom(m));
      RDAR_RETURN_IF_ERROR(m.Finish());
      Status v = mo.Validate();
      if (!v.ok()) return v.WithContext(fmt::format("{}: methods[{}]", path, i));
      o.methods.push_back(mo);
    }
  } else {
    for (const MethodInfo& info : Methods()) {
      if (!info.in_default_plan) continue;
      MethodOptions mo;
      mo.kind = info.kind;
      o.methods.push_back(mo);
    }
  }
  o.sumo_node = root_node["sumo"];
  o.fake_node = root_node["fake"];
  RDAR_RETURN_IF_ERROR(root.Finish());
  Status v = o.Validate();
  if (!v.ok()) return v.WithContext(path);
  return o;
}

Status EvalOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("eval.workers", workers, 1, 256));
  if (ks.empty()) return Status::InvalidArgument("key 'eval.ks': at least one k");
  for (size_t i = 0; i < ks.size(); ++i) RDAR_RETURN_IF_ERROR(CheckRange(fmt::format("eval.ks[{}]", i), ks[i], 1, sim.scene.max_agents));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.table_k", table_k, 1, sim.scene.max_agents));
  if (sim.backend != "sumo" && sim.backend != "fake")
    return Status::InvalidArgument(fmt::format("key 'sim.backend' = '{}': expected sumo | fake", sim.backend));
  if (scenario_sets.empty() && scenarios.empty())
    return Status::InvalidArgument("keys 'eval.scenario_sets' / 'eval.scenarios': give the evaluation scenarios (one of them)");
  if (!scenario_sets.empty() && !scenarios.empty())
    return Status::InvalidArgument("keys 'eval.scenario_sets' and 'eval.scenarios': give only one");
  RDAR_RETURN_IF_ERROR(CheckRange("eval.seeds_per_scenario", seeds_per_scenario, 1, 1000000));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.seed_base", static_cast<double>(seed_base), 0, 9e15));
  if (episode_steps != -1) RDAR_RETURN_IF_ERROR(CheckRange("eval.episode_steps", episode_steps, 1, 100000));
  if (action != "mode" && action != "sample")
    return Status::InvalidArgument(fmt::format("key 'eval.action' = '{}': expected mode | sample", action));
  for (size_t i = 0; i < complexity_ns.size(); ++i)
    RDAR_RETURN_IF_ERROR(CheckRange(fmt::format("eval.complexity_ns[{}]", i), complexity_ns[i], 0, sim.scene.max_agents));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.complexity_reps", complexity_reps, 1, 10000));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.retries", retries, 0, 100));
  if (curve_episodes != -1) RDAR_RETURN_IF_ERROR(CheckRange("eval.curve_episodes", curve_episodes, 0, 1e9));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.pictures.k", pictures.k, 1, sim.scene.max_agents));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.pictures.frames", pictures.frames, 0, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.pictures.every", pictures.every, 1, 100000));
  RDAR_RETURN_IF_ERROR(CheckRange("eval.pictures.episode", pictures.episode, 0, 1e9));
  if (methods.empty()) return Status::InvalidArgument("key 'methods': at least one method");
  std::set<std::string> labels;
  for (size_t i = 0; i < methods.size(); ++i) {
    Status s = methods[i].Validate();
    if (!s.ok()) return s.WithContext(fmt::format("methods[{}]", i));
    if (!labels.insert(methods[i].Label()).second)
      return Status::InvalidArgument(fmt::format("methods[{}]: duplicate method name '{}' (set 'name')", i, methods[i].Label()));
    if (methods[i].Label() == kLogMethod) return Status::InvalidArgument(fmt::format("methods[{}]: the name 'log' is reserved", i));
  }
  if (!pictures.method.empty() && !labels.count(pictures.method))
    return Status::InvalidArgument(fmt::format("key 'eval.pictures.method' = '{}': not one of the methods", pictures.method));
  RDAR_RETURN_IF_ERROR(driving.Validate());
  return sim.Validate();
}

std::string Job::Key(const EvalOptions& o) const {
  if (kind == kLog) return EpisodeKey(kLogMethod, kAllAgents, scenario, seed);
  return EpisodeKey(o.methods[static_cast<size_t>(method)].Label(), k, scenario, seed);
}

Result<std::vector<std::pair<std::string, uint64_t>>> EvalEpisodes(const EvalOptions& o) {
  std::vector<std::pair<std::string, uint64_t>> eps;
  if (!o.scenario_sets.empty()) {
    RDAR_ASSIGN_OR_RETURN(sim::ScenarioSets sets, sim::ReadScenarioSets(o.scenario_sets));
    eps = sets.eval;
    if (eps.empty()) return Status::InvalidArgument(fmt::format("{}: no evaluation scenarios", o.scenario_sets));
  } else {
    // Seed-major order, so a truncated list still spans every scenario.
    for (int s = 0; s < o.seeds_per_scenario; ++s)
      for (const std::string& sc : o.scenarios) eps.emplace_back(sc, static_cast<uint64_t>(o.seed_base + s));
  }
  if (o.max_episodes >= 0 && static_cast<size_t>(o.max_episodes) < eps.size()) eps.resize(static_cast<size_t>(o.max_episodes));
  return eps;
}

Result<std::vector<EpisodeRecord>> CurveRecords(const EvalOptions& o, const std::vector<EpisodeRecord>& records) {
  if (o.curve_episodes < 0) return records;
  RDAR_ASSIGN_OR_RETURN(auto eps, EvalEpisodes(o));
  if (eps.size() > static_cast<size_t>(o.curve_episodes)) eps.resize(static_cast<size_t>(o.curve_episodes));
  const std::set<std::pair<std::string, uint64_t>> keep(eps.begin(), eps.end());
  std::vector<EpisodeRecord> out;
  for (const EpisodeRecord& r : records)
    if (keep.count({r.scenario, r.seed})) out.push_back(r);
  return out;
}

Result<std::vector<Job>> BuildJobs(const EvalOptions& o) {
  RDAR_ASSIGN_OR_RETURN(auto eps, EvalEpisodes(o));
  std::vector<Job> jobs;
  for (size_t e = 0; e < eps.size(); ++e) {
    const auto& [sc, seed] = eps[e];
    const bool curve = o.curve_episodes < 0 || e < static_cast<size_t>(o.curve_episodes);
    Job log;
    log.kind = Job::kLog;
    log.scenario = sc;
    log.seed = seed;
    jobs.push_back(log);
    for (size_t m = 0; m < o.methods.size(); ++m) {
      Job j;
      j.method = static_cast<int>(m);
      j.scenario = sc;
      j.seed = seed;
      RDAR_ASSIGN_OR_RETURN(const MethodInfo* info, InfoOf(o.methods[m]));
      if (!info->sweeps_k) {
        jobs.push_back(j);
        continue;
      }
      for (int k : o.ks) {
        if ((!curve || !o.methods[m].curves) && k != o.table_k) continue;
        j.k = k;
        jobs.push_back(j);
      }
    }
  }
  if (o.table_first)
    std::stable_partition(jobs.begin(), jobs.end(), [&](const Job& j) { return j.kind == Job::kLog || j.k == kAllAgents || j.k == o.table_k; });
  return jobs;
}

Status Preflight(const EvalOptions& o, const ScenarioProbe& probe) {
  RDAR_ASSIGN_OR_RETURN(auto eps, EvalEpisodes(o));
  if (eps.empty()) return Status::InvalidArgument("the plan has no evaluation episodes");
  if (probe) {
    std::set<std::string> seen;
    for (const auto& [scenario, seed] : eps) {
      if (!seen.insert(scenario).second) continue;
      Status s = probe(scenario);
      if (!s.ok()) return s.message().find(scenario) == std::string::npos ? s.WithContext(fmt::format("scenario '{}'", scenario)) : s;
    }
  }
  double flops = -1;
  auto policy = MakeDrivingPolicy(o.driving, o.sim.scene, &flops);
  if (!policy.ok()) return policy.status().WithContext("driving policy (key 'driving')");
  for (size_t i = 0; i < o.methods.size(); ++i) {
    auto s = MakeScorer(o.methods[i], o.sim.scene, policy.value(), flops);
    if (!s.ok()) return s.status().WithContext(fmt::format("methods[{}]", i));
  }
  return Status::Ok();
}

JobExecutor::JobExecutor(const EvalOptions& options, sim::Simulator* sim, std::shared_ptr<const driving::DrivingPolicy> policy,
                         double driving_flops_per_scene)
    : opt_(options), sim_(sim), policy_(std::move(policy)), flops_(driving_flops_per_scene) {}

Result<RelevanceScorer*> JobExecutor::Scorer(int method) {
  if (method < 0 || static_cast<size_t>(method) >= opt_.methods.size())
    return Status::OutOfRange(fmt::format("method index {} of {}", method, opt_.methods.size()));
  auto it = scorers_.find(method);
  if (it == scorers_.end()) {
    RDAR_ASSIGN_OR_RETURN(auto s, MakeScorer(opt_.methods[static_cast<size_t>(method)], sim_->spec(), policy_, flops_));
    it = scorers_.emplace(method, std::move(s)).first;
  }
  return it->second.get();
}

Result<EpisodeRecord> JobExecutor::Run(const Job& job) {
  sim::EpisodeRequest req;
  req.scenario = job.scenario;
  req.seed = job.seed;
  req.episode_steps = opt_.episode_steps;
  if (job.kind == Job::kLog) return RunLogEpisode(sim_, req);
  RDAR_ASSIGN_OR_RETURN(RelevanceScorer * s, Scorer(job.method));
  RunnerOptions ro;
  ro.k = job.k;
  ro.choice = opt_.action == "sample" ? driving::ActionChoice::kSample : driving::ActionChoice::kMode;
  RDAR_ASSIGN_OR_RETURN(EpisodeRecord r, RunEpisode(sim_, *policy_, s, req, ro));
  r.method = opt_.methods[static_cast<size_t>(job.method)].Label();
  return r;
}

Result<int> JobExecutor::RunPictures(const std::string& dir) {
  RDAR_ASSIGN_OR_RETURN(auto eps, EvalEpisodes(opt_));
  if (eps.empty()) return Status::InvalidArgument("pictures: no evaluation episodes");
  const auto& [scenario, seed] = eps[std::min(eps.size() - 1, static_cast<size_t>(opt_.pictures.episode))];
  int method = -1;
  for (size_t m = 0; m < opt_.methods.size(); ++m) {
    const std::string label = opt_.methods[m].Label();
    RDAR_ASSIGN_OR_RETURN(const MethodInfo* info, InfoOf(opt_.methods[m]));
    if (opt_.pictures.method.empty() ? info->sweeps_k : label == opt_.pictures.method) {
      method = static_cast<int>(m);
      break;
    }
  }
  if (method < 0) method = 0;
  RDAR_ASSIGN_OR_RETURN(RelevanceScorer * s, Scorer(method));
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return Status::IoError(fmt::format("{}: {}", dir, ec.message()));
  sim::EpisodeRequest req;
  req.scenario = scenario;
  req.seed = seed;
  req.episode_steps = opt_.episode_steps;
  RunnerOptions ro;
  ro.k = opt_.pictures.k;
  int frames = 0;
  Status draw_status;
  const std::string label = opt_.methods[static_cast<size_t>(method)].Label();
  auto observer = [&](const StepRecord& st) {
    if (!draw_status.ok() || frames >= opt_.pictures.frames || st.step % opt_.pictures.every != 0) return;
    PictureOptions po;
    po.title = fmt::format("{}, k = {}, seed {}, step {} (t = {:.1f} s)", label, s->shows_all() ? std::string("all") : std::to_string(ro.k),
                           seed, st.step, st.before ? st.before->sim_time : 0.0);
    draw_status = WriteScenePng(sim_->spec(), *st.scene, *st.scores, *st.visible, po, fmt::format("{}/frame_{:03d}.png", dir, frames));
    ++frames;
  };
  RDAR_ASSIGN_OR_RETURN(EpisodeRecord r, RunEpisode(sim_, *policy_, s, req, ro, observer));
  RDAR_RETURN_IF_ERROR(draw_status);
  (void)r;
  return frames;
}

Result<std::unique_ptr<sim::Simulator>> MakeEvalSimulator(const EvalOptions& o) {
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
  // No evaluated method drives by the expert's action: the episodes read only what they observe.
  s->SetExpert(false);
  return std::unique_ptr<sim::Simulator>(std::move(s));
}

std::vector<std::string> PairedReferences(const EvalOptions& o) {
  std::vector<std::pair<int, std::string>> refs;
  for (const MethodOptions& m : o.methods)
    if (const MethodInfo* info = FindMethod(m.kind); info && info->paired_reference > 0) refs.emplace_back(info->paired_reference, m.Label());
  std::stable_sort(refs.begin(), refs.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::string> out;
  for (const auto& r : refs) out.push_back(r.second);
  return out;
}

Status WriteReportFolder(const EvalOptions& o, const std::vector<EpisodeRecord>& records) {
  const std::string dir = o.out_dir + "/report";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return Status::IoError(fmt::format("{}: {}", dir, ec.message()));
  ReportInputs in;
  in.stats = Aggregate(records);
  in.table_k = o.table_k;
  for (const MethodOptions& m : o.methods) in.method_kinds[m.Label()] = m.kind;
  in.paired = PairedCollisions(records, o.table_k, PairedReferences(o));
  std::set<std::string> table_only;  // methods with curves: false have no curve against k
  for (const MethodOptions& m : o.methods)
    if (!m.curves) table_only.insert(m.Label());
  if (o.curve_episodes >= 0 || !table_only.empty()) {
    RDAR_ASSIGN_OR_RETURN(auto subset, CurveRecords(o, records));
    subset.erase(std::remove_if(subset.begin(), subset.end(), [&](const EpisodeRecord& r) { return table_only.count(r.method) > 0; }),
                 subset.end());
    in.curve_stats = Aggregate(subset);
  }
  if (!o.complexity_ns.empty()) {
    double flops = -1;
    RDAR_ASSIGN_OR_RETURN(auto policy, MakeDrivingPolicy(o.driving, o.sim.scene, &flops));
    std::vector<std::unique_ptr<RelevanceScorer>> owned;
    std::vector<TimedMethod> scorers;
    for (const MethodOptions& m : o.methods) {
      const MethodInfo* info = FindMethod(m.kind);
      if (!info || !info->sweeps_k) continue;  // shows every agent: nothing to time
      RDAR_ASSIGN_OR_RETURN(auto s, MakeScorer(m, o.sim.scene, policy, flops));
      scorers.push_back({m.Label(), m.kind, s.get()});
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
  RDAR_RETURN_IF_ERROR(WriteTable1ByScenario(records, o.table_k, dir + "/table1_by_scenario.md"));
  RDAR_RETURN_IF_ERROR(WritePairedCsv(in, dir + "/paired.csv"));
  RDAR_RETURN_IF_ERROR(WriteAllStatsCsv(in, dir + "/metrics_vs_k.csv"));
  Status fig = WriteMetricsVsK(in, dir + "/metrics_vs_k.png");
  if (!fig.ok()) log::Warn("metrics-vs-k figure not written: {}", fig.ToString());
  return Status::Ok();
}

}  // namespace rdar::eval
