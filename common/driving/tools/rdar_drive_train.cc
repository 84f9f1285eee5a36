// rdar_drive_train: trains π^D by behaviour cloning from recorded data files (rdar_drive_record)
// with random agent masking, writes the frozen model file (with its architecture hash), the loss
// curve as CSV and PNG. Thin main over common/driving/trainer.h.
#include <cstdio>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/core/log.h"
#include "common/driving/tools/tool_util.h"

using namespace rdar;
using namespace rdar::driving;

int main(int argc, char** argv) {
  CLI::App app{"Train pi^D (behaviour cloning with random agent masking) and write the frozen model file"};
  std::string config, out, init_path, curves;
  std::vector<std::string> data;
  int epochs = -1;
  app.add_option("--config", config, "YAML config (sections model, train, sim.scene; others allowed)");
  app.add_option("--data", data, "data files (.rdd) from rdar_drive_record")->required();
  app.add_option("--out", out, "frozen model file to write")->required();
  app.add_option("--curves", curves, "prefix of the loss-curve files (<prefix>.csv, <prefix>.png); default <out without .bin>_curve");
  app.add_option("--init", init_path, "start from this model file (fine-tuning, e.g. after DAgger); model options come from it");
  app.add_option("--epochs", epochs, "overrides train.epochs");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rdar_drive_train");

  sim::SimOptions so;
  DrivingModelOptions mo;
  TrainOptions to;
  tools::DieIf(tools::LoadToolConfig(config, {"sim", "model", "train"},
                                     [&](const std::string& n, ConfigSection& s) -> Status {
                                       if (n == "sim") return LoadAndValidate(s, &so);
                                       if (n == "model") {
                                         // One place for the driving rules: sim.expert (the labels' rule).
                                         for (const char* k : {"idm", "corridor_vehicle_m", "corridor_pedestrian_m"})
                                           if (s.Has(k))
                                             return s.Invalid(k, "the driving rules come from sim.expert (time_headway_s, min_gap_m, "
                                                                 "max_accel_mps2, comfort_decel_mps2, corridor_half_width_m, "
                                                                 "pedestrian_corridor_half_width_m); set them there");
                                         return LoadAndValidate(s, &mo);
                                       }
                                       return LoadAndValidate(s, &to);
                                     }),
               "config");
  if (epochs > 0) to.epochs = epochs;
  mo.idm = so.expert.idm;
  mo.corridor = so.expert.corridor;
  tools::DieIf(to.Validate(), "options");
  nn::TuneAllocatorForLargeTensors();

  std::vector<DrivingSample> samples;
  for (size_t f = 0; f < data.size(); ++f) {
    auto r = ReadDataset(data[f], so.scene);
    tools::DieIf(r.status(), "data");
    int counts[3] = {0, 0, 0};
    for (DrivingSample& s : *r) {
      counts[static_cast<int>(s.source)]++;
      s.episode = static_cast<uint32_t>(f * 100000 + s.episode);  // episodes unique across files (split unit)
      samples.push_back(std::move(s));
    }
    std::fprintf(stderr, "[train] %s: %zu samples (log %d, perturbed %d, policy %d)\n", data[f].c_str(), r->size(), counts[0], counts[1],
                 counts[2]);
  }
  std::shared_ptr<const DrivingModel> model;
  nn::Params<float> init;
  if (!init_path.empty()) {
    auto p = LoadNeuralDrivingPolicy(init_path, so.scene);
    tools::DieIf(p.status(), "init model");
    init = (*p)->params();
    const DrivingModelOptions& io = (*p)->model().options();
    if (!(io.idm == so.expert.idm) || !(io.corridor == so.expert.corridor))
      tools::DieIf(Status::Mismatch(fmt::format("--init {}: its driving rules ({}; corridor {} / {} m) differ from sim.expert's "
                                                "({}; corridor {} / {} m): the features would follow another rule than the labels",
                                                init_path, io.idm.ToString(), io.corridor.vehicle_m, io.corridor.pedestrian_m,
                                                so.expert.idm.ToString(), so.expert.corridor.vehicle_m, so.expert.corridor.pedestrian_m)),
                   "init model");
    auto m = DrivingModel::Create(io, so.scene);
    tools::DieIf(m.status(), "model");
    model = *m;
  } else {
    auto m = DrivingModel::Create(mo, so.scene);
    tools::DieIf(m.status(), "model");
    model = *m;
  }
  std::fprintf(stderr, "[train] %s, %d actions, %zu samples, %d epochs × batch %d, %d threads\n", model->layout()->Summary().c_str(),
               model->num_actions(), samples.size(), to.epochs, to.batch_size, to.threads);
  int last_pct = -1;
  auto res = TrainDrivingPolicy(
      *model, samples, to, init_path.empty() ? nullptr : &init,
      [&](int epoch, int b, int nb, double loss) {
        const int pct = 100 * b / nb;
        if (pct / 10 != last_pct / 10 || b == nb) {
          std::fprintf(stderr, "\r[train] epoch %d/%d  %3d%%  train loss %.4f   ", epoch, to.epochs, pct, loss);
          last_pct = pct;
        }
      },
      [&](const CurvePoint& c) {
        last_pct = -1;
        std::fprintf(stderr, "\r[train] epoch %d/%d done: train %.4f  val %.4f  val(random 10 visible) %.4f  val acc %.3f  lr %.2g  %.0fs\n",
                     c.epoch, to.epochs, c.train_loss, c.val_loss, c.val_loss_masked, c.val_accuracy, c.lr, c.seconds);
      });
  tools::DieIf(res.status(), "training");
  tools::DieIf(SaveDrivingPolicy(*model, res->params, out), "writing " + out);
  std::string prefix = curves;
  if (prefix.empty()) {
    prefix = out;
    if (prefix.size() > 4 && prefix.substr(prefix.size() - 4) == ".bin") prefix.resize(prefix.size() - 4);
    prefix += "_curve";
  }
  tools::DieIf(WriteCurveCsv(res->curve, prefix + ".csv"), "curve csv");
  tools::DieIf(WriteCurvePng(res->curve, prefix + ".png"), "curve png");
  std::printf("wrote %s (arch %016llx; %d train / %d validation samples; val loss %.4f -> %.4f), curves %s.csv/.png\n", out.c_str(),
              static_cast<unsigned long long>(model->arch_hash()), res->train_samples, res->val_samples, res->curve.front().val_loss,
              res->curve.back().val_loss, prefix.c_str());
  return 0;
}
