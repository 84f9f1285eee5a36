// Fuzz target: the scenario-set file (sets.yaml) the sim_workers, actors and evaluator read
// (sim::ReadScenarioSets).
#include "common/sim/scenario_gen.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  const std::string path = fuzz::WriteScratch("sets.yaml", data, size);
  (void)sim::ReadScenarioSets(path);
  return 0;
}
