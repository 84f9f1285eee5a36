// Shared start-up code of the π^D tools: the one YAML config file (sections sim, sumo, model,
// train, record, report; each tool reads its own and allows the others) and one-line fatal errors.
// Start-up only; not thread-safe.
#pragma once

#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/driving/policy_file.h"
#include "common/driving/trainer.h"
#include "common/sim/sim_options.h"

namespace rdar::driving::tools {

// Every section a π^D tool config may hold.
inline const std::vector<std::string>& AllSections() {
  static const std::vector<std::string> k = {"sim", "sumo", "model", "train", "record", "report", "town", "scene", "fake"};
  return k;
}

// Loads `path` (empty → every option at its default) and fills the sections named in `wanted`
// through `fill(name, section)`; unknown top-level keys are errors naming the key.
template <typename Fill>
Status LoadToolConfig(const std::string& path, const std::vector<std::string>& wanted, Fill fill) {
  if (path.empty()) {
    for (const auto& w : wanted) {
      ConfigSection empty = ConfigSection::Empty("<defaults>", w);
      RDAR_RETURN_IF_ERROR(fill(w, empty));
    }
    return Status::Ok();
  }
  RDAR_ASSIGN_OR_RETURN(YAML::Node y, LoadYamlFile(path));
  ConfigSection root(y, path);
  for (const auto& w : wanted) {
    RDAR_ASSIGN_OR_RETURN(ConfigSection s, root.Section(w));
    RDAR_RETURN_IF_ERROR(fill(w, s));
  }
  root.Allow(AllSections());
  return root.Finish();
}

// Exits the process with one clear line on error.
void DieIf(const Status& s, const std::string& what);

}  // namespace rdar::driving::tools
