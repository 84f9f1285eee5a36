// Simulator benchmark, ratios in one run. Default: on grid towns of three demand
// levels (~50, ~120, ~190 agents within 60 m), steps/s of bare SUMO stepping (libsumo), our
// SumoSimulator step in process (ego push, agents, observation, events, reward), a sim_worker
// process stepped through DDS from this process, and the TraCI peer (a `sumo` server driven by
// libtracicpp reading the same observation inputs, with plain getters and with a context
// subscription); each also as a ratio to bare SUMO. `--density`: agents within 60 m of the ego per
// town shape with the default demand (the ego follows its route with a pure-pursuit controller).
// `--placement`: where the simulators and their clients run (free: the kernel decides, the DDS
// worker alone pinned as deploy pins it; split: simulators on one CPU, clients on another; shared:
// all on one CPU), the same for every column. `--interleave B`: the columns stepped in turn, B steps
// each, so that a shared host's changing speed weighs on all of them alike.
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <optional>
#include <regex>
#include <thread>

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <libsumo/libsumo.h>

#include "common/core/affinity.h"
#include "common/core/malloc_info.h"
#include "common/sim/scenario_gen.h"
#include "common/sim/sumo_simulator.h"
#include "common/sim/warm_start.h"
#include "common/testing/testing.h"
#include "common/testing/worker_call.h"
#include "common/transport/dds.h"
#include "idl/rdarPubSubTypes.h"

using namespace rdar;
using namespace rdar::sim;
using Clock = std::chrono::steady_clock;

