// Transport benchmark: Trajectory samples/s and MB/s from this process to a reader in
// another process, and the time to deliver one 8 MB WeightSnapshot to 1 and to 4 reader processes;
// each next to memcpy of the same bytes measured in the same run (ratio). The lock-step
// DriveCommand → Observation round trip with a stand-in worker, answered at once and 2 ms after
// the command (as after a SUMO step), each next to a TCP socket doing the same. Then the same
// measurements with DDS Security on (keystore made by deploy/rdar keystore: authentication,
// access control, AES-GCM of every submessage and payload) and the cost as a same-run ratio; and the
// same again with Fast DDS's shared-memory transport (experiment.shared_memory, off by default: see
// common/transport/experiment.h) against the default UDP loopback. Prints tables.
// Usage: transport_bench [TRAJECTORIES=600] [plain]   ("plain": skip the security run)
#include <algorithm>
#include <csignal>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <regex>
#include <thread>
#include <vector>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include "common/core/clock.h"
#include "common/testing/busy_work.h"
#include "common/testing/testing.h"
#include "common/testing/worker_call.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

using namespace rdar;
using Clk = std::chrono::steady_clock;

namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

// Median seconds of one memcpy of `bytes` (cold destination each time: like a fresh sample).
double MemcpySeconds(size_t bytes, int reps, bool warm) {
  std::vector<char> src(bytes, 1);
  std::vector<double> t;
  std::vector<char> dst_warm(bytes);
  for (int i = 0; i < reps; ++i) {
    if (warm) {
      auto a = Clk::now();
      std::memcpy(dst_warm.data(), src.data(), bytes);
      t.push_back(std::chrono::duration<double>(Clk::now() - a).count());
    } else {
      std::unique_ptr<char[]> dst(new char[bytes]);  // untouched pages: the copy pays page faults
      auto a = Clk::now();
      std::memcpy(dst.get(), src.data(), bytes);
      t.push_back(std::chrono::duration<double>(Clk::now() - a).count());
    }
    src[i % bytes] ^= 1;
  }
  return Median(t);
}

msg::Trajectory MakeTrajectory(const scene::SceneSpec& spec, int T) {
  msg::Trajectory tr;
  tr.actor_id("bench");
  tr.unroll_length(T);
  tr.k_max(20);
  tr.spec_hash(spec.Hash());
  const scene::Scene s = transport::FullSizeScene(spec);
  for (int t = 0; t <= T; ++t) {
    msg::SceneTensors st;
    transport::SceneToMsg(s, &st);
    tr.scenes().push_back(st);
  }
  for (int t = 0; t < T; ++t) {
    tr.k().push_back(10);
    for (int j = 0; j < 20; ++j) tr.sample_idx().push_back(j < 10 ? j : -1);
    tr.behaviour_logp().push_back(-5);
    tr.reward().push_back(1);
    tr.done().push_back(0);
    tr.episode_id().push_back(1);
  }
  return tr;
}

struct SnapRow {
  int readers;
  double median_ms, max_ms;
};
// The lock-step round trip's second form: the answer comes kWorkUs after the command, as a
// sim_worker's does after a SUMO step (2 ms: a step of the town.density 0.30 grid town).
constexpr double kWorkUs = 2000;
constexpr int kGapRoundTrips = 400;

struct Figures {
  double traj_bytes = 0, traj_rate = 0, traj_mbs = 0, send_s = 0, recv_s = 0;
  int received = 0;
  // Lock-step DriveCommand → Observation round trips with a stand-in sim_worker (dds_peer
  // echo-observations): bytes of one Observation, median and mean round trip (µs).
  double obs_bytes = 0, rtt_median_us = 0, rtt_mean_us = 0;
  int round_trips = 0;
  // The same with the stand-in busy for kWorkUs before each answer (a SUMO step): median and mean
  // round trip minus that work (µs).
  double gap_median_us = 0, gap_mean_us = 0;
  int gap_round_trips = 0;
  std::vector<SnapRow> rows;
};

