#include "common/driving/policy_file.h"

#include <cstring>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include "common/core/bytes.h"
#include "common/core/checksum.h"
#include "common/core/files.h"
#include "common/nn/params.h"

namespace rdar::driving {

namespace {
constexpr char kMagic[8] = {'R', 'D', 'A', 'R', 'P', 'I', 'D', '1'};
constexpr uint32_t kFormat = 1;

using Reader = bytes::Reader<std::vector<uint8_t>>;
using bytes::Put;
using bytes::PutStr;
}  // namespace

Status SaveDrivingPolicy(const DrivingModel& model, const nn::Params<float>& params, const std::string& path) {
  if (params.size() != model.layout()->size()) return Status::Mismatch("SaveDrivingPolicy: params do not fit the model");
  std::vector<uint8_t> b;
  b.insert(b.end(), kMagic, kMagic + 8);
  Put<uint32_t>(&b, kFormat);
  PutStr(&b, model.options().ToYaml());
  Put<uint64_t>(&b, model.spec().Hash());
  PutStr(&b, model.layout()->model_type());
  Put<uint64_t>(&b, model.arch_hash());
  Put<uint64_t>(&b, params.size());
  Put<uint64_t>(&b, ChecksumFloats(params.values()));
  const auto* pp = reinterpret_cast<const uint8_t*>(params.data());
  b.insert(b.end(), pp, pp + params.size() * sizeof(float));
  Put<uint64_t>(&b, Checksum64(b.data(), b.size()));
  return WriteFileAtomic(path, b);
}

Result<std::shared_ptr<const NeuralDrivingPolicy>> LoadNeuralDrivingPolicy(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(std::vector<uint8_t> b, ReadFileBytes(path));
  auto corrupt = [&](const std::string& what) { return Status::Corruption(fmt::format("driving policy file '{}': {}", path, what)); };
  if (b.size() < 8 + 4 + 8 || std::memcmp(b.data(), kMagic, 8) != 0) return corrupt("not a driving policy file (bad magic)");
  uint64_t stored = 0;
  std::memcpy(&stored, b.data() + b.size() - 8, 8);
  if (Checksum64(b.data(), b.size() - 8) != stored) return corrupt("file checksum mismatch (truncated or damaged)");
  Reader r{b, 8};
  uint32_t format = 0;
  std::string yaml, model_type;
  uint64_t spec_hash = 0, arch = 0, n = 0, psum = 0;
  if (!r.Get(&format) || format != kFormat) return corrupt(fmt::format("unsupported format {}", format));
  if (!r.GetStr(&yaml) || !r.Get(&spec_hash) || !r.GetStr(&model_type) || !r.Get(&arch) || !r.Get(&n) || !r.Get(&psum))
    return corrupt("truncated header");
  if (spec_hash != spec.Hash())
    return Status::Mismatch(fmt::format("driving policy file '{}': trained for scene spec {:016x}, caller uses {:016x}", path, spec_hash, spec.Hash()));
  DrivingModelOptions opt;
  try {
    YAML::Node node = YAML::Load(yaml);
    ConfigSection sec(node, path + " (embedded options)");
    RDAR_RETURN_IF_ERROR(LoadAndValidate(sec, &opt));
  } catch (const std::exception& e) {
    return corrupt(std::string("embedded options do not parse: ") + e.what());
  }
  RDAR_ASSIGN_OR_RETURN(std::shared_ptr<const DrivingModel> model, DrivingModel::Create(opt, spec));
  // Compared as a count (n * 4 can wrap around for a crafted n and "fit").
  if (b.size() < r.pos + 8 || n != (b.size() - r.pos - 8) / sizeof(float) || (b.size() - r.pos - 8) % sizeof(float) != 0)
    return corrupt("parameter block has the wrong length");
  WeightSnapshotData snap;
  snap.model_name = model_type;
  snap.arch_hash = arch;
  snap.checksum = psum;
  snap.params.resize(n);
  r.Get(snap.params.data(), n * sizeof(float));
  // The one accept path of weights (model, architecture against the model the options rebuild, size, checksum).
  nn::Params<float> params(model->layout());
  if (Status st = nn::ImportSnapshot(snap, &params); !st.ok()) return st.WithContext(fmt::format("driving policy file '{}'", path));
  return NeuralDrivingPolicy::Create(std::move(model), std::move(params));
}

Result<std::shared_ptr<const DrivingPolicy>> LoadDrivingPolicy(const std::string& path, const scene::SceneSpec& spec) {
  RDAR_ASSIGN_OR_RETURN(auto p, LoadNeuralDrivingPolicy(path, spec));
  return std::shared_ptr<const DrivingPolicy>(std::move(p));
}

}  // namespace rdar::driving
