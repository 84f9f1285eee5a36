// Writes the seed corpus of the fuzz harnesses (tests/fuzz/corpus/<harness>/) with the real
// writers, against the harnesses' fixed context (fuzz_common.h). Run by hand when a format
// changes: make_seeds OUT_DIR (deploy/fuzz.sh --seeds regenerates tests/fuzz/corpus).
#include <fstream>

#include <fastdds/rtps/common/SerializedPayload.h>

#include "common/core/files.h"
#include "common/core/weights.h"
#include "common/driving/dataset.h"
#include "common/driving/policy_file.h"
#include "common/eval/runner.h"
#include "common/nn/adam.h"
#include "common/nn/params.h"
#include "common/rl/learner.h"
#include "common/rl/unroll_testing.h"
#include "common/sim/scenario_gen.h"
#include "common/transport/msg_convert.h"
#include "common/transport/unroll_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "tests/fuzz/fuzz_common.h"

namespace fs = std::filesystem;
using namespace rdar;

namespace {
std::string out_dir;

void Put(const std::string& harness, const std::string& name, const std::vector<uint8_t>& bytes, int prefix = -1) {
  fs::create_directories(out_dir + "/" + harness);
  std::ofstream f(out_dir + "/" + harness + "/" + name, std::ios::binary);
  if (prefix >= 0) f.put(static_cast<char>(prefix));
  f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}
std::vector<uint8_t> FileBytes(const std::string& p) {
  auto b = ReadFileBytes(p);
  if (!b.ok()) std::abort();
  return *b;
}
std::vector<uint8_t> Text(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }
template <typename P>
std::vector<uint8_t> Cdr(typename P::type& m) {
  P pst;
  const uint32_t size = pst.getSerializedSizeProvider(&m)();
  eprosima::fastrtps::rtps::SerializedPayload_t payload(size);
  if (!pst.serialize(&m, &payload)) std::abort();
  return std::vector<uint8_t>(payload.data, payload.data + payload.length);
}
void Check(const Status& s) {
  if (!s.ok()) {
    std::fprintf(stderr, "make_seeds: %s\n", s.ToString().c_str());
    std::exit(1);
  }
}
}  // namespace

int main(int argc, char** argv) {
  if (argc != 2 || std::string(argv[1]) == "--help") {
    std::fprintf(stderr, "usage: make_seeds OUT_DIR  (writes the fuzz seed corpus, one folder per harness)\n");
    return argc == 2 ? 0 : 2;
  }
  out_dir = argv[1];
  const std::string tmp = fuzz::ScratchDir();
  const auto spec = fuzz::Spec();
  rl::LearnerOptions lo;
  lo.batch_size = 1;
  auto learner = rl::Learner::Create(lo, fuzz::TinyRdarModel(), spec);
  Check(learner.status());
  const uint64_t arch = (*learner)->model().arch_hash();

  // Trajectories: genuine unrolls of the harness's spec and model.
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    rl::testing::RandomUnrollOptions o;
    o.T = fuzz::kUnrollLength;
    o.k_max = fuzz::kKMax;
    o.arch_hash = arch;
    rl::Unroll u = rl::testing::MakeRandomUnroll(spec, o, seed);
    msg::Trajectory m;
    transport::UnrollToMsg(u, &m);
    Put("fuzz_trajectory", "genuine_" + std::to_string(seed), Cdr<msg::TrajectoryPubSubType>(m));
  }
  // Snapshots: the learner's weights, sealed; and one with a wrong checksum.
  WeightSnapshotData s = (*learner)->ExportWeights();
  s.version = 7;
  s.producer = "learner/0";
  s.Seal();
  msg::WeightSnapshot sm;
  transport::SnapshotToMsg(s, &sm);
  Put("fuzz_snapshot", "genuine", Cdr<msg::WeightSnapshotPubSubType>(sm));
  WeightSnapshotData bad = s;
  bad.checksum ^= 1;
  transport::SnapshotToMsg(bad, &sm);
  Put("fuzz_snapshot", "bad_checksum", Cdr<msg::WeightSnapshotPubSubType>(sm));

  // Weight files: (decoder << 1) as the first byte, checksums intact.
  Check(WriteSnapshotFile(tmp + "/w.rdarw", s));
  Check(nn::SaveParams((*learner)->params(), tmp + "/p.rdarp"));
  nn::Adam adam(nn::AdamOptions{}, (*learner)->model().layout());
  Check(adam.SaveToFile(tmp + "/a.state"));
  Put("fuzz_weight_files", "snapshot_file", FileBytes(tmp + "/w.rdarw"), 0 << 1);
  Put("fuzz_weight_files", "params_file", FileBytes(tmp + "/p.rdarp"), 1 << 1);
  Put("fuzz_weight_files", "adam_state", FileBytes(tmp + "/a.state"), 2 << 1);
  Put("fuzz_weight_files", "scorer_snapshot", FileBytes(tmp + "/w.rdarw"), 3 << 1);
  Put("fuzz_weight_files", "scorer_params", FileBytes(tmp + "/p.rdarp"), 3 << 1);

  // Learner checkpoint marker.
  Check((*learner)->SaveCheckpoint(tmp + "/ckpt"));
  Put("fuzz_learner_checkpoint", "marker", FileBytes(tmp + "/ckpt/learner.ckpt"), 0);

  // π^D model file: a tiny network of the harness's spec.
  driving::DrivingModelOptions dm;
  dm.d_model = 8;
  dm.heads = 2;
  dm.mlp_hidden = 8;
  dm.head_hidden = 8;
  auto model = driving::DrivingModel::Create(dm, spec);
  Check(model.status());
  Check(driving::SaveDrivingPolicy(**model, (*model)->InitParams(), tmp + "/pi_d.bin"));
  Put("fuzz_driving_model", "tiny", FileBytes(tmp + "/pi_d.bin"), 0);

  // Episodes file: two records and a torn tail.
  eval::EpisodeRecord r;
  r.method = "rdar";
  r.k = 4;
  r.scenario = "/runs/quick/scenarios/town_3";
  r.seed = 11;
  r.steps = 50;
  r.done_reason = "time_limit";
  r.progress_m = 112.5;
  std::string lines = eval::ToJsonLine(r) + "\n";
  r.seed = 12;
  r.collision = true;
  r.done_reason = "collision";
  lines += eval::ToJsonLine(r) + "\n";
  Put("fuzz_episodes", "two_records", Text(lines));
  Put("fuzz_episodes", "torn_tail", Text(lines + lines.substr(0, 40)));

  // Scenario sets.
  sim::ScenarioSets sets;
  sets.train = {"/r/scenarios/town_0", "/r/scenarios/town_1"};
  sets.eval = {{"/r/scenarios/town_2", 5}, {"/r/scenarios/town_2", 6}};
  Check(sim::WriteScenarioSets(sets, tmp + "/sets.yaml"));
  Put("fuzz_scenario_sets", "two_towns", FileBytes(tmp + "/sets.yaml"));

  // Driving data: two samples.
  auto w = driving::DatasetWriter::Create(tmp + "/d.rdrv", spec);
  Check(w.status());
  for (uint32_t i = 0; i < 2; ++i) {
    driving::DrivingSample ds;
    ds.step = i;
    ds.scene = scene::Scene::Empty(spec);
    ds.scene.agent_mask[0] = 1;
    ds.scene.agent_ids[0] = 3;
    Check((*w)->Append(ds));
  }
  Check((*w)->Finish());
  Put("fuzz_driving_data", "two_samples", FileBytes(tmp + "/d.rdrv"));
  std::printf("make_seeds: wrote %s\n", out_dir.c_str());
  return 0;
}
