// Fuzz target: a Trajectory sample as it arrives from the network (CDR bytes) → rl::Unroll →
// the learner's admission (ValidateUnroll). An unroll the learner admits is trained on at once:
// the update must keep every parameter finite (nothing learned from bad data may poison the model).
#include <cmath>

#include <fastdds/rtps/common/SerializedPayload.h>

#include "common/rl/learner.h"
#include "common/transport/unroll_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  static msg::TrajectoryPubSubType type;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  msg::Trajectory m;
  try {
    if (!type.deserialize(&payload, &m)) return 0;
  } catch (...) {
    return 0;  // Fast CDR reports a short buffer by throwing; the reader drops such a sample
  }
  rl::Unroll u;
  transport::UnrollFromMsg(m, &u);
  // A fresh learner for every input that trains (a refused input leaves it untouched).
  static std::unique_ptr<rl::Learner> learner;
  if (!learner) {
    rl::LearnerOptions lo;
    lo.batch_size = 1;
    lo.unroll_length = fuzz::kUnrollLength;
    lo.learning_rate = 1e-2;
    auto l = rl::Learner::Create(lo, fuzz::TinyRdarModel(), fuzz::Spec());
    if (!l.ok()) std::abort();
    learner = std::move(l).value();
  }
  auto verdict = learner->Submit(std::move(u));
  if (!verdict.ok()) return 0;
  std::unique_ptr<rl::Learner> trained = std::move(learner);
  auto up = trained->Update();
  if (!up.ok()) std::abort();  // one admitted unroll = one batch
  for (float v : trained->params().values()) {
    if (!std::isfinite(v)) {
      std::fprintf(stderr, "admitted trajectory made a parameter non-finite (loss %g, grad norm %g)\n", up->loss.total,
                   up->grad_norm);
      std::abort();
    }
  }
  return 0;
}
