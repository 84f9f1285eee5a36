// rdar_distill: warm start of an RDAR scorer by distillation from a rule-based teacher ranking on
// recorded scenes (π^D's data files from rdar_drive_record), an extension of the paper's method
// (issue "RDAR learns what matters" (b)), not the method itself. Writes a weight file the learner
// starts RL from (learner.init_weights) and rdar_eval evaluates as it is. Thin main over
// common/rl/distill.h; progress per epoch, curve as CSV.
#include <algorithm>
#include <cstdio>
#include <random>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/files.h"
#include "common/core/log.h"
#include "common/driving/dataset.h"
#include "common/driving/tools/tool_util.h"
#include "common/eval/scorer.h"
#include "common/rl/distill.h"
#include "common/rl/model.h"
#include "common/rl/rl_options.h"

using namespace rdar;

namespace {

using driving::tools::DieIf;

struct Config {
  scene::SceneSpec scene;
  rl::ModelOptions model;
  rl::SamplingOptions sampling;
  rl::DistillOptions distill;
  bool list_length_given = false;
};

Status LoadConfig(const std::string& path, Config* c) {
  RDAR_ASSIGN_OR_RETURN(YAML::Node y, LoadYamlFile(path));
  ConfigSection root(y, path);
  RDAR_ASSIGN_OR_RETURN(ConfigSection sc, root.Section("scene"));
  RDAR_RETURN_IF_ERROR(LoadAndValidate(sc, &c->scene));
  RDAR_ASSIGN_OR_RETURN(ConfigSection rd, root.Section("rdar"));
  RDAR_ASSIGN_OR_RETURN(ConfigSection m, rd.Section("model"));
  RDAR_RETURN_IF_ERROR(c->model.LoadFrom(m));
  RDAR_RETURN_IF_ERROR(c->model.Validate());
  RDAR_ASSIGN_OR_RETURN(ConfigSection sa, rd.Section("sampling"));
  RDAR_RETURN_IF_ERROR(c->sampling.LoadFrom(sa));
  RDAR_RETURN_IF_ERROR(c->sampling.Validate());
  RDAR_ASSIGN_OR_RETURN(ConfigSection d, root.Section("distill"));
  c->list_length_given = d.Has("list_length");
  RDAR_RETURN_IF_ERROR(c->distill.LoadFrom(d));
  return Status::Ok();  // other sections (learner, actor, …) belong to other processes
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Distil a teacher ranking (the path scorer, or closest-k) into an RDAR scorer on recorded scenes: a warm start "
      "for RL (learner.init_weights). An extension of the paper's label-free method, reported in its own rows"};
  std::string config, out, teacher = "path", curve;
  std::vector<std::string> data;
  std::string arch;
  int every = 1, max_scenes = 0, epochs = -1;
  app.add_option("--config", config, "experiment config with sections scene, rdar (model, sampling) and optional distill "
                                     "(common/rl/distill.h: list_length, epochs, batch_size, learning_rate, …)")->required();
  app.add_option("--data", data, "scene files (.rdd) from rdar_drive_record / deploy/train_driving.sh (their scene must be the config's)")->required();
  app.add_option("--out", out, "weight file to write (nn::SaveParams; the architecture hash is inside)")->required();
  app.add_option("--teacher", teacher, "teacher ranking: path (route-aware rule) | closest")->check(CLI::IsMember({"path", "closest"}));
  app.add_option("--arch", arch, "overrides rdar.model.arch: full_scene | agent_encoder | agent_features");
  app.add_option("--every", every, "use every n-th recorded scene (consecutive steps are near copies)")->check(CLI::PositiveNumber);
  app.add_option("--max-scenes", max_scenes, "at most this many scenes (0: all), taken evenly over the files");
  app.add_option("--epochs", epochs, "overrides distill.epochs");
  app.add_option("--curve", curve, "per-epoch CSV (default <out>.csv)");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rdar_distill");