namespace {

// Pure pursuit on the observed route (ego frame) towards 8 m/s: the same actions whether the
// scene came from the simulator in process or over DDS, so both runs drive identically.
Action Follow(const std::vector<float>& ego, const std::vector<float>& route, const std::vector<uint8_t>& mask) {
  Action a{0, 0};
  const double v = ego[scene::kEgoSpeed];
  a.accel = std::clamp(0.8 * (8.0 - v), -3.0, 1.5);
  for (size_t i = 0; i < mask.size(); ++i) {
    if (!mask[i]) continue;
    const double x = route[2 * i], y = route[2 * i + 1];
    if (x * x + y * y < 64) continue;
    a.curvature = std::clamp(2 * y / (x * x + y * y), -0.45, 0.45);
    break;
  }
  return a;
}

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string Town(const std::string& shape, double density, uint64_t seed) {
  TownOptions t;
  t.shapes = {shape};
  t.density = density;
  const std::string dir = fmt::format("{}/bench_scenarios/{}_d{:.0f}_s{}", RDAR_BINARY_DIR, shape, density * 100, seed);
  if (!std::filesystem::exists(dir + "/scenario.sumocfg")) {
    auto g = GenerateTown(t, seed, dir);
    if (!g.ok()) {
      std::fprintf(stderr, "%s\n", g.status().ToString().c_str());
      std::exit(1);
    }
  }
  return dir;
}

int DensityTable(SumoSimulator& sim, int steps, const std::vector<std::string>& shapes) {
  std::printf("| town | episodes (3 towns × 3 seeds) | agents in sim | agents ≤60 m mean | p10 | p90 | steps in 30–120 | SUMO step ms |\n"
              "|---|---|---|---|---|---|---|---|\n");
  for (const std::string& shape : shapes) {
    std::vector<int> counts;
    double in_sim = 0, step_s = 0;
    int episodes = 0;
    for (uint64_t town_seed : {101, 202, 303}) {
      const std::string dir = Town(shape, 1.0, town_seed);
      for (uint64_t ep : {1, 2, 3}) {
        EpisodeRequest req{dir, ep};
        req.episode_steps = steps;
        auto r = sim.Reset(req);
        if (!r.ok()) {
          std::fprintf(stderr, "%s: %s\n", dir.c_str(), r.status().ToString().c_str());
          continue;
        }
        ++episodes;
        in_sim += libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount();
        scene::Scene s = r->scene;
        for (int i = 0; i < steps; ++i) {
          auto st = sim.Step(Follow(s.ego, s.route, s.route_mask));
          if (!st.ok() || (st->done && st->step < 1)) break;
          s = st->scene;
          counts.push_back(s.num_agents());
          step_s += sim.last_sumo_step_s();
          if (st->done) break;
        }
      }
    }
    if (counts.empty()) continue;
    std::vector<int> sorted = counts;
    std::sort(sorted.begin(), sorted.end());
    double mean = 0;
    int in_band = 0;
    for (int c : counts) {
      mean += c;
      in_band += c >= 30 && c <= 120;
    }
    std::printf("| %s | %d | %.0f | %.1f | %d | %d | %.0f %% | %.2f |\n", shape.c_str(), episodes, in_sim / episodes,
                mean / counts.size(), sorted[sorted.size() / 10], sorted[sorted.size() * 9 / 10], 100.0 * in_band / counts.size(),
                1e3 * step_s / counts.size());
    std::fflush(stdout);
  }
  return 0;
}

// A sim_worker process stepped over DDS: steps/s of request → answer round trips.
struct DdsResult {
  double steps_per_s = 0, agents = 0;
  int steps = 0;
  std::string worker_budget;  // the sim_worker's own time budget line (ms per env step), from its log
  std::string worker_malloc;  // the malloc the sim_worker ran on, from its log
  // This process's side of a step, ms per step: writing the request, and from its write until the
  // answer is taken (the worker's phases plus both transfers and the wake-ups).
  double request_write_ms = 0, request_to_answer_ms = 0;
};
// A sim_worker process stepped over DDS from this process, in as many blocks of steps as asked
// (Steps), its episode going on from one block to the next. `client_cpu` ≥ 0: this process's side
// (its thread and the DDS threads it starts) runs on that CPU.
class DdsStepper {
 public:
  DdsStepper(const std::string& scenario, const std::string& tmp, int worker_cpu, int client_cpu) {
    ex_ = testing::LoopbackExperiment("simbench");
    const std::string config = ex_.run_dir + "/exp.yaml";
    testing::WriteFile(config, fmt::format("experiment:\n  domain_id: {}\n  topic_prefix: {}\n  run_dir: {}\nsim_worker:\n  backend: sumo\n"
                                           "  scenarios: {}/sets.yaml\nsim:\n  start_jitter_s: 0\n  episode_steps: 100000\n"
                                           "  events: {{terminate_on_collision: false, terminate_on_offroad: false}}\n",
                                           ex_.domain_id, ex_.topic_prefix, ex_.run_dir, tmp));
    worker_ = testing::ChildProcess({testing::BinaryPath("sim_worker"), "--config=" + config, "--id=b", "--cpu=" + std::to_string(worker_cpu)},
                                    ex_.run_dir + "/worker.log");
    if (client_cpu >= 0)
      if (Status st = PinThisThreadTo(client_cpu); !st.ok()) {
        std::fprintf(stderr, "%s\n", st.ToString().c_str());
        return;
      }
    p_ = std::move(transport::Participant::Create(ex_, "bench").value());
    cmd_ = std::move(p_->MakeWriter<msg::DriveCommandPubSubType>(transport::topics::SimCommand("b"), transport::profiles::kCommandWriter).value());
    obs_ = std::move(p_->MakeReader<msg::ObservationPubSubType>(transport::topics::SimObservation("b"), transport::profiles::kCommandReader).value());
    if (!cmd_->WaitForMatched(1, 60) || !obs_->WaitForMatched(1, 60)) {
      std::fprintf(stderr, "sim_worker did not match: %s\n", worker_.ReadLog().c_str());
      return;
    }
    c_.worker_id("b");
    c_.actor_id("bench");
    c_.episode_id(1);
    c_.kind(msg::CMD_RESET);
    c_.scenario_set(scenario);
    c_.scenario_seed(1);
    // Twice: the first warms up from scratch and caches the state, the second starts from it, as
    // every later episode of a deployed worker does (with --state-cache so do this process's bare
    // and in-process runs; without it they warm up themselves).
    for (unsigned long long seq : {1ull, 2ull}) {
      c_.request_seq(seq);
      if (!Call(120)) {
        std::fprintf(stderr, "reset over DDS failed: %s %s\n", o_.error().c_str(), worker_.ReadLog().c_str());
        return;
      }
    }
    c_.kind(msg::CMD_STEP);
    write_s_ = answer_s_ = 0;
    ready_ = true;
  }
  bool ready() const { return ready_ && !done_; }
  // Up to `n` more steps (fewer when the episode ends): their wall time in seconds.
  double Steps(int n, int* stepped) {
    *stepped = 0;
    const auto t0 = Clock::now();
    for (int i = 0; i < n && ready(); ++i) {
      route_mask_.assign(o_.scene().route_mask().begin(), o_.scene().route_mask().end());
      const Action a = Follow(o_.scene().ego(), o_.scene().route(), route_mask_);
      c_.request_seq(3 + steps_);
      c_.accel(static_cast<float>(a.accel));
      c_.curvature(static_cast<float>(a.curvature));
      if (!Call(30)) {
        ready_ = false;
        break;
      }
      ++steps_;
      ++*stepped;
      for (auto m : o_.scene().agent_mask()) agents_ += m != 0;
      done_ = o_.done();
    }
    return Since(t0);
  }
  // Stops the worker; its time budget and this side's figures per step.
  DdsResult Finish(double seconds) {
    DdsResult res;
    res.steps = steps_;
    res.steps_per_s = seconds > 0 ? steps_ / seconds : 0;
    res.agents = steps_ ? double(agents_) / steps_ : 0;
    res.request_write_ms = 1e3 * write_s_ / std::max(1, steps_);
    res.request_to_answer_ms = 1e3 * answer_s_ / std::max(1, steps_);
    worker_.Stop(SIGTERM, 20);
    std::smatch m;
    const std::string log = worker_.ReadLog();
    if (std::regex_search(log, m, std::regex("time budget, ms per env step over \\d+ env steps:([^\\n]*)"))) res.worker_budget = m[1];
    if (std::regex_search(log, m, std::regex("malloc: ([^\\n]*)"))) res.worker_malloc = m[1];
    return res;
  }

