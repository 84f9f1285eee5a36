// Fuzz target: the learner's checkpoint as resume reads it (Learner::LoadCheckpoint): the marker
// file, with genuine parameter and Adam files beside it. Byte 0: odd = recompute the marker's
// "checksum" line over the mutated text, so the key/value parser behind it is reached.
#include <fstream>

#include "common/rl/learner.h"
#include "tests/fuzz/fuzz_common.h"

namespace {
std::unique_ptr<rdar::rl::Learner> NewLearner() {
  rdar::rl::LearnerOptions lo;
  lo.batch_size = 1;
  auto l = rdar::rl::Learner::Create(lo, rdar::fuzz::TinyRdarModel(), rdar::fuzz::Spec());
  if (!l.ok()) std::abort();
  return std::move(l).value();
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  static const std::string dir = [] {
    const std::string d = fuzz::ScratchDir() + "/ckpt";
    if (!NewLearner()->SaveCheckpoint(d).ok()) std::abort();  // params-v0 / adam-v0 files stay
    return d;
  }();
  if (size == 0) return 0;
  std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  if (data[0] & 1) {
    const auto pos = text.rfind("checksum ");
    const size_t body = pos == std::string::npos ? text.size() : pos;
    text = text.substr(0, body) + "checksum " + std::to_string(Checksum64(text.data(), body)) + "\n";
  }
  fuzz::WriteScratch("ckpt/learner.ckpt", reinterpret_cast<const uint8_t*>(text.data()), text.size());
  static std::unique_ptr<rl::Learner> learner = NewLearner();
  if (learner->LoadCheckpoint(dir).ok()) learner = NewLearner();  // a loaded one starts the next input afresh
  return 0;
}