// One measurement on `ex` (security as ex.security says). Enclaves, when secure: the trajectory
// writer is an actor, its sink the learner, the weights writer the param server, its sinks actors.
Result<Figures> Measure(const transport::ExperimentOptions& ex, int kTrajectories, const std::string& tag) {
  const int kSnapshots = 12;
  const int kRoundTrips = 2000;
  const bool sec = ex.security.enabled;
  const std::string p = ex.topic_prefix + "/local/";
  auto with_enclave = [&](transport::ExperimentOptions o, const std::string& who) {
    if (sec) o.security.enclave = p + who;
    return o;
  };
  RDAR_ASSIGN_OR_RETURN(auto tpart, transport::Participant::Create(with_enclave(ex, "actor/0"), "bench"));
  RDAR_ASSIGN_OR_RETURN(auto wpart, transport::Participant::Create(with_enclave(ex, "param_server/0"), "bench"));
  const std::vector<std::string> base = {testing::BinaryPath("rdar_dds_peer"), "--domain=" + std::to_string(ex.domain_id),
                                         "--prefix=" + ex.topic_prefix};
  auto with = [&](std::vector<std::string> extra, const std::string& who) {
    auto a = base;
    a.insert(a.end(), extra.begin(), extra.end());
    if (ex.shared_memory) a.push_back("--shared-memory");
    if (sec) {
      a.push_back("--keystore=" + ex.security.keystore);
      a.push_back("--enclave=" + p + who);
    }
    return a;
  };
  Figures f;
  // --- Trajectories: 32 steps × 128 agents, the real contract size.
  scene::SceneSpec spec;
  msg::Trajectory tr = MakeTrajectory(spec, 32);
  f.traj_bytes = msg::Trajectory::getCdrSerializedSize(tr);
  RDAR_ASSIGN_OR_RETURN(auto w, tpart->MakeWriter<msg::TrajectoryPubSubType>(transport::topics::kTrajectory,
                                                                             transport::profiles::kTrajectoryWriter));
  testing::ChildProcess sink(with({"--mode=sink-trajectories", "--count=" + std::to_string(kTrajectories), "--timeout-s=120"},
                                  "learner/0"),
                             ex.run_dir + "/sink_" + tag + ".log");
  if (!w->WaitForMatched(1, 30)) return Status::Timeout("trajectory sink did not match: " + sink.ReadLog());
  auto t0 = Clk::now();
  for (int i = 0; i < kTrajectories; ++i) {
    tr.trajectory_seq(i);
    RDAR_RETURN_IF_ERROR(w->Write(tr, 30));
  }
  (void)w->WaitForAcks(60);
  f.send_s = std::chrono::duration<double>(Clk::now() - t0).count();
  sink.Wait(60);
  std::smatch m;
  std::string slog = sink.ReadLog();
  f.recv_s = f.send_s;
  if (std::regex_search(slog, m, std::regex("received (\\d+) bytes [0-9.]+ seconds ([0-9.]+)"))) {
    f.received = std::stoi(m[1]);
    f.recv_s = std::max(1e-9, std::stod(m[2]));
  }
  f.traj_rate = f.received / f.send_s;
  f.traj_mbs = f.traj_rate * f.traj_bytes / 1e6;

  // --- Lock-step round trips, as an actor steps a sim_worker: one command, one full-size answer.
  // The stand-in worker is actor 0's first worker (a0w0), whose enclave and topics the secure
  // run's keystore has (deploy.workers_per_actor 1). First answered at once, then after kWorkUs
  // of work each (both sides' threads sleep meanwhile, as they do while SUMO steps).
  for (const double work_us : {0.0, kWorkUs}) {
    const int n = work_us > 0 ? kGapRoundTrips : kRoundTrips;
    const std::string worker = "a0w0";
    RDAR_ASSIGN_OR_RETURN(auto cw, tpart->MakeWriter<msg::DriveCommandPubSubType>(transport::topics::SimCommand(worker),
                                                                                  transport::profiles::kCommandWriter));
    RDAR_ASSIGN_OR_RETURN(auto orr, tpart->MakeReader<msg::ObservationPubSubType>(transport::topics::SimObservation(worker),
                                                                                  transport::profiles::kCommandReader));
    testing::ChildProcess echo(with({"--mode=echo-observations", "--id=" + worker, "--timeout-s=20", fmt::format("--work-us={}", work_us)},
                                    "sim_worker/" + worker),
                               ex.run_dir + "/echo_" + tag + (work_us > 0 ? "_gap" : "") + ".log");
    if (!cw->WaitForMatched(1, 30) || !orr->WaitForMatched(1, 30)) return Status::Timeout("echo peer did not match: " + echo.ReadLog());
    msg::DriveCommand c;
    c.worker_id(worker);
    c.actor_id("bench");
    c.kind(msg::CMD_STEP);
    msg::Observation o;
    std::vector<double> rtt;
    for (int i = 0; i < n + 50; ++i) {
      c.request_seq(i + 1);
      const auto a = Clk::now();
      // (best-effort: written again after 0.5 s unanswered, as the actor does)
      if (!testing::CallWorker(*cw, *orr, c, &o, 5)) return Status::Timeout(fmt::format("round trip {} unanswered: {}", i, echo.ReadLog()));
      if (i >= 50) rtt.push_back(1e6 * std::chrono::duration<double>(Clk::now() - a).count() - work_us);  // the first 50 warm up
    }
    double sum = 0;
    for (double x : rtt) sum += x;
    if (work_us > 0) {
      f.gap_round_trips = static_cast<int>(rtt.size());
      f.gap_median_us = Median(rtt);
      f.gap_mean_us = sum / static_cast<double>(rtt.size());
    } else {
      f.obs_bytes = msg::Observation::getCdrSerializedSize(o);
      f.round_trips = static_cast<int>(rtt.size());
      f.rtt_median_us = Median(rtt);
      f.rtt_mean_us = sum / static_cast<double>(rtt.size());
    }
    echo.Stop(SIGTERM, 10);
  }

  // --- 8 MB snapshots to 1 and 4 readers.
  const size_t kParams = 2 * 1024 * 1024;  // 8 MiB of floats
  RDAR_ASSIGN_OR_RETURN(auto ww, wpart->MakeWriter<msg::WeightSnapshotPubSubType>(transport::topics::kWeights,
                                                                                  transport::profiles::kWeightsWriter));
  std::vector<float> params(kParams, 0.5f);
  msg::WeightSnapshot snap;
  for (int readers : {1, 4}) {
    std::vector<testing::ChildProcess> rs;
    for (int r = 0; r < readers; ++r) {
      rs.emplace_back(with({"--mode=sink-weights", "--count=" + std::to_string(kSnapshots), "--timeout-s=60"}, "actor/0"),
                      ex.run_dir + "/w" + tag + std::to_string(readers) + "_" + std::to_string(r) + ".log");
    }
    if (!ww->WaitForMatched(readers, 30)) return Status::Timeout("weight sinks did not match");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    for (int i = 0; i < kSnapshots; ++i) {
      params[i] = static_cast<float>(i);
      snap = transport::MakeSnapshot("bench", 1, 1000 * readers + i, params, "bench", SystemClock::Get().UnixNanos());
      RDAR_RETURN_IF_ERROR(ww->Write(snap, 10));
      (void)ww->WaitForAcks(10);
      std::this_thread::sleep_for(std::chrono::milliseconds(150));
    }
    // Per snapshot: delivery to all readers = the slowest reader's latency.
    std::vector<double> per(kSnapshots, 0.0);
    for (auto& r : rs) {
      r.Wait(60);
      std::string log = r.ReadLog();
      std::regex re("version (\\d+) params \\d+ ok 1 sum [0-9a-f]+ latency_ms ([0-9.]+)");
      for (std::sregex_iterator it(log.begin(), log.end(), re), end; it != end; ++it) {
        const int idx = std::stoi((*it)[1]) - 1000 * readers;
        if (idx >= 0 && idx < kSnapshots) per[idx] = std::max(per[idx], std::stod((*it)[2]));
      }
    }
    per.erase(per.begin());  // the first sample pays page faults of fresh buffers
    f.rows.push_back({readers, Median(per), *std::max_element(per.begin(), per.end())});
    ww.reset();  // a fresh writer: the next round starts without TRANSIENT_LOCAL history
    RDAR_ASSIGN_OR_RETURN(ww, wpart->MakeWriter<msg::WeightSnapshotPubSubType>(transport::topics::kWeights,
                                                                               transport::profiles::kWeightsWriter));
  }
  return f;
}

