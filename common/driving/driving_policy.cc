#include "common/driving/driving_policy.h"

#include <algorithm>
#include <cmath>

namespace rdar::driving {

int Choose(const ActionProbs& probs, ActionChoice choice, std::mt19937_64* rng) {
  if (probs.empty()) return 0;
  if (choice == ActionChoice::kMode || rng == nullptr) {
    return static_cast<int>(std::max_element(probs.begin(), probs.end()) - probs.begin());
  }
  std::discrete_distribution<int> d(probs.begin(), probs.end());
  return d(*rng);
}

sim::Action DriveAction(const DrivingPolicy& policy, const scene::Scene& visible, const ActionProbs& probs,
                        ActionChoice choice, std::mt19937_64* rng) {
  return policy.Decode(visible, probs, Choose(probs, choice, rng));
}

scene::Scene ApplyVisibility(const scene::Scene& scene, const std::vector<int>& visible_slots) {
  scene::Scene out = scene;
  const int n = static_cast<int>(scene.agent_mask.size());
  const int dim = n > 0 ? static_cast<int>(scene.agents.size() / n) : 0;
  std::vector<uint8_t> keep(n, 0);
  for (int s : visible_slots) {
    if (s >= 0 && s < n) keep[s] = 1;
  }
  for (int s = 0; s < n; ++s) {
    if (keep[s] && scene.agent_mask[s]) continue;
    out.agent_mask[s] = 0;
    out.agent_ids[s] = -1;
    std::fill(out.agents.begin() + static_cast<size_t>(s) * dim, out.agents.begin() + static_cast<size_t>(s + 1) * dim, 0.f);
  }
  return out;
}

double JensenShannon(const ActionProbs& p, const ActionProbs& q) {
  double js = 0;
  const size_t n = std::min(p.size(), q.size());
  for (size_t i = 0; i < n; ++i) {
    const double a = p[i], b = q[i], m = 0.5 * (a + b);
    if (a > 0) js += 0.5 * a * std::log(a / m);
    if (b > 0) js += 0.5 * b * std::log(b / m);
  }
  return std::max(0.0, js);
}

}  // namespace rdar::driving
