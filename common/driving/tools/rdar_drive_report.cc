// rdar_drive_report: closed-loop quality report of π^D on the EVAL scenario seeds: every eval
// (scenario, seed) is run three times — the log (SUMO's driver), π^D with every agent visible, and
// π^D with a random k agents visible each step — and the paper's Table 1 metrics are reported with counts
// and 95 % intervals (all episodes and the dense subset), with acceptance checks of a
// usable π^D (collisions and violations within 2 points of the log, progress within 15 %, hiding
// agents at random costs collisions).
// Writes <out>/report.md, <out>/episodes.csv. Thin main over common/driving/rollout.h.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/log.h"
#include "common/driving/policy_file.h"
#include "common/driving/rollout.h"
#include "common/driving/tools/tool_util.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"

using namespace rdar;
using namespace rdar::driving;

namespace {
// Section 'report'.
struct ReportOptions {
  int max_episodes = 0;           // 0 = every eval (scenario, seed) pair; else the first n
  int visible_k = 10;             // agents visible in the masked condition
  double dense_agents = 40;       // an episode is "dense" when the log saw at least this many agents per step
  int episode_steps = -1;         // > 0 overrides sim.episode_steps
  std::string choice = "";        // "" = the model's configured choice; else mode | sample
  // Eval pairs whose LOG episode ends by collision/off-road within this many steps are excluded
  // (the ego was inserted in contact or off the lanes: a scenario artefact, not driving); counted.
  int invalid_start_steps = 2;
  Status LoadFrom(ConfigSection& s) {
    RDAR_RETURN_IF_ERROR(s.Read("invalid_start_steps", &invalid_start_steps));
    RDAR_RETURN_IF_ERROR(s.Read("max_episodes", &max_episodes));
    RDAR_RETURN_IF_ERROR(s.Read("visible_k", &visible_k));
    RDAR_RETURN_IF_ERROR(s.Read("dense_agents", &dense_agents));
    RDAR_RETURN_IF_ERROR(s.Read("episode_steps", &episode_steps));
    RDAR_RETURN_IF_ERROR(s.Read("choice", &choice));
    return Status::Ok();
  }
  Status Validate() const {
    RDAR_RETURN_IF_ERROR(CheckRange("report.max_episodes", max_episodes, 0, 1000000));
    RDAR_RETURN_IF_ERROR(CheckRange("report.visible_k", visible_k, 0, 4096));
    RDAR_RETURN_IF_ERROR(CheckRange("report.dense_agents", dense_agents, 0, 4096));
    RDAR_RETURN_IF_ERROR(CheckRange("report.episode_steps", episode_steps, -1, 100000));
    RDAR_RETURN_IF_ERROR(CheckRange("report.invalid_start_steps", invalid_start_steps, 0, 100000));
    if (!choice.empty() && choice != "mode" && choice != "sample")
      return Status::InvalidArgument(fmt::format("key 'report.choice' = '{}': expected mode | sample", choice));
    return Status::Ok();
  }
};

std::string Pct(const Rate& r) { return fmt::format("{:.1f} [{:.1f}, {:.1f}] ({}/{})", 100 * r.rate(), 100 * r.lo, 100 * r.hi, r.hits, r.n); }
std::string Mci(const MeanCi& m, int digits = 3) {
  return fmt::format("{:.{}f} [{:.{}f}, {:.{}f}] (n={})", m.mean, digits, m.lo, digits, m.hi, digits, m.n);
}

// Runs `run` (one eval pair, 3 episodes) in a forked child and returns its code (0 ok, 1 error, 2
// invalid start; 3 = the child died, e.g. a SUMO assertion) with the outcomes passed back over a
// pipe as text. The parent never starts SUMO.
template <typename F>
int RunPairIsolated(F&& run, EpisodeOutcome* oc, FILE* trace) {
  std::fflush(stdout);
  std::fflush(stderr);
  if (trace) std::fflush(trace);
  int fd[2];
  if (pipe(fd) != 0) return 3;
  const pid_t pid = fork();
  if (pid < 0) return 3;
  if (pid == 0) {
    close(fd[0]);
    const int code = run(oc);
    std::string out = fmt::format("{}\n", code);
    for (int c = 0; c < 3 && code == 0; ++c) {
      const auto& x = oc[c];
      std::string reason = x.summary.done_reason;
      std::replace(reason.begin(), reason.end(), '\n', ' ');
      out += fmt::format("{} {:.17g} {} {} {} {} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {} {:.17g} {}\n", x.steps, x.mean_agents,
                         int(x.summary.collision), int(x.summary.off_road), int(x.summary.red_light), int(x.summary.stop_line),
                         x.summary.comfort_mean, x.summary.progress_m, x.summary.total_reward, x.hit_x, x.hit_y, x.hit_type, x.hit_ego_speed,
                         reason.empty() ? "-" : reason);
    }
    if (trace) std::fflush(trace);
    for (size_t off = 0; off < out.size();) {
      const ssize_t w = write(fd[1], out.data() + off, out.size() - off);
      if (w <= 0) break;
      off += static_cast<size_t>(w);
    }
    close(fd[1]);
    std::fflush(stdout);
    std::fflush(stderr);
    _exit(0);
  }
  close(fd[1]);
  std::string in;
  char buf[4096];
  for (ssize_t n; (n = read(fd[0], buf, sizeof buf)) > 0;) in.append(buf, static_cast<size_t>(n));
  close(fd[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0 || in.empty()) return 3;
  std::istringstream is(in);
  int code = 3;
  is >> code;
  for (int c = 0; c < 3 && code == 0; ++c) {
    auto& x = oc[c];
    int col, off, red, stop;
    is >> x.steps >> x.mean_agents >> col >> off >> red >> stop >> x.summary.comfort_mean >> x.summary.progress_m >> x.summary.total_reward >>
        x.hit_x >> x.hit_y >> x.hit_type >> x.hit_ego_speed;
    std::getline(is >> std::ws, x.summary.done_reason);
    if (!is) return 3;
    x.summary.steps = x.steps;
    x.summary.collision = col, x.summary.off_road = off, x.summary.red_light = red, x.summary.stop_line = stop;
  }
  return code;
}
}  // namespace

int main(int argc, char** argv) {
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  CLI::App app{"Closed-loop quality report of pi^D vs the log on the eval scenario seeds (SUMO)"};
  std::string config, sets_path, model_path, out = "driving_report";
  int max_episodes = -1;
  std::vector<int> skip_evals, only_evals;
  std::string trace_path;
  bool expert_drives = false;
  std::string decode;
  app.add_option("--config", config, "YAML config (sections sim, sumo, report; others allowed)");
  app.add_option("--sets", sets_path, "scenario-set file (sets.yaml)")->required();
  app.add_option("--model", model_path, "pi^D model file (required unless --expert)");
  app.add_option("--out", out, "output directory (report.md, episodes.csv)");
  app.add_option("--max-episodes", max_episodes, "overrides report.max_episodes");
  app.add_option("--skip-evals", skip_evals,
                 "indices (0-based, in sets.yaml order) of eval pairs not run, e.g. one that aborts SUMO (sumo.md); counted as simulator errors");
  app.add_option("--only-evals", only_evals, "indices (0-based) of the only eval pairs run (diagnosis)");
  app.add_option("--trace", trace_path,
                 "per-step CSV of every episode (ego speed, action, stop line, leader/crossing features, nearest agent) for diagnosis");
  app.add_flag("--expert", expert_drives,
               "diagnosis: the 'all visible' and 'random k' conditions are driven by the expert controller (pi^D's teacher, "
               "noise-free) instead of pi^D, which shows what the clone could reach at best");
  app.add_option("--decode", decode, "overrides the model's action decoding (bin | local_mean), e.g. to compare them")
      ->check(CLI::IsMember({"bin", "local_mean"}));
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rdar_drive_report");
  sim::SimOptions so;
  sim::SumoOptions sumo;
  ReportOptions ro;
  tools::DieIf(tools::LoadToolConfig(config, {"sim", "sumo", "report"},
                                     [&](const std::string& n, ConfigSection& s) -> Status {
                                       if (n == "sim") return LoadAndValidate(s, &so);
                                       if (n == "sumo") return LoadAndValidate(s, &sumo);
                                       return LoadAndValidate(s, &ro);
                                     }),
               "config");
  if (max_episodes >= 0) ro.max_episodes = max_episodes;
  tools::DieIf(ro.Validate(), "options");
  auto sets = sim::ReadScenarioSets(sets_path);
  tools::DieIf(sets.status(), "scenario sets");
  if (model_path.empty() && !expert_drives)
    tools::DieIf(Status::InvalidArgument("--model is required (or --expert to evaluate the expert controller)"), "options");
  std::shared_ptr<const NeuralDrivingPolicy> policy;
  if (!model_path.empty()) {
    auto pol = LoadNeuralDrivingPolicy(model_path, so.scene);
    tools::DieIf(pol.status(), "model");
    policy = *pol;
    if (!decode.empty() && decode != policy->model().options().decode) {
      DrivingModelOptions mo = policy->model().options();
      mo.decode = decode;
      auto m = DrivingModel::Create(mo, so.scene);
      tools::DieIf(m.status(), "model");
      auto p = NeuralDrivingPolicy::Create(*m, policy->params());
      tools::DieIf(p.status(), "model");
      policy = *p;
    }
  }
  tools::DieIf(sim::SumoSimulator::Create(so, sumo).status(), "simulator");  // options check; each eval pair runs its own
  std::filesystem::create_directories(out);
  const ActionChoice choice = ro.choice.empty() ? (policy ? policy->choice() : ActionChoice::kMode) : ro.choice == "sample" ? ActionChoice::kSample : ActionChoice::kMode;

  std::vector<std::pair<std::string, uint64_t>> evals = sets->eval;
  if (ro.max_episodes > 0 && static_cast<int>(evals.size()) > ro.max_episodes) evals.resize(ro.max_episodes);
  if (evals.empty()) tools::DieIf(Status::InvalidArgument(fmt::format("'{}' has no eval scenarios", sets_path)), "scenario sets");
  const char* names[3] = {"log", "all visible", "random k visible"};
  std::vector<EvalEpisode> all[3], dense[3];
  int stationary_hits[3] = {0, 0, 0}, hits[3] = {0, 0, 0};  // collisions / those with the ego (nearly) stopped
  FILE* csv = std::fopen((out + "/episodes.csv").c_str(), "w");
  if (!csv) tools::DieIf(Status::IoError("cannot write " + out + "/episodes.csv"), "output");
  std::fprintf(csv, "scenario,seed,condition,steps,mean_agents,collision,off_road,red_light,stop_line,comfort,progress_m,log_progress_m,done_reason,hit_x,hit_y,hit_type,hit_ego_speed\n");
  FILE* trace = nullptr;
  if (!trace_path.empty()) {
    trace = std::fopen(trace_path.c_str(), "w");
    if (!trace) tools::DieIf(Status::IoError("cannot write " + trace_path), "output");
    std::fprintf(trace, "eval,condition,step,route_s,lat,speed,accel,curvature,expert_accel,expert_curvature,ref_curvature,stop_dist,control,has_stopped,lead,lead_gap_m,lead_v,idm,cross,cross_s_m,"
                        "lead_lat,lead_x,lead_y,lead_type,near_x,near_y,near_type,near_vx,near_vy,visible,event\n");
  }
  const auto t0 = std::chrono::steady_clock::now();
  int skipped = 0, invalid = 0;
  auto selected = [&](size_t i) {  // by --only-evals (all by default)
    return only_evals.empty() || std::find(only_evals.begin(), only_evals.end(), static_cast<int>(i)) != only_evals.end();
  };
  size_t todo = 0, done = 0;  // selected pairs / finished
  for (size_t i = 0; i < evals.size(); ++i) todo += selected(i);
  for (size_t i = 0; i < evals.size(); ++i) {
    if (!selected(i)) continue;
    ++done;  // skipped and failed pairs count too (progress and ETA over the selected pairs)
    if (std::find(skip_evals.begin(), skip_evals.end(), static_cast<int>(i)) != skip_evals.end()) {
      log::Warn("eval {} ({}, seed {}) skipped: --skip-evals", i, evals[i].first, evals[i].second);
      skipped += 1;
      continue;
    }
    sim::EpisodeRequest req;
    req.scenario = evals[i].first;
    req.seed = evals[i].second;
    req.episode_steps = ro.episode_steps;
    // One eval pair (log, all visible, random k) in a child process: a SUMO assertion (sumo.md,
    // e.g. MSVehicle::getBackPositionOnLane) then costs that pair, never the report.
    auto run_pair = [&](EpisodeOutcome* oc) -> int {  // 0 ok, 1 error, 2 invalid start
      auto simr = sim::SumoSimulator::Create(so, sumo);
      if (!simr.ok()) {
        log::Warn("eval {}: {}", i, simr.status().ToString());
        return 1;
      }
      for (int c = 0; c < 3; ++c) {
        if (c == 2 && expert_drives) {  // the expert sees the world, not the visible agents: same episode
          oc[2] = oc[1];
          break;
        }
        RolloutOptions opt;
        opt.driver = c == 0 ? Driver::kLog : expert_drives ? Driver::kExpert : Driver::kPolicy;
        if (expert_drives) opt.noise_prob = 0.0;
        opt.choice = choice;
        opt.visible_k = c == 2 ? ro.visible_k : -1;
        opt.seed = req.seed;
        opt.clip_accel_min = so.ego.accel_min_mps2;
        opt.clip_accel_max = so.ego.accel_max_mps2;
        opt.clip_curvature = so.ego.max_abs_curvature * 0.98;
        StepCallback cb;
        if (trace) {
          cb = [&, i, c](const sim::StepResult& b, const sim::Action& a, const sim::StepResult& after) -> Status {
            const auto& sc = b.scene;
            const InteractionFeatures in = ComputeInteractionFeatures(sc);
            int ctrl = 0;
            for (int k = 0; k < scene::kNumControls; ++k)
              if (sc.ego[scene::kEgoControl0 + k] > 0.5f) ctrl = k;
            int near = -1;
            double best = 1e9;
            int visible = 0;
            for (size_t j = 0; j < sc.agent_mask.size(); ++j) {
              if (!sc.agent_mask[j]) continue;
              ++visible;
              const float* f = sc.agent(static_cast<int>(j), scene::kAgentDim);
              const double d = std::hypot(f[scene::kAgX], f[scene::kAgY]);
              if (d < best) best = d, near = static_cast<int>(j);
            }
            const float* nf = near >= 0 ? sc.agent(near, scene::kAgentDim) : nullptr;
            const int nt = nf ? scene::AgentTypeOf(nf) : -1;
            const float* lf = in.leader_slot >= 0 ? sc.agent(in.leader_slot, scene::kAgentDim) : nullptr;
            const int lt = lf ? scene::AgentTypeOf(lf) : -1;
            const auto& e = after.events;
            std::string ev = e.collision ? "collision:" + e.collided_with : e.red_light ? "red_light" : e.stop_line ? "stop_line" : e.off_road ? "off_road" : "";
            fmt::print(trace, "{},{},{},{:.2f},{:.2f},{:.2f},{:.2f},{:.3f},{:.2f},{:.3f},{:.3f},{:.1f},{},{:.0f},{:.0f},{:.1f},{:.1f},{:.2f},{:.0f},{:.1f},{:.2f},{:.1f},{:.1f},{},{:.1f},{:.1f},{},{:.1f},{:.1f},{},{}\n",
                       i, c == 0 ? "log" : c == 1 ? "all" : "random_k", b.step, b.ego.route_s, b.ego.route_lat, b.ego.kin.speed, a.accel, a.curvature,
                       b.expert_action.accel, b.expert_action.curvature, ReferenceCurvature(sc, policy ? policy->model().options().actions : ActionSpaceOptions{}), sc.ego[scene::kEgoStopLineDist], ctrl, sc.ego[scene::kEgoHasStopped], in.v[0], in.v[1] * 20.0,
                       in.v[2] * 10.0, in.v[5] * 3.0, in.v[7], in.v[8] * 20.0, in.leader_lat, lf ? lf[scene::kAgX] : 0.f, lf ? lf[scene::kAgY] : 0.f,
                       lt, nf ? nf[scene::kAgX] : 0.f, nf ? nf[scene::kAgY] : 0.f, nt, nf ? nf[scene::kAgVx] : 0.f, nf ? nf[scene::kAgVy] : 0.f, visible, ev);
            return Status::Ok();
          };
        }
        auto r = RunEpisode(simr->get(), req, policy.get(), opt, cb);
        if (!r.ok()) {
          log::Warn("eval {} ({}, seed {}) {} skipped: {}", i, req.scenario, req.seed, names[c], r.status().ToString());
          return 1;
        }
        oc[c] = *r;
        if (c == 0 && oc[0].steps <= ro.invalid_start_steps && (oc[0].summary.collision || oc[0].summary.off_road)) {
          log::Info("eval {} ({}, seed {}): log ended at step {} by {}: invalid start, excluded", i, req.scenario, req.seed, oc[0].steps,
                    oc[0].summary.done_reason);
          return 2;
        }
      }
      return 0;
    };
    EpisodeOutcome oc[3];
    const int code = RunPairIsolated(run_pair, oc, trace);
    if (code == 3) log::Warn("eval {} ({}, seed {}): the simulator process died (SUMO abort): counted as a simulator error", i, req.scenario, req.seed);
    if (code != 0) {
      skipped += 1;
      invalid += code == 2;
      continue;
    }
    const bool is_dense = oc[0].mean_agents >= ro.dense_agents;
    for (int c = 0; c < 3; ++c) {
      EvalEpisode e{oc[c].summary, oc[0].summary.progress_m, oc[c].mean_agents, sim::RanItsCourse(oc[0].summary.done_reason)};
      if (oc[c].summary.collision) {
        ++hits[c];
        stationary_hits[c] += oc[c].hit_ego_speed < 0.5;
      }
      all[c].push_back(e);
      if (is_dense) dense[c].push_back(e);
      const auto& s = oc[c].summary;
      std::fprintf(csv, "%s,%llu,%s,%d,%.1f,%d,%d,%d,%d,%.4f,%.2f,%.2f,%s,%.1f,%.1f,%d,%.1f\n", req.scenario.c_str(), static_cast<unsigned long long>(req.seed),
                   c == 0 ? "log" : c == 1 ? "all" : "random_k", oc[c].steps, oc[c].mean_agents, s.collision, s.off_road, s.red_light,
                   s.stop_line, s.comfort_mean, s.progress_m, oc[0].summary.progress_m, s.done_reason.c_str(), oc[c].hit_x, oc[c].hit_y, oc[c].hit_type, oc[c].hit_ego_speed);
    }
    std::fflush(csv);
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "[report] pair %zu: %zu/%zu  agents %.0f  log %s %.0fm | all %s %.0fm | random-%d %s %.0fm   %.0fs, ETA %.0fs\n", i, done,
                 todo, oc[0].mean_agents, oc[0].summary.done_reason.c_str(), oc[0].summary.progress_m, oc[1].summary.done_reason.c_str(),
                 oc[1].summary.progress_m, ro.visible_k, oc[2].summary.done_reason.c_str(), oc[2].summary.progress_m, el,
                 el / done * (todo - done));
  }
  std::fclose(csv);
  if (trace) std::fclose(trace);

