// A process SIGKILLed while it writes must not take its reader down with it. Fast DDS 2.9.1's
// shared-memory transport locks the receiving port's inter-process mutex for each message
// (SharedMemGlobal::Port::try_push); a writer killed inside that section leaves the mutex locked
// for good, and the reader then hears nothing over shared memory again: measured, 11 of 25 such
// kill cycles left the reader deaf, and it stayed so (a chaos run's learner stalled for 15 s, a
// sim worker was never claimed again). experiment.shared_memory is therefore off by default.
// This test kills busy writers of one long-lived reader, cycle after cycle, and asks after each
// cycle whether a new writer still reaches the reader.
// RDAR_TRANSPORT_KILL_TEST_SHM=1 runs the same over shared memory (expected to fail).
#include <csignal>
#include <cstdlib>
#include <random>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

// The reader's last "received N" line (0 before the first).
int Received(const std::string& log) {
  const auto at = log.rfind("received ");
  return at == std::string::npos ? 0 : std::atoi(log.c_str() + at + 9);
}

TEST(TransportKill, ReaderStaysReachableWhenWritersAreKilledMidSend) {
  const bool shm = std::getenv("RDAR_TRANSPORT_KILL_TEST_SHM") && std::string(std::getenv("RDAR_TRANSPORT_KILL_TEST_SHM")) == "1";
  auto ex = testing::LoopbackExperiment("transport_kill");
  const std::string peer = testing::BinaryPath("rdar_dds_peer");
  std::vector<std::string> common = {"--domain=" + std::to_string(ex.domain_id), "--prefix=" + ex.topic_prefix};
  if (shm) common.push_back("--shared-memory");
  auto args = [&](std::vector<std::string> a) {
    a.insert(a.begin(), peer);
    a.insert(a.end(), common.begin(), common.end());
    return a;
  };
  testing::ChildProcess reader(args({"--mode=sink-weights", "--count=1000000000", "--timeout-s=100000", "--quiet-below=100000000"}), ex.run_dir + "/reader.log");
  ASSERT_TRUE(testing::WaitFor([&] { return reader.ReadLog().find("ready") != std::string::npos; }, 20)) << reader.ReadLog();
  std::mt19937 rng(12345);
  constexpr int kCycles = 8, kBlasters = 3;
  for (int cycle = 0; cycle < kCycles; ++cycle) {
    const int heard_before = Received(reader.ReadLog());
    // Writers that send as fast as they can: each is inside a send most of the time.
    std::vector<testing::ChildProcess> blasters;
    for (int b = 0; b < kBlasters; ++b) {
      blasters.emplace_back(args({"--mode=publish-weights", "--count=100000000", "--params=10", "--readers=1", "--timeout-s=10",
                                  "--hold-s=0", "--first-version=1"}),
                            ex.run_dir + "/blaster_" + std::to_string(cycle) + "_" + std::to_string(b) + ".log");
    }
    // Killed once the reader has heard a random number of their samples (a random moment of
    // their sending, chosen by events, not by the clock).
    const int kill_after = heard_before + 50 + static_cast<int>(rng() % 2000);
    EXPECT_TRUE(testing::WaitFor([&] { return Received(reader.ReadLog()) > kill_after; }, 15, 0.01))
        << "cycle " << cycle << ": the blasters never reached the reader";
    for (auto& b : blasters) EXPECT_EQ(b.Stop(SIGKILL, 5), 128 + SIGKILL);
    // A new writer must still reach the reader.
    const int version = 100000000 + cycle;
    testing::ChildProcess probe(args({"--mode=publish-weights", "--count=1", "--params=10", "--readers=1", "--timeout-s=15",
                                      "--hold-s=2", "--first-version=" + std::to_string(version)}),
                                ex.run_dir + "/probe_" + std::to_string(cycle) + ".log");
    const std::string mark = "version " + std::to_string(version) + " ";
    const bool heard = testing::WaitFor([&] { return reader.ReadLog().find(mark) != std::string::npos; }, 20);
    probe.Stop(SIGTERM, 10);
    ASSERT_TRUE(heard) << "cycle " << cycle << " (" << (shm ? "shared memory" : "UDP")
                       << "): after " << kBlasters << " writers were SIGKILLed mid-send, a new writer no longer reaches the reader\n"
                       << "probe: " << probe.ReadLog();
  }
  EXPECT_EQ(reader.Stop(SIGTERM, 10), 0) << reader.ReadLog().substr(0, 2000);
}

}  // namespace
}  // namespace rdar