 private:
  // One request → answer; written again after each 0.5 s without its answer (best-effort topics,
  // as the actor's endpoint does; the worker answers a repeat from its last answer).
  bool Call(double timeout_s) {
    const auto sent = Clock::now();
    if (!testing::CallWorker(*cmd_, *obs_, c_, &o_, timeout_s, 0.5, &write_s_)) return false;
    answer_s_ += Since(sent);
    return o_.error().empty();
  }
  transport::ExperimentOptions ex_;
  testing::ChildProcess worker_;
  std::unique_ptr<transport::Participant> p_;
  std::unique_ptr<transport::Writer<msg::DriveCommandPubSubType>> cmd_;
  std::unique_ptr<transport::Reader<msg::ObservationPubSubType>> obs_;
  msg::DriveCommand c_;
  msg::Observation o_;
  std::vector<uint8_t> route_mask_;
  double write_s_ = 0, answer_s_ = 0;  // (the steps' only: reset before them)
  long agents_ = 0;
  int steps_ = 0;
  bool ready_ = false, done_ = false;
};

DdsResult StepThroughDds(const std::string& scenario, int steps, const std::string& tmp, int worker_cpu, int client_cpu) {
  DdsStepper w(scenario, tmp, worker_cpu, client_cpu);
  if (!w.ready()) return w.Finish(0);
  int n = 0;
  const double s = w.Steps(steps, &n);
  return w.Finish(s);
}

// The TraCI peer's command line, with everything but how it is driven (--steps or --serve-*).
// `state`: the peer's sumo starts from this state file (the one this process's episode loaded)
// instead of warming up itself. `server_cpu`, `client_cpu` ≥ 0: the sumo server and the client
// pinned to them.
std::vector<std::string> TraciArgs(const std::string& cfg, const std::vector<std::string>& route, int warm, const std::string& mode,
                                   const std::string& state, int server_cpu, int client_cpu) {
  std::string edges;
  for (const auto& e : route) edges += (edges.empty() ? "" : ",") + e;
  std::vector<std::string> argv = {std::string(RDAR_BINARY_DIR) + "/bench/sim_bench_traci", "--cfg=" + cfg, "--route=" + edges, "--seed=1",
                                   fmt::format("--warm-steps={}", warm), "--mode=" + mode,
                                   fmt::format("--server-cpu={}", server_cpu), fmt::format("--client-cpu={}", client_cpu)};
  if (!state.empty()) {
    argv.push_back("--load-state=" + state);
    // As our starts from it (WarmupEngine::Start): at the state's time.
    if (auto t = StateFileTime(state); t.ok()) argv.push_back("--begin=" + *t);
  }
  return argv;
}

// The TraCI peer binary run for `steps`; returns steps/s and agents within the radius (uncapped).
std::pair<double, double> TraciPeer(const std::string& cfg, const std::vector<std::string>& route, int warm, int steps,
                                    const std::string& mode, const std::string& state, int server_cpu, int client_cpu) {
  const std::string log = fmt::format("{}/bench_scenarios/traci_{}.log", RDAR_BINARY_DIR, mode);
  std::filesystem::remove(log);
  std::vector<std::string> argv = TraciArgs(cfg, route, warm, mode, state, server_cpu, client_cpu);
  argv.push_back(fmt::format("--steps={}", steps));
  testing::ChildProcess t(argv, log);
  t.Wait(600);
  std::smatch m;
  const std::string out = t.ReadLog();
  if (!std::regex_search(out, m, std::regex("steps_per_s ([0-9.]+) agents_in_view ([0-9.]+)"))) {
    std::fprintf(stderr, "traci peer failed: %s\n", out.c_str());
    return {0, 0};
  }
  return {std::stod(m[1].str()), std::stod(m[2].str())};
}

// The TraCI peer served in blocks (sim_bench_traci --serve-in/--serve-out, over two FIFOs): it
// warms up and inserts its ego once, then steps as many steps as each Block asks, timing them
// itself. Not thread-safe.
class TraciServe {
 public:
  TraciServe(const std::string& cfg, const std::vector<std::string>& route, int warm, const std::string& mode, const std::string& state,
             int server_cpu, int client_cpu) {
    dir_ = testing::MakeTempDir("simbench_traci_" + mode);
    const std::string in = dir_ + "/in", out = dir_ + "/out";
    if (mkfifo(in.c_str(), 0600) != 0 || mkfifo(out.c_str(), 0600) != 0) {
      std::fprintf(stderr, "mkfifo in %s: %s\n", dir_.c_str(), std::strerror(errno));
      return;
    }
    std::vector<std::string> argv = TraciArgs(cfg, route, warm, mode, state, server_cpu, client_cpu);
    argv.insert(argv.end(), {"--serve-in=" + in, "--serve-out=" + out});
    peer_ = testing::ChildProcess(argv, dir_ + "/peer.log");
    // The peer opens `in` for reading once it is ready (warmed up, ego inserted), then `out`.
    const auto deadline = Clock::now() + std::chrono::seconds(600);
    while ((in_ = open(in.c_str(), O_WRONLY | O_NONBLOCK)) < 0) {
      if (errno != ENXIO || !peer_.Running() || Clock::now() > deadline) {
        std::fprintf(stderr, "traci peer (%s) not ready: %s\n", mode.c_str(), peer_.ReadLog().c_str());
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    out_ = open(out.c_str(), O_RDONLY | O_NONBLOCK);
    ok_ = out_ >= 0;
  }
  ~TraciServe() {
    if (in_ >= 0) {
      (void)!write(in_, "0\n", 2);
      close(in_);
    }
    if (out_ >= 0) close(out_);
    if (peer_.started() && peer_.Wait(30) < 0) peer_.Stop(SIGKILL, 5);
    std::filesystem::remove_all(dir_);
  }
  bool ok() const { return ok_; }
  // `n` more steps: false if the peer failed; *seconds is its own time for them, *stepped fewer than
  // n when the ego's route ended.
  bool Block(int n, double* seconds, int* stepped, long* in_view) {
    if (!ok_) return false;
    const std::string req = std::to_string(n) + "\n";
    if (write(in_, req.data(), req.size()) != static_cast<ssize_t>(req.size())) return ok_ = false;
    std::string line;
    const auto deadline = Clock::now() + std::chrono::seconds(120);
    while (line.empty() || line.back() != '\n') {
      pollfd pf{out_, POLLIN, 0};
      if (poll(&pf, 1, 100) > 0) {
        char buf[256];
        const ssize_t k = read(out_, buf, sizeof(buf));
        if (k > 0) line.append(buf, static_cast<size_t>(k));
        if (k == 0 && !peer_.Running()) return ok_ = false;
      } else if (!peer_.Running() || Clock::now() > deadline) {
        return ok_ = false;
      }
    }
    return ok_ = std::sscanf(line.c_str(), "%lf %d %ld", seconds, stepped, in_view) == 3;
  }

 private:
  std::string dir_;
  testing::ChildProcess peer_;
  int in_ = -1, out_ = -1;
  bool ok_ = false;
};

// Bare SUMO, ours via DDS, the two TraCI context clients and the sumo server stepping alone (one
// TraCI call per block) in turn, `block` steps each, `rounds` times (the order rotating), so that a
// slow change of the machine's speed (a shared host) weighs on every column alike. Prints one table
// row: steps/s of each over the same rounds, ours against each TraCI client, and the median over
// rounds of ours / TraCI (each round's ratio).
int InterleavedRow(SumoSimulator& sim, const EpisodeRequest& req, double d, const std::string& sets_dir, int warm, int block, int rounds,
                   int worker_cpu, int server_cpu, int client_cpu, const std::optional<std::vector<int>>& restore,
                   std::string* worker_malloc) {
  if (!sim.Reset(req).ok()) return 1;
  const std::vector<std::string> route = sim.route().edges;
  const std::string state = sim.last_reset_state_file();
  const std::string cfg = req.scenario + "/scenario.sumocfg";
  TraciServe tc(cfg, route, warm, "context", state, server_cpu, client_cpu);
  TraciServe tl(cfg, route, warm, "context-lanes", state, server_cpu, client_cpu);
  TraciServe tr(cfg, route, warm, "run", state, server_cpu, client_cpu);
  if (!tc.ok() || !tl.ok() || !tr.ok()) return 1;
  if (restore && !UnpinThisThread(*restore).ok()) return 1;  // the worker starts unpinned: its --cpu counts all CPUs
  DdsStepper dds(req.scenario, sets_dir, worker_cpu, client_cpu);
  if (!dds.ready()) return 1;
  if (restore && !PinThisThreadTo(server_cpu).ok()) return 1;
  // Columns: bare libsumo, ours via DDS, TraCI context, TraCI context + lanes, the sumo server alone.
  constexpr int kCols = 5;
  double secs[kCols] = {};
  long steps[kCols] = {};
  std::vector<double> r_ctx, r_lanes;
  int done_rounds = 0;
  for (int r = 0; r < rounds; ++r) {
    double t[kCols] = {};
    int n[kCols] = {};
    bool ok = true;
    for (int k = 0; k < kCols && ok; ++k) {
      const int col = (r + k) % kCols;
      long view = 0;
      if (col == 0) {
        if (restore) (void)PinThisThreadTo(server_cpu);
        const auto t0 = Clock::now();
        for (; n[0] < block; ++n[0]) libsumo::Simulation::step();
        t[0] = Since(t0);
      } else if (col == 1) {
        if (restore) (void)PinThisThreadTo(client_cpu);
        t[1] = dds.Steps(block, &n[1]);
        ok = n[1] == block;
      } else {
        TraciServe& peer = col == 2 ? tc : col == 3 ? tl : tr;
        ok = peer.Block(block, &t[col], &n[col], &view) && n[col] == block;
      }
      if (!ok) std::fprintf(stderr, "interleaved run at %.2f, round %d: column %d stepped %d of %d steps\n", d, r + 1, col, n[col], block);
    }
    if (!ok) break;  // (a route ended or a peer failed: the rounds so far count)
    for (int k = 0; k < kCols; ++k) secs[k] += t[k], steps[k] += n[k];
    r_ctx.push_back(t[2] / t[1]);
    r_lanes.push_back(t[3] / t[1]);
    ++done_rounds;
  }
  if (restore) (void)PinThisThreadTo(server_cpu);
  *worker_malloc = dds.Finish(secs[1]).worker_malloc;
  if (done_rounds == 0) {
    std::fprintf(stderr, "interleaved run at %.2f: no round completed\n", d);
    return 1;
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  double rate[kCols];
  for (int k = 0; k < kCols; ++k) rate[k] = steps[k] / secs[k];
  std::printf("| %.2f | %d x %d | %.0f | %.0f (%.2f) | %.0f (%.2f) | %.0f (%.2f) | %.0f (%.2f) | %.3f | %.3f | %.3f | %.3f |\n", d, done_rounds, block,
              rate[0], rate[1], rate[1] / rate[0], rate[2], rate[2] / rate[0], rate[3], rate[3] / rate[0], rate[4], rate[4] / rate[0],
              rate[1] / rate[2], median(r_ctx), rate[1] / rate[3], median(r_lanes));
  std::fflush(stdout);
  return 0;
}

}  // namespace

// --resets: what an episode start costs, phase by phase (the simulator's own time budget), per
// reset and in SUMO steps of the same town, for per-seed warm-up states and for starts on the
// warm-up checkpoints (sumo.start_on_checkpoints), each over `n` new seeds (first use) and again
// over the same seeds (every later use), with `steps` steps per episode.
int ResetTable(SumoSimulator& sim, const std::vector<double>& levels, int n, int steps) {
  std::printf("| town.density | start | pass | reset ms | load | load_state | warm-up steps | save_state | insert_ego (attempts) | SUMO step ms | reset in SUMO steps |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|\n");
  const std::vector<std::string> phases = {"load", "load_state", "warmup_steps", "save_state", "insert_ego"};
  for (double d : levels) {
    const std::string dir = Town("grid", d, 7);
    for (bool on_ck : {false, true}) {
      const std::string cache = testing::MakeTempDir("simbench_cache");
      sim.SetStateCacheDir(cache);
      sim.SetWarmupCheckpoints(10.0, 4);
      sim.SetStartOnCheckpoints(on_ck);
      for (int pass = 0; pass < 2; ++pass) {
        const TimeBudget before = *sim.budget();
        double reset_s = 0, attempts = 0;
        for (int i = 0; i < n; ++i) {
          EpisodeRequest req{dir, static_cast<uint64_t>(100 + i)};
          const auto t0 = Clock::now();
          auto r = sim.Reset(req);
          reset_s += Since(t0);
          if (!r.ok()) {
            std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
            return 1;
          }
          attempts += sim.last_reset_insert_attempts();
          scene::Scene s = r->scene;
          for (int k = 0; k < steps; ++k) {
            auto st = sim.Step(Follow(s.ego, s.route, s.route_mask));
            if (!st.ok() || st->done) break;
            s = st->scene;
          }
        }
        const TimeBudget& after = *sim.budget();
        auto ms = [&](const std::string& ph) { return 1e3 * (after.Seconds(ph) - before.Seconds(ph)) / n; };
        unsigned long long step_calls = 0, step_calls0 = 0;
        for (const auto& p : after.phases())
          if (p.name == "sumo_step") step_calls = p.calls;
        for (const auto& p : before.phases())
          if (p.name == "sumo_step") step_calls0 = p.calls;
        const double step_ms = step_calls > step_calls0 ? 1e3 * (after.Seconds("sumo_step") - before.Seconds("sumo_step")) / static_cast<double>(step_calls - step_calls0) : 0;
        std::printf("| %.2f | %s | %s | %.0f | %.0f | %.0f | %.0f | %.0f | %.0f (%.1f) | %.2f | %.0f |\n", d, on_ck ? "checkpoints" : "per seed",
                    pass == 0 ? "first use" : "later use", 1e3 * reset_s / n, ms("load"), ms("load_state"), ms("warmup_steps"), ms("save_state"),
                    ms("insert_ego"), attempts / n, step_ms, step_ms > 0 ? 1e3 * reset_s / n / step_ms : 0.0);
        std::fflush(stdout);
      }
      std::filesystem::remove_all(cache);
    }
    // Reading the world each step: every agent of the network vs those within 250 m of the ego.
    for (double radius : {0.0, 250.0}) {
      sim.SetReadRadius(radius);
      const TimeBudget before = *sim.budget();
      int n_steps = 0;
      for (int i = 0; i < std::max(2, n / 4); ++i) {
        auto r = sim.Reset({dir, static_cast<uint64_t>(100 + i)});
        if (!r.ok()) return 1;
        scene::Scene s = r->scene;
        for (int k = 0; k < 50; ++k, ++n_steps) {
          auto st = sim.Step(Follow(s.ego, s.route, s.route_mask));
          if (!st.ok() || st->done) break;
          s = st->scene;
        }
      }
      const TimeBudget& after = *sim.budget();
      auto per = [&](const char* ph) { return 1e3 * (after.Seconds(ph) - before.Seconds(ph)) / std::max(1, n_steps); };
      std::printf("| %.2f | read radius %s | %d steps | read_world %.2f ms/step | sumo_step %.2f ms/step | ratio %.2f |\n", d,
                  radius > 0 ? "250 m" : "all", n_steps, per("read_world"), per("sumo_step"), per("read_world") / std::max(1e-9, per("sumo_step")));
    }
    sim.SetReadRadius(0);
  }
  sim.SetStartOnCheckpoints(false);
  sim.SetWarmupCheckpoints(0, 1);
  sim.SetStateCacheDir("");
  return 0;
}

int main(int argc, char** argv) {
  CLI::App app{"sim_bench: bare SUMO vs SumoSimulator vs sim_worker over DDS vs TraCI; --density: agents in view per town"};
  bool density = false;
  int steps = 250;
  std::vector<double> levels = {0.3, 0.65, 1.05};
  app.add_flag("--density", density, "agents-in-view table per town shape instead of the speed table");
  int resets = 0;
  app.add_option("--resets", resets, "episode-start cost table over this many seeds per mode instead of the speed table");
  app.add_option("--steps", steps, "steps per measurement");
  app.add_option("--levels", levels, "town.density of the grid towns of the speed table");
  std::vector<std::string> shapes = {"grid", "spider", "rand"};
  int worker_cpu = 0;
  app.add_option("--worker-cpu", worker_cpu,
                 "the DDS sim_worker's --cpu: pinned as deploy/rdar pins a host's first worker (default 0; -1: not pinned)");
  std::string state_cache;
  app.add_option("--state-cache", state_cache,
                 "this process's episodes (bare and in-process) start from warm-up states in this folder, as the sim_worker's do, "
                 "and so does the TraCI peer's sumo (default: none, each warms up itself)");
  app.add_option("--shapes", shapes, "town shapes of the --density table");
  std::string placement = "free";
  app.add_option("--placement", placement,
                 "free: only the DDS worker's simulator thread is pinned (--worker-cpu), everything else goes where the kernel puts it; "
                 "split: every simulator (this process's bare and in-process SUMO, the worker, the TraCI peer's sumo server) on the "
                 "--worker-cpu-th CPU and every client (this process's DDS side, the TraCI client) on the next one, so no column "
                 "steps SUMO on another CPU than the others and no client shares it; shared: all of them on the --worker-cpu-th CPU")
      ->check(CLI::IsMember({"free", "split", "shared"}));
  int interleave = 0, rounds = 15;
  app.add_option("--interleave", interleave,
                 "instead of the speed table: bare SUMO, ours via DDS, the TraCI context clients and the sumo server alone stepped "
                 "in turn, this many steps each, --rounds times (0: off)");
  app.add_option("--rounds", rounds, "with --interleave: rounds of blocks");
  std::string traci_malloc = "installed";
  app.add_option("--traci-malloc", traci_malloc,
                 "installed: the TraCI peers' sumo server runs on the malloc it is built with (glibc's), as a user runs it; ours: "
                 "on this process's malloc too (LD_PRELOAD of it), so that only the code differs from ours")
      ->check(CLI::IsMember({"installed", "ours"}));
  CLI11_PARSE(app, argc, argv);
  const MallocInfo own_malloc = CurrentMalloc();
  if (traci_malloc == "ours") {
    if (own_malloc.library.empty()) {
      std::fprintf(stderr, "--traci-malloc ours: this process runs on %s, not on a preloadable library; it is the installed one\n",
                   own_malloc.name.c_str());
      return 2;
    }
    // Every child inherits it: the TraCI peers and their sumo servers (and the sim_worker, which is linked to it anyway).
    ::setenv("LD_PRELOAD", own_malloc.library.c_str(), 1);
  }
  std::printf("malloc: bare SUMO and ours in process (this process) on %s; the TraCI peers' sumo server on %s\n\n", own_malloc.name.c_str(),
              traci_malloc == "ours" ? (own_malloc.name + " (preloaded, --traci-malloc ours)").c_str() : "the installed one (glibc's)");
  const bool split = placement != "free";  // (pinned: split or shared)
  const auto allowed = AllowedCpus();
  int server_cpu = -1, client_cpu = -1;
  if (split) {
    if (!allowed.ok() || allowed->size() < 2 || worker_cpu < 0) {
      std::fprintf(stderr, "--placement %s needs two CPUs and --worker-cpu >= 0\n", placement.c_str());
      return 2;
    }
    server_cpu = (*allowed)[static_cast<size_t>(worker_cpu) % allowed->size()];
    client_cpu = (*allowed)[static_cast<size_t>(worker_cpu + (placement == "split" ? 1 : 0)) % allowed->size()];
    if (!PinThisThreadTo(server_cpu).ok()) return 1;
    std::printf("placement %s: simulators on CPU %d, clients on CPU %d\n\n", placement.c_str(), server_cpu, client_cpu);
  }
  (void)rdar::sim::SettleSumoHome();  // before any thread (sumo_home.h): unset SUMO_HOME → /usr/share/sumo; neither → Create says so
  SimOptions o;
  o.start_jitter_s = 0;  // warm-up = warmup_s exactly, so every peer starts from the same state
  o.events.terminate_on_collision = false;
  o.events.terminate_on_offroad = false;
  SumoOptions so;
  so.state_cache_dir = state_cache;
  auto sim = std::move(SumoSimulator::Create(o, so).value());
  if (density) return DensityTable(*sim, 50, shapes);
  if (resets > 0) {
    o.start_jitter_s = 30;
    auto jittered = std::move(sim);
    jittered.reset();
    auto sim2 = std::move(SumoSimulator::Create(o).value());
    return ResetTable(*sim2, levels, resets, 23);
  }

  const int warm = static_cast<int>(o.warmup_s / o.step_s);
  std::string worker_malloc;  // (from the sim_worker's log)
  if (interleave > 0) {
    std::printf("Stepped in turn, blocks of %d steps: bare SUMO (libsumo), ours via DDS, TraCI context sub., TraCI context sub. + lanes, "
                "and the sumo server stepping alone (one TraCI call per block: the sumo binary against libsumo) "
                "(steps/s over the same rounds; ratios to bare; ours / TraCI as a ratio of rates and as the median of each round's)\n\n"
                "| town.density | rounds x steps | bare SUMO steps/s | ours via DDS | TraCI context sub. | TraCI context sub. + lanes | "
                "sumo server alone | ours / TraCI context | median of rounds | ours / TraCI + lanes | median of rounds |\n"
                "|---|---|---|---|---|---|---|---|---|---|---|\n",
                interleave);
    for (double d : levels) {
      const std::string dir = Town("grid", d, 7);
      EpisodeRequest req{dir, 1};
      req.episode_steps = 100000;
      const std::string tmp = testing::MakeTempDir("simbench_sets");
      (void)WriteScenarioSets(ScenarioSets{{dir}, {}}, tmp + "/sets.yaml");
      if (InterleavedRow(*sim, req, d, tmp, warm, interleave, rounds, worker_cpu, server_cpu, client_cpu,
                         split ? std::optional<std::vector<int>>(*allowed) : std::nullopt, &worker_malloc) != 0)
        return 1;
    }
    std::printf("\nthe sim_worker ran on %s\n", worker_malloc.c_str());
    return 0;
  }
  std::printf("| town.density | agents in sim | ≤60 m (uncapped, bare run) | ≤60 m (TraCI peer) | observed (cap 128) | bare SUMO steps/s | ours in-process | "
              "ours via DDS | TraCI getters | TraCI context sub. | TraCI context sub. + lanes | TraCI stepping only (the sumo server) |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  std::vector<std::string> breakdown;
  // Ours via DDS against the TraCI clients directly (steps/s ratios of the same run).
  std::vector<std::string> against_traci;
  for (double d : levels) {
    const std::string dir = Town("grid", d, 7);
    EpisodeRequest req{dir, 1};
    req.episode_steps = 100000;
    // Bare: same load + warm-up + ego, then plain steps.
    if (!sim->Reset(req).ok()) return 1;
    const int n_sim = libsumo::Vehicle::getIDCount() + libsumo::Person::getIDCount();
    // Only the steps are timed; between them, the agents within 60 m of the ego (uncapped).
    double bare_s = 0;
    long near = 0;
    for (int i = 0; i < steps; ++i) {
      const auto ts = Clock::now();
      libsumo::Simulation::step();
      bare_s += Since(ts);
      const auto ids = libsumo::Vehicle::getIDList();
      if (std::find(ids.begin(), ids.end(), "rdar_ego") == ids.end()) continue;
      const auto e = libsumo::Vehicle::getPosition("rdar_ego");
      for (const auto& id : ids)
        if (id != "rdar_ego") {
          const auto p = libsumo::Vehicle::getPosition(id);
          near += std::hypot(p.x - e.x, p.y - e.y) <= 60;
        }
      for (const auto& id : libsumo::Person::getIDList()) {
        const auto p = libsumo::Person::getPosition(id);
        near += std::hypot(p.x - e.x, p.y - e.y) <= 60;
      }
    }
    const double bare = steps / bare_s;
    // Ours, in process.
    auto r = sim->Reset(req);
    if (!r.ok()) return 1;
    const std::vector<std::string> route = sim->route().edges;
    scene::Scene s = r->scene;
    long agents = 0;
    int n = 0;
    const TimeBudget before = *sim->budget();
    const auto t0 = Clock::now();
    for (; n < steps; ++n) {
      auto st = sim->Step(Follow(s.ego, s.route, s.route_mask));
      if (!st.ok()) break;
      s = st->scene;
      agents += s.num_agents();
      if (st->done) break;
    }
    const double ours = n / Since(t0);
    {  // where our step's time goes, against the bare step (ms per step)
      const TimeBudget& after = *sim->budget();
      std::string parts;
      for (const auto& ph : after.phases()) {
        const double ms = 1e3 * (ph.seconds - before.Seconds(ph.name)) / std::max(1, n);
        if (ms > 0.0005) parts += fmt::format(" {} {:.3f}", ph.name, ms);
      }
      breakdown.push_back(fmt::format("| {:.2f} | {:.3f} | {:.3f} |{} |", d, 1e3 / bare, 1e3 / ours, parts));
    }
    // Through DDS from a sim_worker process (this process's SUMO idles meanwhile).
    const std::string tmp = testing::MakeTempDir("simbench_sets");
    (void)WriteScenarioSets(ScenarioSets{{dir}, {}}, tmp + "/sets.yaml");
    if (split && !UnpinThisThread(*allowed).ok()) return 1;  // the worker is started unpinned: its --cpu counts all CPUs
    const DdsResult dds = StepThroughDds(dir, steps, tmp, worker_cpu, client_cpu);
    worker_malloc = dds.worker_malloc;
    if (split && !PinThisThreadTo(server_cpu).ok()) return 1;
    breakdown.push_back(fmt::format("| {:.2f}, via DDS (the worker's phases; its SUMO step is the worker's own) | {:.3f} | {:.3f} |{} |", d, 1e3 / bare,
                                    dds.steps_per_s > 0 ? 1e3 / dds.steps_per_s : 0.0,
                                    dds.worker_budget + fmt::format(" — this process: request_write {:.3f} request_to_answer {:.3f}",
                                                                    dds.request_write_ms, dds.request_to_answer_ms)));
    // With --state-cache the peer starts from the state this process's episodes loaded.
    const std::string state = sim->last_reset_state_file();
    const auto tg = TraciPeer(dir + "/scenario.sumocfg", route, warm, steps, "getters", state, server_cpu, client_cpu);
    const auto tc = TraciPeer(dir + "/scenario.sumocfg", route, warm, steps, "context", state, server_cpu, client_cpu);
    // The same with each vehicle's lane and lane position, which our observation is made of too.
    const auto tl = TraciPeer(dir + "/scenario.sumocfg", route, warm, steps, "context-lanes", state, server_cpu, client_cpu);
    const auto ts = TraciPeer(dir + "/scenario.sumocfg", route, warm, steps, "step", state, server_cpu, client_cpu);
    std::printf("| %.2f | %d | %.0f | %.0f | %.1f | %.0f | %.0f (%.2f) | %.0f (%.2f) | %.1f (%.3f) | %.0f (%.2f) | %.0f (%.2f) | %.0f (%.2f) |\n", d,
                n_sim, double(near) / steps, tg.second,
                n ? double(agents) / n : 0.0, bare, ours, ours / bare, dds.steps_per_s, dds.steps_per_s / bare, tg.first, tg.first / bare,
                tc.first, tc.first / bare, tl.first, tl.first / bare, ts.first, ts.first / bare);
    against_traci.push_back(fmt::format("| {:.2f} | {:.3f} | {:.3f} |", d, tc.first > 0 ? dds.steps_per_s / tc.first : 0.0,
                                        tl.first > 0 ? dds.steps_per_s / tl.first : 0.0));
    std::fflush(stdout);
  }
  std::printf("\nIn-process step, ms per step: bare SUMO step, ours, and our phases (SumoSimulator's time budget):\n\n"
              "| town.density | bare | ours | phases |\n|---|---|---|---|\n");
  for (const std::string& line : breakdown) std::printf("%s\n", line.c_str());
  std::printf("\nOurs via DDS against the TraCI clients, steps/s ratio (> 1: ours faster):\n\n"
              "| town.density | / TraCI context sub. | / TraCI context sub. + lanes |\n|---|---|---|\n");
  for (const std::string& line : against_traci) std::printf("%s\n", line.c_str());
  std::printf("\nthe sim_worker ran on %s\n", worker_malloc.c_str());
  return 0;
}
