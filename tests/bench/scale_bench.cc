// Scale benchmark (docs/scale_plan.md): what one parameter server and one learner cost as
// readers are added, measured on this machine in one run. For 2, 8, 16 and 32 reader participants
// (rdar_dds_peer processes on loopback) it measures the discovery traffic until every reader
// matched the snapshot writer, the steady background traffic (participant announcements,
// heartbeats, acknowledgements) afterwards, and the time to deliver one WeightSnapshot to all of
// them; and the trajectories/s one learner core trains on (default model, the learner's default
// batch). Everything runs inside a network namespace of its own (unshare(CLONE_NEWNET)), so the
// loopback counters of /proc/net/dev count this benchmark's packets and nothing else, over a
// UDP-only copy of the experiment's QoS profiles (what crosses machines; SHM is one host only).
// A last row repeats N = 32 with every participant a client of a Fast DDS discovery server.
// Ratios are against the N = 2 row of the same run. Needs root (for the namespace).
// Usage: scale_bench [--params FLOATS] [--snapshots N] [--idle-s S]
#include <net/if.h>
#include <sched.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <memory>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>
#include <vector>

#include "common/core/clock.h"
#include "common/rl/learner.h"
#include "common/rl/unroll_testing.h"
#include "common/testing/testing.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

using namespace rdar;
using Clk = std::chrono::steady_clock;

namespace {

double Since(Clk::time_point a) { return std::chrono::duration<double>(Clk::now() - a).count(); }

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

struct LoCounters {
  double bytes = 0, packets = 0;
};
// Received bytes/packets of "lo" (in a private namespace every packet sent is received once).
LoCounters ReadLo() {
  std::ifstream f("/proc/net/dev");
  std::string line;
  LoCounters c;
  while (std::getline(f, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string name = line.substr(0, colon);
    name.erase(0, name.find_first_not_of(' '));
    if (name != "lo") continue;
    std::istringstream in(line.substr(colon + 1));
    in >> c.bytes >> c.packets;
  }
  return c;
}

// Own network namespace with loopback up: nothing else's traffic is counted, nothing leaves.
bool EnterPrivateNetwork(std::string* why) {
  if (unshare(CLONE_NEWNET) != 0) {
    *why = std::string("unshare(CLONE_NEWNET): ") + std::strerror(errno) + " (run as root)";
    return false;
  }
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, "lo", IFNAMSIZ - 1);
  const bool ok = fd >= 0 && ioctl(fd, SIOCGIFFLAGS, &ifr) == 0 && (ifr.ifr_flags |= IFF_UP | IFF_RUNNING, ioctl(fd, SIOCSIFFLAGS, &ifr) == 0);
  if (fd >= 0) close(fd);
  if (!ok) *why = "cannot bring up lo in the new namespace";
  return ok;
}

// configs/qos/rdar_qos.xml without its SHM transport: every byte goes over UDP loopback.
std::string UdpOnlyQos(const std::string& dir) {
  std::string xml = testing::ReadFile(std::string(RDAR_SOURCE_DIR) + "/configs/qos/rdar_qos.xml");
  const std::string shm = "<transport_id>rdar_shm</transport_id>";
  const auto use = xml.find(shm, xml.find("<userTransports>"));
  if (use != std::string::npos) xml.erase(use, shm.size());
  const std::string path = dir + "/rdar_qos_udp_only.xml";
  testing::WriteFile(path, xml);
  return path;
}

struct Row {
  int readers = 0;
  bool discovery_server = false;
  double match_s = 0, discovery_kb = 0, discovery_packets = 0;
  double idle_bps = 0, idle_pps = 0;
  double fanout_ms = 0, fanout_max_ms = 0;
  bool ok = false;
};

}  // namespace

