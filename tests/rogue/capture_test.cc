// What DDS Security leaves readable on this machine: a weight snapshot carrying a known plaintext
// marker (its model name) goes from a publisher process to a reader process, once without and
// once with security (keystore by deploy/rdar keystore), while tcpdump captures the loopback
// interface (UDP-only QoS, so that the data crosses it) and, in a second pair of runs with the
// default SHM + UDP profile, while the shared-memory segments are scanned. Without security the
// marker is found (the check can fail); with security it is not, and the sample still arrives.
// (Topic names remain visible with security: the permissions document listing them is sent in
// clear during authentication, as the DDS Security specification has it.) Skips when tcpdump is not installed (deploy/setup.sh installs it).
// Also: a secure writer survives readers that leave while it sends (a Fast DDS 2.9.1 abort with
// whole-message RTPS protection, which the governance therefore leaves off).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <thread>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

namespace fs = std::filesystem;

bool FileContains(const std::string& path, const std::string& needle) {
  std::ifstream f(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  return bytes.find(needle) != std::string::npos;
}

// Whether any Fast DDS shared-memory file holds `needle` now.
bool ShmContains(const std::string& needle) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("/dev/shm", ec)) {
    if (e.path().filename().string().rfind("fastrtps_", 0) == 0 && FileContains(e.path().string(), needle)) return true;
  }
  return false;
}

// Sends one UDP datagram holding `text` to the discard port on loopback. Captured after every
// packet sent before it, it tells when a capture has caught up (no waiting by the clock).
void SendCanary(const std::string& text) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(9);
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::sendto(fd, text.data(), text.size(), 0, reinterpret_cast<const sockaddr*>(&to), sizeof to);
  ::close(fd);
}

struct CaptureSetup {
  transport::ExperimentOptions ex;
  std::string keystore;
  size_t publisher_segments = 0;  // SHM segments the last exchange's publisher mapped while it held its samples
  CaptureSetup() : ex(testing::LoopbackExperiment("capture")) {
    keystore = ex.run_dir + "/keystore";
    const std::string cfg = ex.run_dir + "/capture.yaml";
    testing::WriteFile(cfg, "experiment: {domain_id: " + std::to_string(ex.domain_id) + ", topic_prefix: " + ex.topic_prefix +
                                ", run_dir: " + ex.run_dir + ", security: {enabled: true, keystore: " + keystore +
                                "}}\ndeploy: {actors: 1, workers_per_actor: 0, evaluators: 0}\n");
    testing::ChildProcess ks({std::string(RDAR_SOURCE_DIR) + "/deploy/rdar", "keystore", cfg}, ex.run_dir + "/keystore.log");
    EXPECT_EQ(ks.Wait(240), 0) << ks.ReadLog();
  }
  // One publisher → reader exchange of 3 snapshots named `marker`; returns the reader's log.
  // `during` runs while the publisher holds its samples. Without `shared_memory` (the default
  // transport) every byte goes through loopback UDP.
  std::string Exchange(bool secure, bool shared_memory, const std::string& tag, const std::string& marker,
                       const std::function<void()>& during) {
    std::vector<std::string> common = {"--domain=" + std::to_string(ex.domain_id), "--prefix=" + ex.topic_prefix};
    if (shared_memory) common.push_back("--shared-memory");
    auto peer = [&](std::vector<std::string> a, const std::string& enclave) {
      a.insert(a.begin(), testing::BinaryPath("rdar_dds_peer"));
      a.insert(a.end(), common.begin(), common.end());
      if (secure) {
        a.push_back("--keystore=" + keystore);
        a.push_back("--enclave=" + ex.topic_prefix + "/local/" + enclave);
      }
      return a;
    };
    testing::ChildProcess reader(peer({"--mode=sink-weights", "--count=1", "--timeout-s=40"}, "actor/0"),
                                 ex.run_dir + "/reader_" + tag + ".log");
    testing::ChildProcess pub(peer({"--mode=publish-weights", "--count=3", "--params=4000", "--readers=1", "--timeout-s=40",
                                    "--hold-s=4", "--model-name=" + marker},
                                   "param_server/0"),
                              ex.run_dir + "/pub_" + tag + ".log");
    testing::WaitFor([&] { return pub.ReadLog().find("published") != std::string::npos || !pub.Running(); }, 45);
    // The reader has the sample before `during` looks for it (the publisher keeps its samples,
    // and so its segments, for --hold-s after publishing).
    reader.Wait(45);
    publisher_segments = pub.Running() ? testing::ShmSegmentsMappedBy(pub.pid()).size() : 0;
    EXPECT_TRUE(pub.Running()) << tag << ": the publisher left before the reader had its sample: " << pub.ReadLog();
    during();
    pub.Stop(SIGTERM, 10);
    return reader.ReadLog();
  }
};

