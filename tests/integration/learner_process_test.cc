// The learner process and learner.init_weights: it starts from the weights of the file (the first
// snapshot it submits carries exactly them), refuses at once — one line naming the file — a file of
// another architecture or one that does not exist, and a checkpoint in its folder takes precedence
// over the file (a restarted learner never goes back to the warm start).
#include <chrono>
#include <csignal>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "common/core/weights.h"
#include "common/nn/params.h"
#include "common/rl/model.h"
#include "common/rl/unroll_testing.h"
#include "common/testing/testing.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

namespace rdar {
namespace {

// A weight file of `arch` whose parameters are the model's initial ones times `scale` (≠ what the
// learner would initialise itself).
WeightSnapshotData WriteWeights(const std::string& path, const std::string& arch, float scale) {
  auto model = rl::RdarModel::Create(rl::testing::SmallModelOptions(arch), scene::SceneSpec()).value();
  WeightSnapshotData s = nn::ExportSnapshot(model->InitParams());
  for (float& x : s.params) x *= scale;
  s.Seal();
  EXPECT_TRUE(WriteSnapshotFile(path, s).ok());
  return s;
}

TEST(LearnerProcess, StartsFromInitWeightsRefusesBadOnesAndPrefersItsCheckpoint) {
  auto ex = testing::LoopbackExperiment("learnerinit");
  const std::string dir = ex.run_dir;
  const WeightSnapshotData warm = WriteWeights(dir + "/warm.rdarw", "full_scene", 1.5f);
  (void)WriteWeights(dir + "/other_arch.rdarw", "agent_features", 1.0f);
  const WeightSnapshotData second = WriteWeights(dir + "/second.rdarw", "full_scene", 0.5f);
  auto config = [&](const std::string& name, const std::string& init) {
    const std::string path = dir + "/" + name + ".yaml";
    testing::WriteFile(path, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                                 "\n  run_dir: " + dir +
                                 "\nrdar:\n  model: {arch: full_scene, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
                                 "learner:\n  init_weights: " + init + "\n");
    return path;
  };
  auto part = transport::Participant::Create(ex, "test").value();
  auto submitted =
      part->MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeightsSubmit, transport::profiles::kSubmitReader).value();
  // The first snapshot the learner submits (it submits its weights at once on start).
  auto first_submitted = [&](testing::ChildProcess& learner) {
    msg::WeightSnapshot m;
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < end) {
      if (submitted->Wait(0.2) && submitted->Take(&m)) return transport::SnapshotFromMsg(m);
      if (!learner.Running()) break;
    }
    ADD_FAILURE() << "no snapshot submitted: " << learner.ReadLog();
    return WeightSnapshotData{};
  };
  {
    testing::ChildProcess learner({testing::BinaryPath("learner"), "--config=" + config("warm", dir + "/warm.rdarw"), "--log-level=info"},
                                  dir + "/learner_warm.log");
    const WeightSnapshotData got = first_submitted(learner);
    EXPECT_EQ(got.model_name, warm.model_name);
    EXPECT_EQ(got.arch_hash, warm.arch_hash);
    EXPECT_TRUE(got.params == warm.params) << "the learner did not start from learner.init_weights";
    EXPECT_NE(learner.ReadLog().find("starting from the weights in '" + dir + "/warm.rdarw'"), std::string::npos) << learner.ReadLog();
    EXPECT_EQ(learner.Stop(SIGTERM, 30), 0) << learner.ReadLog();  // a clean stop checkpoints (and submits again)
  }
  for (msg::WeightSnapshot m; submitted->Wait(0.5) && submitted->Take(&m);) {
  }
  // Another file now: the checkpoint of the first run wins.
  {
    testing::ChildProcess learner({testing::BinaryPath("learner"), "--config=" + config("second", dir + "/second.rdarw"), "--log-level=info"},
                                  dir + "/learner_second.log");
    const WeightSnapshotData got = first_submitted(learner);
    EXPECT_TRUE(got.params == warm.params) << "a checkpoint must take precedence over learner.init_weights";
    EXPECT_FALSE(got.params == second.params);
    EXPECT_TRUE(testing::WaitFor([&] { return learner.ReadLog().find("resumed from checkpoint") != std::string::npos; }, 30, 0.05))
        << learner.ReadLog();
    EXPECT_EQ(learner.Stop(SIGTERM, 30), 0) << learner.ReadLog();
  }
  std::filesystem::remove_all(dir + "/learner");  // no checkpoint: init_weights is read again
  struct Bad {
    const char* name;
    std::string file;
    const char* must_contain;
  };
  for (const Bad& b : {Bad{"other_arch", dir + "/other_arch.rdarw", "rdar_full_scene"}, Bad{"missing", dir + "/missing.rdarw", "missing.rdarw"}}) {
    testing::ChildProcess learner({testing::BinaryPath("learner"), "--config=" + config(b.name, b.file)}, dir + "/learner_" + b.name + ".log");
    EXPECT_NE(learner.Wait(60), 0) << b.name;
    const std::string log = learner.ReadLog();
    EXPECT_NE(log.find("learner.init_weights '" + b.file + "'"), std::string::npos) << b.name << ": " << log;
    EXPECT_NE(log.find(b.must_contain), std::string::npos) << b.name << ": " << log;
    EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 1) << b.name << " must be one line: " << log;
  }
}