int main(int argc, char** argv) {
  long long params = 2'000'000;  // 8 MB of floats: a mid-size policy
  int snapshots = 5;
  double idle_s = 4;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--params")) params = std::atoll(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--snapshots")) snapshots = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--idle-s")) idle_s = std::atof(argv[i + 1]);
    else {
      std::fprintf(stderr, "usage: scale_bench [--params FLOATS] [--snapshots N] [--idle-s S]\n");
      return 2;
    }
  }
  if (argc > 1 && (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h"))) {
    std::printf("usage: scale_bench [--params FLOATS] [--snapshots N] [--idle-s S]\n");
    return 0;
  }
  std::string why;
  if (!EnterPrivateNetwork(&why)) {
    std::fprintf(stderr, "scale_bench: %s\n", why.c_str());
    return 1;
  }
  transport::ExperimentOptions ex = testing::LoopbackExperiment("scale");
  ex.qos_file = UdpOnlyQos(ex.run_dir);
  std::vector<Row> rows;
  // Simple discovery (every participant announces itself to every other) at 2..32 readers, then 32
  // readers as clients of a Fast DDS discovery server (ROS_DISCOVERY_SERVER, honoured by Fast DDS
  // for participants whose profile uses simple discovery): the design for many hosts.
  std::unique_ptr<testing::ChildProcess> server;
  for (int n : {2, 8, 16, 32, -32}) {
    Row row;
    row.readers = std::abs(n);
    row.discovery_server = n < 0;
    if (n < 0) {
      server = std::make_unique<testing::ChildProcess>(
          std::vector<std::string>{"/usr/bin/fast-discovery-server", "-i", "0", "-l", "127.0.0.1", "-p", "11811"},
          ex.run_dir + "/discovery_server.log");
      setenv("ROS_DISCOVERY_SERVER", "127.0.0.1:11811", 1);
      std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the server binds before clients announce
    }
    n = row.readers;
    // A domain of its own per row: nothing left of the previous row is discovered.
    ex.domain_id = (ex.domain_id + 1) % 233;
    const LoCounters c0 = ReadLo();
    const auto t0 = Clk::now();
    auto part = transport::Participant::Create(ex, "scale_bench");
    if (!part.ok()) {
      std::fprintf(stderr, "%s\n", part.status().ToString().c_str());
      return 1;
    }
    auto w = (*part)->MakeWriter<msg::WeightSnapshotPubSubType>(transport::topics::kWeights, transport::profiles::kWeightsWriter);
    if (!w.ok()) return 1;
    std::vector<testing::ChildProcess> readers;
    for (int r = 0; r < n; ++r) {
      readers.emplace_back(std::vector<std::string>{testing::BinaryPath("rdar_dds_peer"), "--mode=sink-weights",
                                                    "--domain=" + std::to_string(ex.domain_id), "--prefix=" + ex.topic_prefix,
                                                    "--qos=" + ex.qos_file, "--count=" + std::to_string(snapshots),
                                                    "--timeout-s=600"},
                           ex.run_dir + "/r" + std::to_string(n) + "_" + std::to_string(r) + ".log");
    }
    if (!(*w)->WaitForMatched(n, 180)) {
      std::fprintf(stderr, "only %d of %d readers matched\n", (*w)->matched(), n);
      return 1;
    }
    row.match_s = Since(t0);
    // Discovery settles shortly after matching (the readers' SEDP with each other's participants).
    std::this_thread::sleep_for(std::chrono::seconds(1));
    const LoCounters c1 = ReadLo();
    row.discovery_kb = (c1.bytes - c0.bytes) / 1e3;
    row.discovery_packets = c1.packets - c0.packets;
    std::this_thread::sleep_for(std::chrono::duration<double>(idle_s));
    const LoCounters c2 = ReadLo();
    row.idle_bps = (c2.bytes - c1.bytes) / idle_s;
    row.idle_pps = (c2.packets - c1.packets) / idle_s;
    // Fan-out: each snapshot's delivery to all readers = the slowest reader's latency.
    std::vector<float> x(params, 0.5f);
    for (int i = 0; i < snapshots; ++i) {
      auto s = transport::MakeSnapshot("scale", 1, 100 + i, x, "scale_bench", SystemClock::Get().UnixNanos());
      if (!(*w)->Write(s, 120).ok()) return 1;
      (void)(*w)->WaitForAcks(120);
    }
    std::vector<double> per(snapshots, 0.0);
    bool all = true;
    for (auto& r : readers) {
      all = r.Wait(120) == 0 && all;
      const std::string log = r.ReadLog();
      std::regex re("version (\\d+) params \\d+ ok 1 sum [0-9a-f]+ latency_ms ([0-9.]+)");
      for (std::sregex_iterator it(log.begin(), log.end(), re), end; it != end; ++it) {
        const int idx = std::stoi((*it)[1]) - 100;
        if (idx >= 0 && idx < snapshots) per[idx] = std::max(per[idx], std::stod((*it)[2]));
      }
    }
    row.ok = all;
    row.fanout_ms = Median(per);
    row.fanout_max_ms = *std::max_element(per.begin(), per.end());
    rows.push_back(row);
    std::fprintf(stderr, "scale_bench: %d readers%s done\n", n, row.discovery_server ? " (discovery server)" : "");
  }
  if (server) server->Stop(SIGINT, 10);

  // One learner core: trajectories/s it trains on (default model and batch; compute-bound).
  rl::ModelOptions mo;
  rl::LearnerOptions lo;
  scene::SceneSpec spec;
  auto L = rl::Learner::Create(lo, mo, spec);
  if (!L.ok()) return 1;
  std::vector<rl::Unroll> pool;
  const int T = 32;
  for (int b = 0; b < lo.batch_size; ++b) {
    rl::testing::RandomUnrollOptions o;
    o.T = T;
    o.k_max = 16;
    o.arch_hash = (*L)->model().arch_hash();
    pool.push_back(rl::testing::MakeRandomUnroll(spec, o, 7 + b));
  }
  std::vector<const rl::Unroll*> batch;
  for (auto& u : pool) batch.push_back(&u);
  (*L)->TrainOn(batch);  // warm-up
  std::vector<double> secs;
  for (int r = 0; r < 3; ++r) secs.push_back((*L)->TrainOn(batch).seconds);
  const double update_s = Median(secs);
  const double params_count = static_cast<double>((*L)->ExportWeights().params.size());

  const Row& b = rows.front();
  const double mb = params * 4.0 / 1e6;
  std::printf("Scale benchmark (one run, own network namespace, UDP loopback only, %d snapshot(s) of %.1f MB)\n", snapshots, mb);
  std::printf("| readers | match s | discovery KB (pkts) | idle KB/s (pkts/s) | idle ratio vs 2 | snapshot to all: median ms (max) | ratio vs 2 | ms per reader | ok |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& r : rows) {
    std::printf("| %d%s | %.2f | %.0f (%.0f) | %.1f (%.0f) | %.2f | %.1f (%.1f) | %.2f | %.2f | %s |\n", r.readers, r.discovery_server ? " via discovery server" : "", r.match_s,
                r.discovery_kb, r.discovery_packets, r.idle_bps / 1e3, r.idle_pps, r.idle_bps / b.idle_bps, r.fanout_ms,
                r.fanout_max_ms, r.fanout_ms / b.fanout_ms, r.fanout_ms / r.readers, r.ok ? "yes" : "NO");
  }
  std::printf("\nOne learner core (default model '%s', %.0f params, batch %d x T %d, %d thread(s)): %.3f s/update = %.1f trajectories/s = %.0f env steps/s\n",
              mo.arch.c_str(), params_count, lo.batch_size, T, lo.threads, update_s, lo.batch_size / update_s,
              lo.batch_size * T / update_s);
  return 0;
}
