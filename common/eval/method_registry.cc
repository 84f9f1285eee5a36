#include "common/eval/method_registry.h"

#include <fmt/format.h>

#include "common/eval/scorer.h"

namespace rdar::eval {
namespace {

template <typename T>
ScorerFactory Plain() {
  return [](const MethodOptions&, const scene::SceneSpec&, std::shared_ptr<const driving::DrivingPolicy>,
            double) -> Result<std::unique_ptr<RelevanceScorer>> { return std::unique_ptr<RelevanceScorer>(std::make_unique<T>()); };
}

MethodInfo Info(const char* kind, const char* complexity) {
  MethodInfo m;
  m.kind = kind;
  m.complexity = complexity;
  return m;
}

std::vector<MethodInfo> BuildTable() {
  std::vector<MethodInfo> t;
  {
    MethodInfo m = Info("rdar", "O(1)");
    m.learned = true;
    m.make = [](const MethodOptions& o, const scene::SceneSpec& spec, std::shared_ptr<const driving::DrivingPolicy>,
                double) { return MakeRdarScorer(o, spec); };
    t.push_back(m);
  }
  {
    MethodInfo m = Info("closest", "O(1)");
    m.in_default_plan = true;
    m.paired_reference = 2;
    m.make = Plain<ClosestScorer>();
    t.push_back(m);
  }
  {
    MethodInfo m = Info("random", "O(1)");
    m.in_default_plan = true;
    m.make = [](const MethodOptions& o, const scene::SceneSpec&, std::shared_ptr<const driving::DrivingPolicy>,
                double) -> Result<std::unique_ptr<RelevanceScorer>> { return std::unique_ptr<RelevanceScorer>(std::make_unique<RandomScorer>(o.seed)); };
    t.push_back(m);
  }
  {
    MethodInfo m = Info("attribution", "O(N)");
    m.in_default_plan = true;
    m.make = [](const MethodOptions& o, const scene::SceneSpec&, std::shared_ptr<const driving::DrivingPolicy> policy,
                double flops) -> Result<std::unique_ptr<RelevanceScorer>> {
      if (!policy) return Status::InvalidArgument(fmt::format("method '{}': attribution needs a driving policy", o.Label()));
      return std::unique_ptr<RelevanceScorer>(std::make_unique<AttributionScorer>(std::move(policy), o.attribution_batch, flops));
    };
    t.push_back(m);
  }
  {
    MethodInfo m = Info("no_filter", "-");
    m.sweeps_k = false;
    m.in_default_plan = true;
    m.paired_reference = 1;
    m.make = Plain<NoFilterScorer>();
    t.push_back(m);
  }
  {
    MethodInfo m = Info("path", "O(1)");
    m.make = Plain<PathScorer>();
    t.push_back(m);
  }
  return t;
}

}  // namespace

const std::vector<MethodInfo>& Methods() {
  static const std::vector<MethodInfo> table = BuildTable();
  return table;
}

const MethodInfo* FindMethod(const std::string& kind) {
  for (const MethodInfo& m : Methods())
    if (m.kind == kind) return &m;
  return nullptr;
}

std::string MethodKindList() {
  std::string out;
  for (const MethodInfo& m : Methods()) out += (out.empty() ? "" : " | ") + m.kind;
  return out;
}

}  // namespace rdar::eval
