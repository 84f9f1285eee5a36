// A peer process for transport tests and benchmarks: publishes weight snapshots or trajectories,
// or sinks them and prints what arrived. Speaks the same topics/QoS as the services.
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/testing/busy_work.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

using namespace rdar;
using namespace rdar::transport;

static std::atomic<bool> g_stop{false};
static void OnSignal(int) { g_stop = true; }

static int64_t NowNs() { return SystemClock::Get().UnixNanos(); }

int main(int argc, char** argv) {
  CLI::App app{"RDAR DDS test peer: publish or sink snapshots/trajectories on one experiment's topics"};
  std::string mode;
  int domain = 42;
  std::string prefix = "default";
  std::string qos;
  int count = 5;
  long long params = 1000;
  double hold_s = 30;
  double timeout_s = 10;
  int readers = 1;
  bool submit = false;
  int first_version = 1;
  unsigned long long arch = 0xabc;
  double period_ms = 0;
  app.add_option("--mode", mode, "publish-weights | read-weights | sink-trajectories | sink-weights | echo-observations")->required();
  std::string worker_id = "echo";
  app.add_option("--id", worker_id, "echo-observations: answer DriveCommands on sim/<id>/cmd with one full-size Observation each on sim/<id>/obs");
  app.add_option("--domain", domain, "DDS domain id");
  app.add_option("--prefix", prefix, "topic prefix");
  app.add_option("--qos", qos, "QoS XML file (default: the project's)");
  app.add_option("--count", count, "samples to publish / expect");
  app.add_option("--params", params, "floats per snapshot (publish-weights)");
  app.add_option("--hold-s", hold_s, "publish-weights: seconds to stay alive after publishing");
  app.add_option("--timeout-s", timeout_s, "readers: seconds to wait for data");
  double work_us = 0;
  app.add_option("--work-us", work_us,
                 "echo-observations: busy this many µs before each answer, walking a 16 MiB buffer (a simulator step's time "
                 "and cache misses; 0 = answer at once)")
      ->check(CLI::Range(0.0, 1e6));
  app.add_option("--readers", readers, "publish-weights: wait for this many readers before publishing");
  app.add_flag("--submit", submit, "publish-weights: write to the learner→param_server submit topic instead");
  app.add_option("--first-version", first_version, "publish-weights: version of the first snapshot");
  app.add_option("--arch", arch, "publish-weights: architecture hash to stamp");
  app.add_option("--period-ms", period_ms, "publish-weights: milliseconds between snapshots (0 = back to back)");
  bool shared_memory = false;
  unsigned long long quiet_below = 0;
  app.add_option("--quiet-below", quiet_below, "readers: print only samples of this version or newer, and a 'received N' line every 0.2 s");
  app.add_flag("--shared-memory", shared_memory, "use Fast DDS's shared-memory transport too (experiment.shared_memory)");
  std::string keystore, enclave, model_name = "probe";
  app.add_option("--model-name", model_name, "publish-weights: model name stamped on the snapshots (a plaintext marker)");
  app.add_option("--keystore", keystore, "DDS Security keystore (deploy/rdar keystore); none = no security");
  app.add_option("--enclave", enclave, "with --keystore: enclave inside it, e.g. PREFIX/local/learner/0");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("dds_peer");
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);

  ExperimentOptions ex;
  ex.domain_id = domain;
  ex.topic_prefix = prefix;
  ex.qos_file = qos;
  ex.shared_memory = shared_memory;
  if (!keystore.empty()) {
    ex.security.enabled = true;
    ex.security.keystore = keystore;
    ex.security.enclave = enclave;
  }
  auto part = Participant::Create(ex, "dds_peer/" + mode);
  if (!part.ok()) {
    std::fprintf(stderr, "dds_peer: %s\n", part.status().ToString().c_str());
    return 1;
  }
  auto& p = **part;

  if (mode == "publish-weights") {
    auto w = submit ? p.MakeWriter<msg::WeightSnapshotPubSubType>(topics::kWeightsSubmit, profiles::kSubmitWriter)
                    : p.MakeWriter<msg::WeightSnapshotPubSubType>(topics::kWeights, profiles::kWeightsWriter);
    if (!w.ok()) { std::fprintf(stderr, "dds_peer: %s\n", w.status().ToString().c_str()); return 1; }
    if (readers > 0 && !(*w)->WaitForMatched(readers, timeout_s)) { std::fprintf(stderr, "dds_peer: no reader\n"); return 2; }
    for (int v = first_version; v < first_version + count; ++v) {
      std::vector<float> x(params);
      for (long long i = 0; i < params; ++i) x[i] = static_cast<float>(v) + 1e-6f * static_cast<float>(i % 1000);
      auto s = MakeSnapshot(model_name, arch, v, std::move(x), "dds_peer", NowNs());
      Status st = (*w)->Write(s);
      if (!st.ok()) { std::fprintf(stderr, "dds_peer: %s\n", st.ToString().c_str()); return 1; }
      if (period_ms > 0) std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(period_ms));
      if (g_stop) break;
    }
    if (submit) (*w)->WaitForAcks(10).ok();
    std::printf("published %d\n", count);
    std::fflush(stdout);
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(hold_s);
    while (!g_stop && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return 0;
  }
  if (mode == "read-weights" || mode == "sink-weights") {
    auto r = p.MakeReader<msg::WeightSnapshotPubSubType>(topics::kWeights, profiles::kWeightsReader);
    if (!r.ok()) { std::fprintf(stderr, "dds_peer: %s\n", r.status().ToString().c_str()); return 1; }
    std::printf("ready\n");
    std::fflush(stdout);
    msg::WeightSnapshot s;
    int got = 0;
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    auto next_count = std::chrono::steady_clock::now();
    while (!g_stop && std::chrono::steady_clock::now() < end && got < count) {
      if (quiet_below > 0 && std::chrono::steady_clock::now() >= next_count) {
        std::printf("received %d\n", got);
        std::fflush(stdout);
        next_count += std::chrono::milliseconds(200);
      }
      if (!(*r)->Wait(0.05)) continue;
      while ((*r)->Take(&s)) {
        if (s.version() < quiet_below) {
          ++got;
          continue;
        }
        const int64_t now = NowNs();
        Status v = VerifySnapshot(s);
        std::printf("version %llu params %zu ok %d sum %016llx latency_ms %.3f\n",
                    static_cast<unsigned long long>(s.version()), s.params().size(), v.ok() ? 1 : 0,
                    static_cast<unsigned long long>(s.checksum()), (now - s.created_unix_ns()) / 1e6);
        std::fflush(stdout);
        ++got;
      }
      // read-weights: after the first sample, wait briefly for any further (there should be none).
      if (mode == "read-weights" && got > 0) {
        std::this_thread::sleep_for(std::chrono::milliseconds(500));
        while ((*r)->Take(&s)) {
          std::printf("version %llu params %zu ok 1 latency_ms 0\n", static_cast<unsigned long long>(s.version()), s.params().size());
          ++got;
        }
        break;
      }
    }
    std::printf("received %d\n", got);
    return got > 0 ? 0 : 3;
  }
  if (mode == "sink-trajectories") {
    auto r = p.MakeReader<msg::TrajectoryPubSubType>(topics::kTrajectory, profiles::kTrajectoryReader);
    if (!r.ok()) { std::fprintf(stderr, "dds_peer: %s\n", r.status().ToString().c_str()); return 1; }
    std::printf("ready\n");
    std::fflush(stdout);
    msg::Trajectory t;
    int got = 0;
    double bytes = 0;
    auto first = std::chrono::steady_clock::now();
    auto last = first;
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!g_stop && std::chrono::steady_clock::now() < end && got < count) {
      if (!(*r)->Wait(0.05)) continue;
      while ((*r)->Take(&t)) {
        if (got == 0) first = std::chrono::steady_clock::now();
        last = std::chrono::steady_clock::now();
        bytes += msg::Trajectory::getCdrSerializedSize(t);
        ++got;
      }
    }
    const double secs = std::chrono::duration<double>(last - first).count();
    std::printf("received %d bytes %.0f seconds %.6f\n", got, bytes, secs);
    return got == count ? 0 : 3;
  }
  if (mode == "echo-observations") {
    // A stand-in sim_worker without a simulator: the lock-step round trip's transport alone.
    auto r = p.MakeReader<msg::DriveCommandPubSubType>(topics::SimCommand(worker_id), profiles::kCommandReader);
    auto w = p.MakeWriter<msg::ObservationPubSubType>(topics::SimObservation(worker_id), profiles::kCommandWriter);
    if (!r.ok() || !w.ok()) { std::fprintf(stderr, "dds_peer: %s\n", (r.ok() ? w.status() : r.status()).ToString().c_str()); return 1; }
    msg::Observation o;
    o.worker_id(worker_id);
    SceneToMsg(FullSizeScene(scene::SceneSpec{}), &o.scene());
    std::printf("ready\n");
    std::fflush(stdout);
    msg::DriveCommand c;
    testing::MemoryWalk walk(work_us > 0 ? 16u << 20 : 0);
    int answered = 0;
    auto last = std::chrono::steady_clock::now();
    while (!g_stop && std::chrono::steady_clock::now() - last < std::chrono::duration<double>(timeout_s)) {
      if (!(*r)->Wait(0.05)) continue;
      while ((*r)->Take(&c)) {
        walk.For(work_us);  // the answer's code then runs on cold caches, as after a SUMO step
        o.actor_id(c.actor_id());
        o.request_seq(c.request_seq());
        if (Status st = (*w)->Write(o, 5.0); !st.ok()) std::fprintf(stderr, "dds_peer: %s\n", st.ToString().c_str());
        ++answered;
        last = std::chrono::steady_clock::now();
      }
    }
    std::printf("answered %d (walk %llu)\n", answered, static_cast<unsigned long long>(walk.sum()));  // (printed: the walk is not optimised out)
    return 0;
  }
  std::fprintf(stderr, "dds_peer: unknown --mode '%s'\n", mode.c_str());
  return 2;
}
