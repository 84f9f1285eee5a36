// Driving data files: exact round trip of recorded FakeSimulator samples; truncated, damaged,
// foreign and wrong-spec files refused with a clear error.
#include "common/driving/dataset.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/driving/rollout.h"
#include "common/sim/fake_simulator.h"

namespace rdar::driving {
namespace {

std::string Dir() {
  const std::string d = std::string(RDAR_BINARY_DIR) + "/driving_data_test";
  std::filesystem::create_directories(d);
  return d;
}

std::vector<DrivingSample> Record(int episodes) {
  sim::SimOptions so;
  so.episode_steps = 20;
  auto sim = sim::FakeSimulator::Create(so).value();
  std::vector<DrivingSample> out;
  for (int e = 0; e < episodes; ++e) {
    RolloutOptions ro;
    ro.driver = e % 2 ? Driver::kExpert : Driver::kLog;
    ro.seed = e;
    auto r = RunEpisode(sim.get(), {"fake", static_cast<uint64_t>(e)}, nullptr, ro,
                        [&](const sim::StepResult& before, const sim::Action& taken, const sim::StepResult&) {
                          DrivingSample s;
                          s.source = e % 2 ? SampleSource::kPerturbed : SampleSource::kLog;
                          s.episode = e;
                          s.step = before.step;
                          s.applied = taken;
                          s.expert = before.expert_action;
                          s.scene = before.scene;
                          out.push_back(std::move(s));
                          return Status::Ok();
                        });
    EXPECT_TRUE(r.ok()) << r.status();
  }
  return out;
}

std::string ReadAll(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

TEST(DrivingData, RoundTripIsExact) {
  const auto samples = Record(2);
  ASSERT_EQ(samples.size(), 40u);
  const std::string path = Dir() + "/ok.rdd";
  std::filesystem::remove(path);  // from an earlier run
  auto w = DatasetWriter::Create(path, scene::SceneSpec{}).value();
  for (const auto& s : samples) ASSERT_TRUE(w->Append(s).ok());
  EXPECT_FALSE(std::filesystem::exists(path));  // only the .tmp until Finish
  ASSERT_TRUE(w->Finish().ok());
  auto back = ReadDataset(path, scene::SceneSpec{});
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), samples.size());
  for (size_t i = 0; i < samples.size(); ++i) {
    const auto &a = samples[i], &b = (*back)[i];
    EXPECT_EQ(a.source, b.source);
    EXPECT_EQ(a.episode, b.episode);
    EXPECT_EQ(a.step, b.step);
    EXPECT_FLOAT_EQ(static_cast<float>(a.applied.accel), static_cast<float>(b.applied.accel));
    EXPECT_FLOAT_EQ(static_cast<float>(a.expert.curvature), static_cast<float>(b.expert.curvature));
    EXPECT_EQ(a.scene.ego, b.scene.ego);
    EXPECT_EQ(a.scene.agents, b.scene.agents);
    EXPECT_EQ(a.scene.agent_mask, b.scene.agent_mask);
    EXPECT_EQ(a.scene.agent_ids, b.scene.agent_ids);
    EXPECT_EQ(a.scene.road, b.scene.road);
    EXPECT_EQ(a.scene.road_mask, b.scene.road_mask);
    EXPECT_EQ(a.scene.route, b.scene.route);
    EXPECT_EQ(a.scene.route_mask, b.scene.route_mask);
  }
  EXPECT_EQ(samples[1].label().accel, samples[1].applied.accel);   // log sample: applied action
  EXPECT_EQ(samples[25].label().accel, samples[25].expert.accel);  // perturbed: expert action
}

TEST(DrivingData, BadFilesRefused) {
  const auto samples = Record(1);
  const std::string path = Dir() + "/src.rdd";
  auto w = DatasetWriter::Create(path, scene::SceneSpec{}).value();
  for (const auto& s : samples) ASSERT_TRUE(w->Append(s).ok());
  ASSERT_TRUE(w->Finish().ok());
  const std::string bytes = ReadAll(path);
  auto write = [&](const std::string& name, const std::string& c) {
    const std::string p = Dir() + "/" + name;
    std::ofstream(p, std::ios::binary) << c;
    return p;
  };
  for (size_t cut : {bytes.size() - 1, bytes.size() - 24, bytes.size() / 2, size_t{60}, size_t{10}}) {
    auto r = ReadDataset(write("trunc.rdd", bytes.substr(0, cut)), scene::SceneSpec{});
    ASSERT_FALSE(r.ok()) << "cut at " << cut;
    EXPECT_TRUE(r.status().IsCorruption()) << r.status();
    EXPECT_NE(r.status().message().find("trunc.rdd"), std::string::npos) << r.status();
  }
  auto half = ReadDataset(write("trunc.rdd", bytes.substr(0, bytes.size() / 2)), scene::SceneSpec{});
  EXPECT_NE(half.status().message().find("truncated"), std::string::npos) << half.status();
  std::string flipped = bytes;
  flipped[bytes.size() / 3] ^= 0x10;
  auto f = ReadDataset(write("flip.rdd", flipped), scene::SceneSpec{});
  EXPECT_TRUE(f.status().IsCorruption());
  EXPECT_NE(f.status().message().find("checksum"), std::string::npos) << f.status();
  EXPECT_TRUE(ReadDataset(write("magic.rdd", "hello world, not data"), scene::SceneSpec{}).status().IsCorruption());
  EXPECT_TRUE(ReadDataset(Dir() + "/none.rdd", scene::SceneSpec{}).status().IsNotFound());
  scene::SceneSpec other;
  other.max_road = 32;
  EXPECT_TRUE(ReadDataset(path, other).status().IsMismatch());
  // An unfinished writer leaves no file under the final name.
  {
    auto w2 = DatasetWriter::Create(Dir() + "/unfinished.rdd", scene::SceneSpec{}).value();
    ASSERT_TRUE(w2->Append(samples[0]).ok());
  }
  EXPECT_FALSE(std::filesystem::exists(Dir() + "/unfinished.rdd"));
  EXPECT_FALSE(std::filesystem::exists(Dir() + "/unfinished.rdd.tmp"));
}

}  // namespace
}  // namespace rdar::driving