  std::string md = fmt::format("# pi^D closed-loop quality report\n\nmodel `{}`, sets `{}`, {} eval episodes ({} excluded: {} invalid starts where the log collided/left the road within {} steps, {} simulator errors), "
                               "episode {} steps × {} s, choice {}, masked condition: random {} agents visible per step; "
                               "dense = log saw ≥ {} agents per step. Rates in % with Wilson 95 % CI and counts; means with normal 95 % CI.\n",
                               expert_drives ? "expert controller (--expert)" : model_path + (decode.empty() ? "" : " (decode " + decode + ")"), sets_path, all[0].size(), skipped, invalid, ro.invalid_start_steps, skipped - invalid, ro.episode_steps > 0 ? ro.episode_steps : so.episode_steps,
                               so.step_s, choice == ActionChoice::kMode ? "mode" : "sample", ro.visible_k, ro.dense_agents);
  ConditionMetrics m[2][3];
  for (int subset = 0; subset < 2; ++subset) {
    md += fmt::format("\n## {} episodes ({})\n\n| condition | collision % | off-road % | red light % | stop line % | comfort | progress ratio | progress m |\n|---|---|---|---|---|---|---|---|\n",
                      subset == 0 ? "All" : "Dense", (subset == 0 ? all : dense)[0].size());
    for (int c = 0; c < 3; ++c) {
      m[subset][c] = Summarize((subset == 0 ? all : dense)[c]);
      const auto& x = m[subset][c];
      md += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} |\n", c == 2 ? fmt::format("random {} visible", ro.visible_k) : names[c],
                        Pct(x.collision), Pct(x.off_road), Pct(x.red_light), Pct(x.stop_line), Mci(x.comfort), Mci(x.progress_ratio),
                        Mci(x.progress_m, 1));
    }
  }
  auto pts = [](const Rate& r) { return 100 * r.rate(); };
  const auto &L = m[0][0], &A = m[0][1], &K = m[1][2], &AD = m[1][1];
  struct Check {
    std::string what;
    bool pass;
  };
  std::vector<Check> checks = {
      {fmt::format("unmasked collision {:.1f}% ≤ log {:.1f}% + 2", pts(A.collision), pts(L.collision)), pts(A.collision) <= pts(L.collision) + 2},
      {fmt::format("progress ratio {:.3f} in [0.85, 1.15]", A.progress_ratio.mean), A.progress_ratio.mean >= 0.85 && A.progress_ratio.mean <= 1.15},
      // Violations are one-sided like collisions: π^D may break fewer rules than the log. SUMO's
      // own driver rolls through a share of priority_stop signs (sumo.md); a π^D that stops
      // there is not a worse driver for measuring relevance. The two-sided gap is printed too.
      {fmt::format("red light {:.1f}% ≤ log {:.1f}% + 2 (difference {:+.1f} points)", pts(A.red_light), pts(L.red_light), pts(A.red_light) - pts(L.red_light)),
       pts(A.red_light) <= pts(L.red_light) + 2},
      {fmt::format("stop line {:.1f}% ≤ log {:.1f}% + 2 (difference {:+.1f} points)", pts(A.stop_line), pts(L.stop_line), pts(A.stop_line) - pts(L.stop_line)),
       pts(A.stop_line) <= pts(L.stop_line) + 2},
      {fmt::format("dense: random-{} collision {:.1f}% ≥ 3 × unmasked {:.1f}% (and > 0)", ro.visible_k, pts(K.collision), pts(AD.collision)),
       K.collision.hits > 0 && pts(K.collision) >= 3 * pts(AD.collision)},
  };
  md += fmt::format("\nCollisions with the ego (nearly) stopped (< 0.5 m/s when hit: the other agent ran into it — nuPlan counts these as not at "
                    "fault): log {} of {}, all visible {} of {}, random {} {} of {}. "
                    "The checks below count every collision.\n",
                    stationary_hits[0], hits[0], stationary_hits[1], hits[1], ro.visible_k, stationary_hits[2], hits[2]);
  md += "\n## Acceptance checks\n\n";
  for (const auto& c : checks) md += fmt::format("- [{}] {}\n", c.pass ? "x" : " ", c.what);
  FILE* f = std::fopen((out + "/report.md").c_str(), "w");
  if (!f) tools::DieIf(Status::IoError("cannot write " + out + "/report.md"), "output");
  std::fputs(md.c_str(), f);
  std::fclose(f);
  std::fputs(md.c_str(), stdout);
  return 0;
}
