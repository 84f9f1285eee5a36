// Hot reload: a new snapshot published mid-evaluation is used by the next episode,
// never mid-episode. The test publishes valid weights v1 then v2 on the weights topic (as the
// parameter server would) while an evaluator process runs fake-simulator episodes, and reads the
// version and start/end times the evaluator records with every result.
#include <chrono>
#include <csignal>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "common/core/clock.h"
#include "common/core/json.h"
#include "common/rl/model.h"
#include "common/testing/testing.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

namespace rdar {
namespace {

struct Rec {
  uint64_t version;
  int64_t start, end;
  std::string method;
};

std::vector<Rec> ReadRecords(const std::string& path) {
  std::vector<Rec> out;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    const Json j = ParseJson(line);
    if (j.is_discarded()) continue;  // a line being written
    const std::string method = j.value("method", "");
    if (method.empty() || method == "log") continue;
    out.push_back({j.value("version", uint64_t{0}), j.value("start_unix_ns", int64_t{0}), j.value("end_unix_ns", int64_t{0}), method});
  }
  return out;
}

TEST(EvaluatorHotReload, NewSnapshotIsUsedFromTheNextEpisodeNeverMidEpisode) {
  auto ex = testing::LoopbackExperiment("hotreload");
  const std::string dir = ex.run_dir, config = dir + "/hr.yaml", results = dir + "/eval/results.jsonl";
  testing::WriteFile(config, "experiment:\n  domain_id: " + std::to_string(ex.domain_id) + "\n  topic_prefix: " + ex.topic_prefix +
                                 "\n  run_dir: " + dir +
                                 "\nrdar:\n  model: {arch: full_scene, d_model: 64, heads: 4, mlp_hidden: 64, head_hidden: 32}\n"
                                 "sim:\n  backend: fake\n  episode_steps: 250\n  events: {terminate_on_collision: false, terminate_on_offroad: false}\nevaluator:\n  episodes: 200\n  k: [3]\n");
  rl::ModelOptions mo;
  // A full-scene model makes an episode last long enough (~3 ms a step) to publish mid-episode.
  mo.arch = "full_scene";
  mo.d_model = 64;
  mo.heads = 4;
  mo.mlp_hidden = 64;
  mo.head_hidden = 32;
  auto model = rl::RdarModel::Create(mo, scene::SceneSpec()).value();
  auto part = transport::Participant::Create(ex, "test").value();
  auto w = part->MakeWriter<msg::WeightSnapshotPubSubType>(transport::topics::kWeights, transport::profiles::kWeightsWriter).value();
  auto publish = [&](uint64_t v) {
    auto flat = nn::ExportSnapshot(model->InitParams());
    for (auto& x : flat.params) x *= 1.0f + 0.01f * v;  // distinct weights per version
    auto s = transport::MakeSnapshot(flat.model_name, flat.arch_hash, v, flat.params, "test", SystemClock::Get().UnixNanos());
    ASSERT_TRUE(w->Write(s).ok());
  };

  testing::ChildProcess ev({testing::BinaryPath("evaluator"), "--config=" + config, "--log-level=debug"}, dir + "/evaluator.log");
  publish(1);
  auto wait_records = [&](size_t n, double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (ReadRecords(results).size() < n && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    return ReadRecords(results).size() >= n;
  };
  ASSERT_TRUE(wait_records(2, 60)) << ev.ReadLog();
  // Publish v2 as soon as the evaluator reports that a policy episode has started (its debug line
  // precedes the episode's first step; an episode is 250 steps, ~1 s): the event, not a guessed
  // delay, puts the publication inside an episode.
  auto started_lines = [&] {
    const std::string log = ev.ReadLog();
    size_t n = 0;
    for (size_t at = log.find("v1 episode started"); at != std::string::npos; at = log.find("v1 episode started", at + 1)) ++n;
    return n;
  };
  const size_t started_before = started_lines();
  ASSERT_TRUE(testing::WaitFor([&] { return started_lines() > started_before; }, 30, 0.001)) << ev.ReadLog();
  const int64_t t_pub = SystemClock::Get().UnixNanos();
  publish(2);
  // Wait until an episode has started well after the publication.
  auto started_after = [&] {
    for (const auto& r : ReadRecords(results)) {
      if (r.start > t_pub + 200'000'000) return true;
    }
    return false;
  };
  EXPECT_TRUE(testing::WaitFor(started_after, 60, 0.02));
  EXPECT_EQ(ev.Stop(SIGTERM, 20), 0) << ev.ReadLog();

  const auto recs = ReadRecords(results);
  int in_flight = 0, after = 0;
  for (const auto& r : recs) {
    ASSERT_TRUE(r.version == 1 || r.version == 2) << r.version;
    if (r.start < t_pub && r.end > t_pub) {
      ++in_flight;
      EXPECT_EQ(r.version, 1u) << "an episode in flight when v2 arrived must finish with v1";
    }
    if (r.start > t_pub + 200'000'000) {  // 0.2 s: far more than the snapshot's delivery time
      ++after;
      EXPECT_EQ(r.version, 2u) << "episodes started after v2 arrived must use it";
    }
    if (r.version == 1) { EXPECT_LT(r.start, t_pub + 200'000'000); }
  }
  EXPECT_GE(after, 1);
  EXPECT_GE(in_flight, 1) << "v2 was published between episodes; the in-flight case was not exercised";
  EXPECT_NE(ev.ReadLog().find("evaluating weights v2"), std::string::npos);
}

}  // namespace
}  // namespace rdar
