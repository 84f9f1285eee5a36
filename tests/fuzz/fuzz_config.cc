// Fuzz target: an experiment config file as every service reads it: LoadServiceConfig (experiment
// and scene sections, unknown top-level keys), then the shared `rdar` section and the options of
// the learner, the parameter server, the simulator and the π^D choice, each LoadFrom + Finish + Validate.
// Whatever validates must build its model without error (Validate bounds what Create accepts).
#include "common/eval/driving_factory.h"
#include "common/sim/sim_options.h"
#include "services/common/rdar_config.h"
#include "services/param_server/param_store.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  static const char* kRoles[] = {"learner", "param_server", "actor", "sim_worker", "evaluator", "monitor"};
  if (size == 0) return 0;
  const std::string path = fuzz::WriteScratch("config.yaml", data + 1, size - 1);
  service::ServiceContext ctx;
  ctx.role = kRoles[data[0] % 6];
  std::unique_ptr<ConfigSection> root, own;
  if (!service::LoadServiceConfig(path, ctx.role, &ctx, &root, &own).ok()) return 0;
  ctx.root = root.get();
  ctx.section = own.get();
  service::RdarSection rdar;
  if (service::LoadRdarSection(ctx, &rdar).ok() && ctx.scene.max_agents <= 64 && rdar.model.d_model <= 64 &&
      rdar.model.mlp_hidden <= 256 && rdar.model.head_hidden <= 256 && rdar.model.latent_tokens <= 64) {
    auto m = rl::RdarModel::Create(rdar.model, ctx.scene);  // sizes bounded here only to keep executions fast
    if (!m.ok()) {
      std::fprintf(stderr, "validated rdar section does not build: %s\n", m.status().ToString().c_str());
      std::abort();
    }
  }
  if (ctx.role == "learner") {
    rl::LearnerOptions lo;
    (void)LoadAndValidate(*own, &lo);
  } else if (ctx.role == "param_server") {
    param_server::ParamStoreOptions po;
    (void)LoadAndValidate(*own, &po);
  }
  if (auto s = root->Section("sim"); s.ok()) {
    sim::SimOptions so;
    (void)LoadAndValidate(*s, &so);
  }
  if (auto d = root->Section("driving"); d.ok()) {
    eval::DrivingOptions dopt;
    (void)LoadAndValidate(*d, &dopt);
  }
  return 0;
}
