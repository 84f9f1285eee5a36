// The rdar_distill command: recorded scenes (.rdd) in, a weight file of the requested architecture
// and a per-epoch curve out; the closest-k teacher is learned on random scenes; a data file that
// does not exist or was recorded with another scene layout stops it with a message naming the file.
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/driving/dataset.h"
#include "common/nn/params.h"
#include "common/rl/model.h"
#include "common/rl/unroll_testing.h"
#include "common/testing/scenes.h"
#include "common/testing/testing.h"

namespace rdar {
namespace {

void WriteScenes(const std::string& path, const scene::SceneSpec& spec, int n, uint64_t seed) {
  auto w = driving::DatasetWriter::Create(path, spec);
  ASSERT_TRUE(w.ok()) << w.status();
  std::mt19937_64 rng(seed);
  for (int i = 0; i < n; ++i) {
    driving::DrivingSample s;
    s.episode = static_cast<uint32_t>(i / 10);
    s.step = static_cast<uint32_t>(i % 10);
    s.scene = testing::RandomScene(spec, 8 + i % 40, rng);
    ASSERT_TRUE((*w)->Append(s).ok());
  }
  ASSERT_TRUE((*w)->Finish().ok());
}

std::vector<std::string> Lines(const std::string& path) {
  std::ifstream f(path);
  std::vector<std::string> out;
  for (std::string l; std::getline(f, l);) out.push_back(l);
  return out;
}

TEST(RdarDistillTool, WritesALoadableScorerThatLearnsTheTeacherAndNamesBadFiles) {
  const std::string dir = testing::MakeTempDir("distill_tool");
  const scene::SceneSpec spec;
  WriteScenes(dir + "/a.rdd", spec, 150, 1);
  WriteScenes(dir + "/b.rdd", spec, 150, 2);
  testing::WriteFile(dir + "/exp.yaml",
                     "scene: {}\nrdar:\n  sampling: {k_min: 2, k_max: 12}\n"
                     "  model: {arch: full_scene, d_model: 16, heads: 2, mlp_hidden: 16, head_hidden: 16}\n"
                     "distill: {epochs: 8, learning_rate: 3.0e-3}\n");
  const std::string out = dir + "/scorer.rdarw";
  testing::ChildProcess p({testing::BinaryPath("rdar_distill"), "--config=" + dir + "/exp.yaml", "--data", dir + "/a.rdd", dir + "/b.rdd",
                           "--out=" + out, "--teacher=closest", "--arch=agent_features"},
                          dir + "/distill.log");
  ASSERT_EQ(p.Wait(240), 0) << p.ReadLog();
  const std::string log = p.ReadLog();
  EXPECT_NE(log.find("a.rdd: 150 scenes kept of 150"), std::string::npos) << log;
  EXPECT_NE(log.find("wrote " + out), std::string::npos) << log;
  // The file is a scorer of the --arch given (its architecture hash is checked on load) …
  rl::ModelOptions mo = rl::testing::SmallModelOptions("agent_features");
  auto features = rl::RdarModel::Create(mo, spec).value();
  nn::Params<float> params = features->InitParams();
  const Status loaded = nn::LoadParams(out, &params);
  EXPECT_TRUE(loaded.ok()) << loaded;
  mo.arch = "full_scene";
  auto scene_model = rl::RdarModel::Create(mo, spec).value();
  nn::Params<float> other = scene_model->InitParams();
  EXPECT_FALSE(nn::LoadParams(out, &other).ok()) << "a full-scene model must refuse the agent-features file";
  // … and the curve has one row per epoch; closest-k is learned (held-out top-k agreement).
  const auto curve = Lines(out + ".csv");
  ASSERT_EQ(curve.size(), 9u) << log;
  EXPECT_EQ(curve[0], "epoch,train_nll,val_nll,val_overlap_at_k,seconds");
  auto column = [&](const std::string& row, int c) {
    std::stringstream ss(row);
    std::string cell;
    for (int i = 0; i <= c; ++i) std::getline(ss, cell, ',');
    return std::stod(cell);
  };
  EXPECT_LT(column(curve.back(), 2), column(curve[1], 2)) << "held-out NLL should fall";
  EXPECT_GT(column(curve.back(), 3), 0.7) << "held-out top-k agreement with closest-k";

  // Bad inputs: the file is named.
  scene::SceneSpec small = spec;
  small.max_agents = 64;
  WriteScenes(dir + "/other_layout.rdd", small, 20, 3);
  for (const std::string& bad : {dir + "/missing.rdd", dir + "/other_layout.rdd"}) {
    testing::ChildProcess q({testing::BinaryPath("rdar_distill"), "--config=" + dir + "/exp.yaml", "--data", bad, "--out=" + dir + "/x.rdarw"},
                            dir + "/bad.log");
    EXPECT_NE(q.Wait(60), 0) << bad;
    EXPECT_NE(q.ReadLog().find(bad), std::string::npos) << q.ReadLog();
    EXPECT_FALSE(std::ifstream(dir + "/x.rdarw").good()) << "nothing written on a bad input";
  }
}

}  // namespace
}  // namespace rdar
