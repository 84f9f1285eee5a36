// The parameter server as a process: config errors, late joiners, restart from checkpoints,
// corrupted checkpoints, rejected snapshots, clean shutdown without leaked SHM segments.
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <regex>
#include <thread>

#include <gtest/gtest.h>

#include "common/testing/testing.h"

namespace rdar {
namespace {

namespace fs = std::filesystem;
using testing::BinaryPath;
using testing::ChildProcess;

struct Exp {
  transport::ExperimentOptions ex = testing::LoopbackExperiment("pserver");
  std::string dir = ex.run_dir;
  std::string config = dir + "/exp.yaml";
  std::string ckpt = dir + "/ckpt";
  Exp() {
    testing::WriteFile(config, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " +
                                   ex.topic_prefix + "\n  run_dir: " + dir + "\nparam_server:\n  checkpoint_dir: " + ckpt +
                                   "\n  keep_checkpoints: 10\n  report_period_s: 0.2\n");
  }
  std::vector<std::string> peer(const std::vector<std::string>& extra) const {
    std::vector<std::string> a = {BinaryPath("rdar_dds_peer"), "--domain=" + std::to_string(ex.domain_id),
                                  "--prefix=" + ex.topic_prefix};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
};

// Runs a late reader; returns its output ("version V params N ok 1 sum S ...").
std::string ReadLatest(const Exp& e, const std::string& tag) {
  ChildProcess r(e.peer({"--mode=read-weights", "--count=10", "--timeout-s=15"}), e.dir + "/read_" + tag + ".log");
  EXPECT_EQ(r.Wait(30), 0) << r.ReadLog();
  return r.ReadLog();
}

std::vector<std::string> Versions(const std::string& log) {
  std::vector<std::string> v;
  std::regex re("version (\\d+) params \\d+ ok 1 sum ([0-9a-f]+)");
  for (std::sregex_iterator it(log.begin(), log.end(), re), end; it != end; ++it) v.push_back((*it)[1].str() + ":" + (*it)[2].str());
  return v;
}

std::string CkptPath(const Exp& e, int v) {
  char name[64];
  std::snprintf(name, sizeof(name), "probe-v%012d.rdarw", v);
  return e.ckpt + "/" + name;
}

TEST(ParamServerProcess, ServesLatestRestoresAndRefusesCorruption) {
  Exp e;
  const auto shm_before = testing::ShmFiles();
  std::string v5;
  {
    ChildProcess ps({BinaryPath("param_server"), "--log-level=info", "--config=" + e.config}, e.dir + "/ps1.log");
    ChildProcess sub(e.peer({"--mode=publish-weights", "--submit", "--count=5", "--params=100000", "--readers=1",
                             "--hold-s=0"}),
                     e.dir + "/submit.log");
    EXPECT_EQ(sub.Wait(30), 0) << sub.ReadLog() << ps.ReadLog();
    ASSERT_TRUE(testing::WaitFor([&] { return fs::exists(CkptPath(e, 5)); }, 10)) << ps.ReadLog();
    auto got = Versions(ReadLatest(e, "a"));
    ASSERT_EQ(got.size(), 1u) << ps.ReadLog();
    EXPECT_EQ(got[0].substr(0, 2), "5:");
    v5 = got[0];
    // A snapshot of another architecture is rejected and counted; v5 stays the latest.
    ChildProcess bad(e.peer({"--mode=publish-weights", "--submit", "--count=1", "--first-version=6", "--arch=999",
                             "--params=100", "--readers=1", "--hold-s=0"}),
                     e.dir + "/bad.log");
    EXPECT_EQ(bad.Wait(30), 0) << bad.ReadLog();
    ASSERT_TRUE(testing::WaitFor([&] { return ps.ReadLog().find("rejected: Mismatch") != std::string::npos; }, 10)) << ps.ReadLog();
    EXPECT_FALSE(fs::exists(CkptPath(e, 6)));
    EXPECT_EQ(ps.Stop(SIGTERM, 15), 0) << ps.ReadLog();
    EXPECT_NE(ps.ReadLog().find("stopped cleanly"), std::string::npos) << ps.ReadLog();
  }
  EXPECT_TRUE(testing::LeakedShmFiles(shm_before).empty());

  // Restarted from its checkpoint folder: same latest version and bytes.
  {
    ChildProcess ps({BinaryPath("param_server"), "--log-level=info", "--config=" + e.config}, e.dir + "/ps2.log");
    auto got = Versions(ReadLatest(e, "b"));
    ASSERT_EQ(got.size(), 1u) << ps.ReadLog();
    EXPECT_EQ(got[0], v5);
    // Its producer submits v5 again (a learner resending a version that no actor got): a repeat,
    // served again, not refused, not a new checkpoint.
    const auto files_before = std::distance(fs::directory_iterator(e.ckpt), fs::directory_iterator());
    ChildProcess again(e.peer({"--mode=publish-weights", "--submit", "--count=1", "--first-version=5", "--params=100000",
                               "--readers=1", "--hold-s=0"}),
                       e.dir + "/again.log");
    EXPECT_EQ(again.Wait(30), 0) << again.ReadLog();
    ASSERT_TRUE(testing::WaitFor([&] { return ps.ReadLog().find("submitted again by 'dds_peer': serving it again") != std::string::npos; }, 10))
        << ps.ReadLog();
    const std::string log = ps.ReadLog();
    size_t served = 0;
    for (size_t at = log.find("serving 'probe' v5"); at != std::string::npos; at = log.find("serving 'probe' v5", at + 1)) ++served;
    EXPECT_EQ(served, 2u) << log;  // restored, then the repeat
    EXPECT_EQ(log.find("rejected"), std::string::npos) << log;
    EXPECT_EQ(std::distance(fs::directory_iterator(e.ckpt), fs::directory_iterator()), files_before);
    EXPECT_EQ(Versions(ReadLatest(e, "b2")), std::vector<std::string>{v5});
    EXPECT_EQ(ps.Stop(SIGTERM, 15), 0);
  }

  // The newest checkpoint corrupted: refused with a clear error, the previous one served.
  {
    std::fstream f(CkptPath(e, 5), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(1000);
    f.put('\x55');
  }
  {
    ChildProcess ps({BinaryPath("param_server"), "--log-level=info", "--config=" + e.config}, e.dir + "/ps3.log");
    auto got = Versions(ReadLatest(e, "c"));
    ASSERT_EQ(got.size(), 1u) << ps.ReadLog();
    EXPECT_EQ(got[0].substr(0, 2), "4:");
    const std::string log = ps.ReadLog();
    EXPECT_NE(log.find("refused checkpoint '" + CkptPath(e, 5) + "'"), std::string::npos) << log;
    EXPECT_NE(log.find("checksum"), std::string::npos) << log;
    EXPECT_EQ(ps.Stop(SIGTERM, 15), 0);
  }
}

struct BadConfig {
  const char* name;
  const char* yaml;
  const char* must_contain;
};

TEST(ParamServerProcess, ConfigErrorsAreOneLineAndNonZero) {
  Exp e;
  const BadConfig cases[] = {
      {"unknown_key", "param_server:\n  keep_checkponts: 3\n", "param_server.keep_checkponts': unknown key"},
      {"wrong_type", "param_server:\n  keep_checkpoints: many\n", "expected an integer, got 'many'"},
      {"out_of_range", "param_server:\n  keep_checkpoints: 0\n", "param_server.keep_checkpoints' = 0: expected a value in [1, 10000]"},
      {"bad_domain", "experiment:\n  domain_id: 500\n", "experiment.domain_id' = 500"},
      {"unknown_section", "paramserver:\n  x: 1\n", "key 'paramserver': unknown key"},
      {"bad_yaml", "param_server: [1, 2\n", "YAML syntax error at line"},
  };
  for (const auto& c : cases) {
    const std::string path = e.dir + "/" + c.name + ".yaml";
    testing::WriteFile(path, c.yaml);
    ChildProcess ps({BinaryPath("param_server"), "--config=" + path}, e.dir + "/" + c.name + ".log");
    const int code = ps.Wait(20);
    const std::string log = ps.ReadLog();
    EXPECT_NE(code, 0) << c.name;
    EXPECT_NE(log.find(c.must_contain), std::string::npos) << c.name << ": " << log;
    EXPECT_NE(log.find(path), std::string::npos) << c.name << " must name the file: " << log;
    EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 1) << c.name << ": " << log;
  }
  ChildProcess missing({BinaryPath("param_server"), "--config=" + e.dir + "/nope.yaml"}, e.dir + "/missing.log");
  EXPECT_NE(missing.Wait(20), 0);
  EXPECT_NE(missing.ReadLog().find("nope.yaml"), std::string::npos) << missing.ReadLog();
  ChildProcess help({BinaryPath("param_server"), "--help"}, e.dir + "/help.log");
  EXPECT_EQ(help.Wait(20), 0);
  EXPECT_NE(help.ReadLog().find("--config"), std::string::npos);
}

}  // namespace
}  // namespace rdar