  Config c;
  DieIf(LoadConfig(config, &c), "config");
  if (!arch.empty()) c.model.arch = arch;
  DieIf(c.model.Validate(), "model");
  if (!c.list_length_given) c.distill.list_length = c.sampling.k_max;  // the longest list the actor draws
  if (epochs > 0) c.distill.epochs = epochs;
  DieIf(c.distill.Validate(), "distill options");
  nn::TuneAllocatorForLargeTensors();

  std::vector<scene::Scene> scenes;
  for (const auto& f : data) {
    auto r = driving::ReadDataset(f, c.scene);
    DieIf(r.status(), "data");
    size_t kept = 0;
    for (size_t i = 0; i < r->size(); i += every) {
      if ((*r)[i].scene.num_agents() == 0) continue;  // nothing to rank
      scenes.push_back(std::move((*r)[i].scene));
      ++kept;
    }
    std::fprintf(stderr, "[distill] %s: %zu scenes kept of %zu\n", f.c_str(), kept, r->size());
  }
  if (max_scenes > 0 && static_cast<int>(scenes.size()) > max_scenes) {
    std::vector<scene::Scene> even;
    for (int i = 0; i < max_scenes; ++i) even.push_back(std::move(scenes[static_cast<size_t>(i) * scenes.size() / max_scenes]));
    scenes = std::move(even);
  }
  if (scenes.size() < 2) DieIf(Status::InvalidArgument(fmt::format("{} scenes with agents in the data files", scenes.size())), "data");
  // Shuffle once (seeded) so that the held-out share is spread over files and scenarios.
  std::mt19937_64 rng(c.distill.seed ^ 0x5eed);
  std::shuffle(scenes.begin(), scenes.end(), rng);

  eval::MethodOptions tm;
  tm.kind = teacher;
  auto scorer = eval::MakeScorer(tm, c.scene, nullptr);
  DieIf(scorer.status(), "teacher");
  std::vector<const scene::Scene*> ptrs;
  for (const auto& s : scenes) ptrs.push_back(&s);
  std::vector<std::vector<int>> orders;
  for (size_t b = 0; b < ptrs.size(); b += 256) {
    const std::vector<const scene::Scene*> part(ptrs.begin() + b, ptrs.begin() + std::min(ptrs.size(), b + 256));
    std::vector<eval::SlotScores> sc;
    DieIf((*scorer)->Score(part, &sc), "teacher");
    for (size_t i = 0; i < part.size(); ++i) orders.push_back(eval::GreedyTopKSlots(sc[i], part[i]->agent_mask, -1));
  }

  auto model = rl::RdarModel::Create(c.model, c.scene);
  DieIf(model.status(), "model");
  nn::Params<float> params = (*model)->InitParams();
  std::fprintf(stderr, "[distill] %zu scenes (%.0f %% held out), teacher %s, model %s (arch hash %016llx), list length %d, %d epochs\n",
               scenes.size(), 100 * c.distill.val_fraction, teacher.c_str(), rl::ScorerArchName((*model)->arch()),
               static_cast<unsigned long long>((*model)->arch_hash()), c.distill.list_length, c.distill.epochs);
  std::string csv = "epoch,train_nll,val_nll,val_overlap_at_k,seconds\n";
  auto result = rl::Distill(**model, &params, ptrs, orders, c.distill, [&](const rl::DistillEpoch& e) {
    std::fprintf(stderr, "[distill] epoch %d/%d  train NLL %.3f  held-out NLL %.3f  top-%d agreement %.3f  %.0fs\n", e.epoch,
                 c.distill.epochs, e.train_nll, e.val_nll, c.distill.eval_k, e.val_overlap, e.seconds);
    csv += fmt::format("{},{:.6f},{:.6f},{:.6f},{:.2f}\n", e.epoch, e.train_nll, e.val_nll, e.val_overlap, e.seconds);
  });
  DieIf(result.status(), "distill");
  DieIf(nn::SaveParams(params, out), "output");
  DieIf(WriteFileAtomic(curve.empty() ? out + ".csv" : curve, csv), "curve");
  std::printf("wrote %s (teacher %s, %zu scenes, held-out top-%d agreement %.3f)\n", out.c_str(), teacher.c_str(), scenes.size(),
              c.distill.eval_k, result->back().val_overlap);
  return 0;
}
