// Fuzz target: a WeightSnapshot sample as it arrives from the network (CDR bytes) → the
// parameter server's admission (verify, checkpoint, restore) and the actor/evaluator accept path
// (nn::ImportSnapshot into the model). Whatever the store accepts, a restart restores identically.
#include <fastdds/rtps/common/SerializedPayload.h>

#include "common/nn/params.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/param_server/param_store.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  static msg::WeightSnapshotPubSubType type;
  static auto model = rl::RdarModel::Create(fuzz::TinyRdarModel(), fuzz::Spec());
  if (!model.ok()) std::abort();
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  msg::WeightSnapshot m;
  try {
    if (!type.deserialize(&payload, &m)) return 0;
  } catch (...) {
    return 0;
  }
  WeightSnapshotData s = transport::SnapshotFromMsg(m);
  nn::Params<float> params = (*model)->InitParams();
  const auto before = params.values();  // the same (aligned) buffer type
  Status imp = nn::ImportSnapshot(s, &params);
  if (!imp.ok() && params.values() != before) {
    std::fprintf(stderr, "refused snapshot changed the parameters: %s\n", imp.ToString().c_str());
    std::abort();
  }
  const std::string dir = fuzz::ScratchDir() + "/store";
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  param_server::ParamStoreOptions o;
  o.checkpoint_dir = dir;
  o.keep_checkpoints = 1;
  param_server::ParamStore store(o);
  if (!store.Submit(s).ok()) return 0;
  param_server::ParamStore again(o);
  std::vector<std::string> refusals;
  const auto latest = again.Restore(&refusals).ok() ? again.Latest() : std::nullopt;
  if (!latest || !refusals.empty()) std::abort();
  const WeightSnapshotData& r = *latest;
  if (r.version != s.version || r.model_name != s.model_name || r.arch_hash != s.arch_hash || r.params.size() != s.params.size() ||
      std::memcmp(r.params.data(), s.params.data(), s.params.size() * sizeof(float)) != 0) {
    std::fprintf(stderr, "restored snapshot differs from the accepted one\n");
    std::abort();
  }
  return 0;
}
