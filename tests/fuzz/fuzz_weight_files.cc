// Fuzz target: the weight files read from disk — the parameter server's checkpoints (RDARWTS1,
// ReadSnapshotFile), parameter files (nn::LoadParams: RDARWTS1 or the older RDARPRM1), the learner's Adam state, and
// the RDAR model file loader of rdar_eval / the evaluator (RdarScorer::LoadWeightsFile, both
// formats). Byte 0: odd = repair the trailing checksum, (byte 0 / 2) % 4 picks the decoder.
#include "common/eval/scorer.h"
#include "common/core/weights.h"
#include "common/nn/adam.h"
#include "common/nn/params.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  static auto model = rl::RdarModel::Create(fuzz::TinyRdarModel(), fuzz::Spec());
  if (!model.ok() || size < 1) return 0;
  const int which = (data[0] >> 1) % 4;
  const auto b = fuzz::MaybeRepair(data, size, fuzz::Checksum64Fix);  // all four end in XXH3-64
  const std::string path = fuzz::WriteScratch("weights.bin", b.data(), b.size());
  switch (which) {
    case 0: {
      auto s = ReadSnapshotFile(path);
      if (s.ok() && !s->Verify().ok()) std::abort();  // a file read back must carry verified params
      break;
    }
    case 1: {
      nn::Params<float> p = (*model)->InitParams();
      (void)nn::LoadParams(path, &p);
      break;
    }
    case 2: {
      nn::Adam adam(nn::AdamOptions{}, (*model)->layout());
      (void)adam.LoadFromFile(path);
      break;
    }
    default: {
      eval::RdarScorer scorer(*model);
      (void)scorer.LoadWeightsFile(path);
      break;
    }
  }
  return 0;
}