TEST(SecurityCapture, LoopbackAndSharedMemoryCarryNoPlaintextWithSecurity) {
  if (!fs::exists("/usr/bin/tcpdump") && !fs::exists("/usr/sbin/tcpdump")) GTEST_SKIP() << "tcpdump is not installed";
  const std::string tcpdump = fs::exists("/usr/bin/tcpdump") ? "/usr/bin/tcpdump" : "/usr/sbin/tcpdump";
  CaptureSetup s;
  const std::string topic = "rdar/" + s.ex.topic_prefix + "/weights";
  for (bool secure : {false, true}) {
    const std::string tag = secure ? "secure" : "plain";
    const std::string marker = "PLAINTEXT_MARKER_" + tag + "_" + std::to_string(getpid());
    const std::string pcap = s.ex.run_dir + "/" + tag + ".pcap";
    // Only this experiment's DDS ports (RTPS: 7400 + 250 × domain, 250 ports per domain) and the
    // canary's: the parallel test suite's other DDS traffic on loopback once made a 4.6 GB capture
    // in two minutes, which the canary polling then re-read until the test timed out.
    const int base_port = 7400 + 250 * s.ex.domain_id;
    const std::string filter = fmt::format("udp and (portrange {}-{} or port 9)", base_port, base_port + 249);
    testing::ChildProcess dump({tcpdump, "-i", "lo", "-U", "-n", "-s", "0", "-w", pcap, filter}, s.ex.run_dir + "/tcpdump_" + tag + ".log");
    const bool listening = testing::WaitFor(
        [&] { return testing::ReadFile(dump.log_path()).find("listening on") != std::string::npos || !dump.Running(); }, 10);
    if (!listening || !dump.Running()) GTEST_SKIP() << "tcpdump cannot capture here: " << dump.ReadLog();
    const std::string log = s.Exchange(secure, false, tag + "_udp", marker, [] {});
    EXPECT_EQ(s.publisher_segments, 0u) << tag << ": the default transport mapped SHM segments";
    // Every packet of the exchange is in the file once the canary sent after it is.
    const std::string canary = "CAPTURE_CANARY_" + tag + "_" + std::to_string(getpid());
    const bool caught_up = testing::WaitFor([&] {
      SendCanary(canary);
      return FileContains(pcap, canary);
    }, 20);
    EXPECT_TRUE(caught_up) << tag << ": the capture never showed the canary datagram";
    dump.Stop(SIGINT, 10);
    EXPECT_NE(log.find(" ok 1 "), std::string::npos) << tag << ": " << log;
    const auto bytes = fs::file_size(pcap);
    EXPECT_GT(bytes, 20000u) << tag << ": the capture holds too little to tell";
    EXPECT_EQ(FileContains(pcap, marker), !secure) << tag << ": sample data in the loopback capture (" << bytes << " bytes)";
    // Topic names stay readable with security: the signed permissions document, which lists them,
    // travels in clear in the authentication handshake (DDS Security specification). Sample data
    // and discovery data do not.
    if (!secure) {
      EXPECT_TRUE(FileContains(pcap, topic)) << "topic name '" << topic << "' not in the plain capture";
    }
    std::printf("%s: loopback capture %zu bytes, data marker %s, topic name %s\n", tag.c_str(), static_cast<size_t>(bytes),
                FileContains(pcap, marker) ? "FOUND" : "absent", FileContains(pcap, topic) ? "FOUND" : "absent");
    // The same over shared memory (experiment.shared_memory): the segments hold ciphertext only.
    const std::string shm_marker = marker + "_shm";
    bool in_shm = false;
    const std::string shm_log = s.Exchange(secure, true, tag + "_shm", shm_marker, [&] { in_shm = ShmContains(shm_marker); });
    EXPECT_NE(shm_log.find(" ok 1 "), std::string::npos) << tag << " (SHM): " << shm_log;
    EXPECT_GT(s.publisher_segments, 0u) << tag << ": the publisher of the shared-memory exchange mapped no SHM segment";
    // Plain: the marker is usually still in the writer's segment when scanned (not asserted: the
    // segment may already be released); secure: never.
    if (secure) {
      EXPECT_FALSE(in_shm) << "sample data readable in /dev/shm with security";
    }
    std::printf("%s: shared-memory segments, data marker %s\n", tag.c_str(), in_shm ? "FOUND" : "absent");
  }
}