// The bare thing the lock-step round trip wraps: a TCP loopback socket to another process (as a
// TraCI client talks to its SUMO server), `cmd_bytes` out and `answer_bytes` back per round trip.
// Returns the median and mean round trip (µs), or {-1, -1} if the socket could not be set up.
std::pair<double, double> TcpRoundTrips(size_t cmd_bytes, size_t answer_bytes, int n, double work_us = 0) {
  const int ls = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (ls < 0 || ::bind(ls, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(ls, 1) != 0 ||
      ::getsockname(ls, reinterpret_cast<sockaddr*>(&addr), &len) != 0)
    return {-1, -1};
  auto full = [](int fd, char* buf, size_t bytes, bool send) {
    for (size_t done = 0; done < bytes;) {
      const ssize_t k = send ? ::send(fd, buf + done, bytes - done, MSG_NOSIGNAL) : ::recv(fd, buf + done, bytes - done, 0);
      if (k <= 0) return false;
      done += static_cast<size_t>(k);
    }
    return true;
  };
  const int one = 1;
  const pid_t child = ::fork();
  if (child == 0) {  // the server: answers every command
    const int fd = ::accept(ls, nullptr, nullptr);
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    std::vector<char> in(cmd_bytes), out(answer_bytes, 7);
    testing::MemoryWalk walk(work_us > 0 ? 16u << 20 : 0);  // as dds_peer's --work-us
    while (full(fd, in.data(), cmd_bytes, false)) {
      walk.For(work_us);
      out[0] = static_cast<char>(walk.sum());  // (keeps the walk)
      if (!full(fd, out.data(), answer_bytes, true)) break;
    }
    ::_exit(0);
  }
  ::close(ls);
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  std::pair<double, double> res{-1, -1};
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    std::vector<char> cmd(cmd_bytes, 1), answer(answer_bytes);
    std::vector<double> t;
    bool ok = true;
    for (int i = 0; i < n + 50 && ok; ++i) {
      const auto a = Clk::now();
      ok = full(fd, cmd.data(), cmd_bytes, true) && full(fd, answer.data(), answer_bytes, false);
      if (i >= 50) t.push_back(1e6 * std::chrono::duration<double>(Clk::now() - a).count() - work_us);
    }
    if (ok) {
      double sum = 0;
      for (double x : t) sum += x;
      res = {Median(t), sum / static_cast<double>(t.size())};
    }
  }
  ::close(fd);
  ::kill(child, SIGTERM);
  ::waitpid(child, nullptr, 0);
  return res;
}