// A learner config of the experiment `ex` (small full-scene model) with `learner_yaml` appended,
// written to <run_dir>/<name>.yaml; returns its path.
std::string SmallLearnerConfig(const transport::ExperimentOptions& ex, const std::string& name, const std::string& learner_yaml = "") {
  const std::string path = ex.run_dir + "/" + name + ".yaml";
  testing::WriteFile(path, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                               "\n  run_dir: " + ex.run_dir +
                               "\nrdar:\n  model: {arch: full_scene, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n" +
                               learner_yaml);
  return path;
}

// A param server that matches only after the learner submitted its first weights (a slow,
// e.g. secure, discovery under load: the learner waits 10 s, then submits to no reader) still
// gets them: the learner submits the version again once a reader matches. Before, the weights
// were lost, actors waited for them, no trajectory came and the learner never made another
// version (rogue_test's secure deployment once sat so for 120 s).
TEST(LearnerProcess, SubmitsItsWeightsAgainWhenTheParamServerMatchesLate) {
  auto ex = testing::LoopbackExperiment("learnerlate");
  const std::string dir = ex.run_dir;
  const std::string config = SmallLearnerConfig(ex, "late");
  testing::ChildProcess learner({testing::BinaryPath("learner"), "--config=" + config, "--log-level=info"}, dir + "/learner.log");
  ASSERT_TRUE(testing::WaitFor([&] { return learner.ReadLog().find("submitted v0") != std::string::npos || !learner.Running(); }, 60))
      << learner.ReadLog();
  ASSERT_TRUE(learner.Running()) << learner.ReadLog();
  auto part = transport::Participant::Create(ex, "test").value();
  auto submitted =
      part->MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeightsSubmit, transport::profiles::kSubmitReader).value();
  msg::WeightSnapshot m;
  bool got = false;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (!got && std::chrono::steady_clock::now() < end) got = submitted->Wait(0.2) && submitted->Take(&m);
  ASSERT_TRUE(got) << "the late param server never got the weights: " << learner.ReadLog();
  EXPECT_EQ(transport::SnapshotFromMsg(m).version, 0u);
  EXPECT_NE(learner.ReadLog().find("submitting it again"), std::string::npos) << learner.ReadLog();
  EXPECT_EQ(learner.Stop(SIGTERM, 30), 0) << learner.ReadLog();
}

// A version that was delivered to the param server's reader yet reached no actor (lost later on
// the way, as in rogue_test's secure deployment under a loaded parallel suite) must not stall
// training: with no trajectory for learner.resubmit_idle_s after a submit, the learner submits the
// same version again, and again after each further quiet period, not more often.
TEST(LearnerProcess, SubmitsItsVersionAgainWhenNoTrajectoryComes) {
  auto ex = testing::LoopbackExperiment("learneridle");
  const std::string dir = ex.run_dir;
  const std::string config = SmallLearnerConfig(ex, "idle", "learner: {resubmit_idle_s: 2}\n");
  auto part = transport::Participant::Create(ex, "test").value();
  auto submitted =
      part->MakeReader<msg::WeightSnapshotPubSubType>(transport::topics::kWeightsSubmit, transport::profiles::kSubmitReader).value();
  testing::ChildProcess learner({testing::BinaryPath("learner"), "--config=" + config, "--log-level=info"}, dir + "/learner.log");
  std::vector<double> at;  // seconds since the first submit
  std::vector<WeightSnapshotData> got;
  const auto t0 = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point first;
  msg::WeightSnapshot m;
  while (got.size() < 3 && std::chrono::steady_clock::now() < t0 + std::chrono::seconds(60) && learner.Running()) {
    if (!submitted->Wait(0.1)) continue;
    while (submitted->Take(&m)) {
      if (got.empty()) first = std::chrono::steady_clock::now();
      at.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - first).count());
      got.push_back(transport::SnapshotFromMsg(m));
    }
  }
  ASSERT_GE(got.size(), 3u) << learner.ReadLog();
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(got[i].version, 0u) << i;
    EXPECT_EQ(got[i].checksum, got[0].checksum) << i << ": a repeat carries the same weights";
    EXPECT_EQ(got[i].producer, got[0].producer) << i;
  }
  // Once per quiet period of 2 s (the first may come up to one loop later), not more often.
  EXPECT_GE(at[1], 1.8) << learner.ReadLog();
  EXPECT_GE(at[2] - at[1], 1.8) << learner.ReadLog();
  EXPECT_LE(at[2], 12.0) << learner.ReadLog();
  EXPECT_NE(learner.ReadLog().find("no trajectory for 2 s since v0 was submitted: submitting it again"), std::string::npos)
      << learner.ReadLog();
  EXPECT_EQ(learner.Stop(SIGTERM, 30), 0) << learner.ReadLog();
}

}  // namespace
}  // namespace rdar