// A secure writer must survive readers that leave while it sends: the parameter server streams
// 8 MiB snapshots while actors come and go (restarts, chaos, stop). With whole-message RTPS
// protection, Fast DDS 2.9.1 aborted the writer (assertion in SecurityManager::encode_rtps_message)
// in 2 of 8 transport_bench runs when a sink left mid-send; the governance deploy/rdar writes
// protects submessages and payloads instead. Here readers join, take two snapshots and leave,
// one after another, while the writer keeps publishing.
TEST(SecurityCapture, SecureWriterSurvivesReadersLeavingMidSend) {
  CaptureSetup s;
  auto peer = [&](std::vector<std::string> a, const std::string& enclave) {
    a.insert(a.begin(), testing::BinaryPath("rdar_dds_peer"));
    // Over shared memory, as measured when the abort was found (old governance: 5 of 8 runs failed):
    // the readers leave cleanly, so no SHM port is left locked (transport_kill_test), and 8 MiB
    // every 30 ms to a secure reader over UDP costs this 2-core machine 2-3 times as long.
    for (const std::string& x : {"--domain=" + std::to_string(s.ex.domain_id), "--prefix=" + s.ex.topic_prefix,
                                 "--keystore=" + s.keystore, "--enclave=" + s.ex.topic_prefix + "/local/" + enclave,
                                 std::string("--shared-memory")})
      a.push_back(x);
    return a;
  };
  constexpr int kReaders = 16;
  testing::ChildProcess pub(peer({"--mode=publish-weights", "--count=100000", "--params=2097152", "--period-ms=30", "--readers=0",
                                  "--hold-s=0"},
                                 "param_server/0"),
                            s.ex.run_dir + "/leave_pub.log");
  int served = 0;
  for (int i = 0; i < kReaders && pub.Running(); ++i) {
    testing::ChildProcess reader(peer({"--mode=sink-weights", "--count=2", "--timeout-s=60"}, "actor/0"),
                                 s.ex.run_dir + "/leave_reader" + std::to_string(i) + ".log");
    const int code = reader.Wait(70);
    const std::string log = reader.ReadLog();
    EXPECT_EQ(code, 0) << "reader " << i << ": " << log;
    size_t at = 0;
    int ok = 0;
    while ((at = log.find(" ok 1 ", at)) != std::string::npos) ++ok, ++at;
    EXPECT_GE(ok, 2) << "reader " << i << " got " << ok << " verified snapshots: " << log;
    served += ok >= 2;
  }
  const bool alive = pub.Running();
  EXPECT_TRUE(alive) << "the secure writer died while readers left: " << pub.ReadLog();
  EXPECT_EQ(served, kReaders);
  EXPECT_EQ(pub.Stop(SIGTERM, 20), 0) << pub.ReadLog();
  EXPECT_EQ(pub.ReadLog().find("Assertion"), std::string::npos) << pub.ReadLog();
  std::printf("secure writer: %d readers joined, took 2 snapshots of 8 MiB and left; writer %s\n", served,
              alive ? "alive" : "DEAD");
}

}  // namespace
}  // namespace rdar