// A same-run comparison table: `other` against `base`, ratios other / base.
void PrintAgainst(const char* title, const char* base_name, const char* other_name, const Figures& base, const Figures& other) {
  std::printf("\n%s\n\n| what | %s | %s | ratio (%s / %s) |\n|---|---|---|---|\n", title, base_name, other_name, other_name,
              base_name);
  std::printf("| Trajectory (%.0f KB): samples/s | %.0f | %.0f | %.3f |\n", base.traj_bytes / 1e3, base.traj_rate,
              other.traj_rate, other.traj_rate / base.traj_rate);
  std::printf("| Trajectory MB/s | %.0f | %.0f | %.3f |\n", base.traj_mbs, other.traj_mbs, other.traj_mbs / base.traj_mbs);
  std::printf("| lock-step DriveCommand → Observation (%.0f KB) round trip: median µs (mean) | %.0f (%.0f) | %.0f (%.0f) | %.2f |\n",
              base.obs_bytes / 1e3, base.rtt_median_us, base.rtt_mean_us, other.rtt_median_us, other.rtt_mean_us,
              other.rtt_median_us / base.rtt_median_us);
  std::printf("| the same, answered %.0f ms after the command: median µs beyond that (mean) | %.0f (%.0f) | %.0f (%.0f) | %.2f |\n",
              kWorkUs / 1e3, base.gap_median_us, base.gap_mean_us, other.gap_median_us, other.gap_mean_us,
              other.gap_median_us / base.gap_median_us);
  for (size_t i = 0; i < base.rows.size() && i < other.rows.size(); ++i) {
    std::printf("| 8 MiB WeightSnapshot to %d reader(s): median ms (max) | %.2f (%.2f) | %.2f (%.2f) | %.2f |\n",
                base.rows[i].readers, base.rows[i].median_ms, base.rows[i].max_ms, other.rows[i].median_ms, other.rows[i].max_ms,
                other.rows[i].median_ms / base.rows[i].median_ms);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const int kTrajectories = argc > 1 ? std::atoi(argv[1]) : 600;
  const bool with_security = !(argc > 2 && std::string(argv[2]) == "plain");
  transport::ExperimentOptions ex = testing::LoopbackExperiment("bench");
  auto plain = Measure(ex, kTrajectories, "plain");
  if (!plain.ok()) {
    std::fprintf(stderr, "%s\n", plain.status().ToString().c_str());
    return 1;
  }
  const double traj_bytes = plain->traj_bytes;
  const double memcpy_traj = MemcpySeconds(static_cast<size_t>(traj_bytes), 200, true);
  const double memcpy_traj_rate = 1.0 / memcpy_traj;
  const size_t kParams = 2 * 1024 * 1024;
  const double memcpy8_warm = MemcpySeconds(kParams * 4, 20, true) * 1e3;
  const double memcpy8_cold = MemcpySeconds(kParams * 4, 20, false) * 1e3;

  std::printf("\nRDAR transport benchmark (Fast DDS 2.9, UDP loopback with 4 MiB buffers, reader in another process)\n\n");
  std::printf("| what | ours | memcpy of the same bytes | ratio (ours / memcpy) |\n|---|---|---|---|\n");
  std::printf("| Trajectory 32 steps x 128 agents (%.0f KB): samples/s | %.0f | %.0f | %.4f |\n", traj_bytes / 1e3,
              plain->traj_rate, memcpy_traj_rate, plain->traj_rate / memcpy_traj_rate);
  std::printf("| Trajectory MB/s | %.0f | %.0f | %.4f |\n", plain->traj_mbs, memcpy_traj_rate * traj_bytes / 1e6,
              plain->traj_mbs / (memcpy_traj_rate * traj_bytes / 1e6));
  for (const auto& r : plain->rows) {
    std::printf("| 8 MiB WeightSnapshot to %d reader(s): median ms (max) | %.2f (%.2f) | %.3f warm / %.3f fresh | %.0fx warm |\n",
                r.readers, r.median_ms, r.max_ms, memcpy8_warm, memcpy8_cold, r.median_ms / memcpy8_warm);
  }
  {
    msg::DriveCommand c;
    c.worker_id("echo");
    c.actor_id("bench");
    const auto tcp = TcpRoundTrips(msg::DriveCommand::getCdrSerializedSize(c), static_cast<size_t>(plain->obs_bytes), plain->round_trips);
    std::printf("| lock-step DriveCommand → Observation (%.0f KB), %d round trips: median µs (mean) | %.0f (%.0f) | TCP loopback to another process (as TraCI): %.0f (%.0f) | %.2f |\n",
                plain->obs_bytes / 1e3, plain->round_trips, plain->rtt_median_us, plain->rtt_mean_us, tcp.first, tcp.second,
                plain->rtt_median_us / tcp.first);
    // Both sides' threads sleep while the answer is being made, as during a SUMO step: waking
    // them is part of each round trip then (on this VM it costs more than the transfer).
    const auto tcp_gap = TcpRoundTrips(msg::DriveCommand::getCdrSerializedSize(c), static_cast<size_t>(plain->obs_bytes),
                                       plain->gap_round_trips, kWorkUs);
    std::printf("| the same, answered %.0f ms after the command (the stand-in busy meanwhile, as in a SUMO step), %d round trips: "
                "median µs beyond that (mean) | %.0f (%.0f) | TCP, the same: %.0f (%.0f) | %.2f |\n",
                kWorkUs / 1e3, plain->gap_round_trips, plain->gap_median_us, plain->gap_mean_us, tcp_gap.first, tcp_gap.second,
                plain->gap_median_us / tcp_gap.first);
  }
  std::printf("\n(trajectories: %d sent, %d received; receiver-side span %.3f s; writer span %.3f s)\n", kTrajectories,
              plain->received, plain->recv_s, plain->send_s);
  bool ok = plain->received == kTrajectories;

  // --- The same with the shared-memory transport next to UDP (experiment.shared_memory), same run.
  transport::ExperimentOptions mx = ex;
  mx.domain_id = (ex.domain_id + 2) % 233;
  mx.topic_prefix = ex.topic_prefix + "m";
  mx.shared_memory = true;
  // Measures `o` and prints it against the default run (`as_base`: the default is the other side).
  auto against = [&](const transport::ExperimentOptions& o, const char* tag, const char* what, const char* title, bool as_base) {
    auto f = Measure(o, kTrajectories, tag);
    if (!f.ok()) {
      std::fprintf(stderr, "with %s: %s\n", what, f.status().ToString().c_str());
      return false;
    }
    if (as_base) PrintAgainst(title, what, "UDP (default)", *f, *plain);
    else PrintAgainst(title, "plain", what, *plain, *f);
    std::printf("\n(with %s: %d of %d trajectories received)\n", what, f->received, kTrajectories);
    return f->received == kTrajectories;
  };
  ok = against(mx, "shm", "shared memory",
               "Cost of UDP (the default) against shared memory (experiment.shared_memory: true, 32 MiB segments), same run",
               true) && ok;
  if (!with_security) return ok ? 0 : 1;

  // --- The same with DDS Security, in the same run.
  transport::ExperimentOptions sx = ex;
  sx.domain_id = (ex.domain_id + 1) % 233;
  sx.topic_prefix = ex.topic_prefix + "s";
  sx.security.enabled = true;
  sx.security.keystore = sx.run_dir + "/keystore";
  const std::string cfg = sx.run_dir + "/bench_security.yaml";
  testing::WriteFile(cfg, "experiment: {domain_id: " + std::to_string(sx.domain_id) + ", topic_prefix: " + sx.topic_prefix +
                              ", run_dir: " + sx.run_dir + ", security: {enabled: true, keystore: " + sx.security.keystore +
                              "}}\ndeploy: {actors: 1, workers_per_actor: 1, evaluators: 0}\n");
  testing::ChildProcess ks({std::string(RDAR_SOURCE_DIR) + "/deploy/rdar", "keystore", cfg}, sx.run_dir + "/keystore.log");
  if (ks.Wait(300) != 0) {
    std::fprintf(stderr, "deploy/rdar keystore failed: %s\n", ks.ReadLog().c_str());
    return 1;
  }
  ok = against(sx, "secure", "security",
               "Cost of DDS Security (PKI-DH, Access-Permissions, AES-GCM-GMAC on every submessage and payload), same run",
               false) && ok;
  return ok ? 0 : 1;
}
