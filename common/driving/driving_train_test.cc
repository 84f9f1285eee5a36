// A tiny behaviour-cloning run on recorded FakeSimulator episodes lowers the validation loss;
// the frozen file it writes loads through LoadDrivingPolicy and drives a FakeSimulator episode
// (with all agents and with a random few visible); metrics aggregation and intervals.
#include "common/driving/trainer.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "common/driving/policy_file.h"
#include "common/driving/rollout.h"
#include "common/sim/fake_simulator.h"

namespace rdar::driving {
namespace {

TEST(DrivingTrain, TinyRunLowersValidationLossAndFrozenFileDrives) {
  sim::SimOptions so;
  so.episode_steps = 40;
  auto sim = sim::FakeSimulator::Create(so).value();
  std::vector<DrivingSample> samples;
  for (int e = 0; e < 14; ++e) {
    RolloutOptions ro;
    ro.driver = e % 3 == 2 ? Driver::kExpert : Driver::kLog;
    ro.seed = e;
    auto r = RunEpisode(sim.get(), {"fake", static_cast<uint64_t>(100 + e)}, nullptr, ro,
                        [&](const sim::StepResult& b, const sim::Action& taken, const sim::StepResult&) {
                          DrivingSample s;
                          s.source = ro.driver == Driver::kLog ? SampleSource::kLog : SampleSource::kPerturbed;
                          s.episode = e;
                          s.step = b.step;
                          s.applied = taken;
                          s.expert = b.expert_action;
                          s.scene = b.scene;
                          samples.push_back(std::move(s));
                          return Status::Ok();
                        });
    ASSERT_TRUE(r.ok()) << r.status();
  }
  ASSERT_GT(samples.size(), 300u);
  DrivingModelOptions mo;
  mo.d_model = 16;
  mo.heads = 2;
  mo.mlp_hidden = 32;
  mo.head_hidden = 32;
  auto model = DrivingModel::Create(mo, so.scene).value();
  TrainOptions to;
  to.epochs = 4;
  to.batch_size = 32;
  to.val_fraction = 0.25;
  to.threads = 2;
  to.adam.lr = 3e-3;
  int progress_calls = 0;
  auto res = TrainDrivingPolicy(*model, samples, to, nullptr, [&](int, int, int, double) { ++progress_calls; });
  ASSERT_TRUE(res.ok()) << res.status();
  ASSERT_EQ(res->curve.size(), 5u);
  EXPECT_GT(res->val_samples, 0);
  EXPECT_GT(progress_calls, 4);
  EXPECT_LT(res->curve.back().val_loss, 0.8 * res->curve.front().val_loss)
      << "val loss " << res->curve.front().val_loss << " -> " << res->curve.back().val_loss;
  EXPECT_LT(res->curve.back().train_loss, res->curve[1].train_loss + 1e-9);

  const std::string dir = std::string(RDAR_BINARY_DIR) + "/driving_train_test";
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(WriteCurveCsv(res->curve, dir + "/curve.csv").ok());
  ASSERT_TRUE(WriteCurvePng(res->curve, dir + "/curve.png").ok());
  EXPECT_GT(std::filesystem::file_size(dir + "/curve.png"), 1000u);
  ASSERT_TRUE(SaveDrivingPolicy(*model, res->params, dir + "/pi_d.bin").ok());

  auto pol = LoadDrivingPolicy(dir + "/pi_d.bin", so.scene);
  ASSERT_TRUE(pol.ok()) << pol.status();
  for (int k : {-1, 3}) {
    RolloutOptions ro;
    ro.driver = Driver::kPolicy;
    ro.visible_k = k;
    int steps = 0;
    auto ep = RunEpisode(sim.get(), {"fake", 999}, pol->get(), ro, [&](const sim::StepResult& b, const sim::Action& a, const sim::StepResult&) {
      ++steps;
      EXPECT_TRUE(std::isfinite(a.accel) && std::isfinite(a.curvature));
      return Status::Ok();
    });
    ASSERT_TRUE(ep.ok()) << ep.status();
    EXPECT_EQ(ep->steps, steps);
    EXPECT_GT(ep->steps, 5);
    EXPECT_FALSE(ep->summary.off_road) << "visible_k " << k;
    EXPECT_GT(ep->summary.progress_m, 10.0) << "visible_k " << k;  // it drives, not stands
  }
}

TEST(DrivingReport, IntervalsAndSummary) {
  const Rate r = WilsonRate(5, 100);
  EXPECT_NEAR(r.rate(), 0.05, 1e-12);
  EXPECT_NEAR(r.lo, 0.0215, 0.001);  // Wilson 95 % for 5/100
  EXPECT_NEAR(r.hi, 0.1118, 0.001);
  const Rate z = WilsonRate(0, 50);
  EXPECT_EQ(z.lo, 0.0);
  EXPECT_GT(z.hi, 0.05);
  std::vector<EvalEpisode> eps(4);
  for (int i = 0; i < 4; ++i) {
    eps[i].summary.progress_m = 50 + 10 * i;
    eps[i].log_progress_m = 60;
    eps[i].summary.collision = i == 0;
  }
  eps[3].log_progress_m = 1.0;  // excluded from the ratio
  const ConditionMetrics m = Summarize(eps);
  EXPECT_EQ(m.collision.hits, 1);
  EXPECT_EQ(m.progress_ratio.n, 3);
  EXPECT_NEAR(m.progress_ratio.mean, 1.0, 1e-12);
  // A log cut short by its own collision (10 m, then the episode ended) is no reference.
  EvalEpisode cut;
  cut.summary.progress_m = 230;
  cut.log_progress_m = 10;
  cut.log_ran_out = false;
  eps.push_back(cut);
  EXPECT_EQ(Summarize(eps).progress_ratio.n, 3);
  EXPECT_FALSE(sim::RanItsCourse("collision"));
  EXPECT_TRUE(sim::RanItsCourse("route_end"));
}

TEST(DrivingTrain, BrakeWeightAndMaskRelabelOptionsAreValidated) {
  TrainOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.mask_relabel = "idm";
  o.brake_weight = 3;
  EXPECT_TRUE(o.Validate().ok());
  o.mask_relabel = "oracle";
  EXPECT_FALSE(o.Validate().ok());
  o.mask_relabel = "none";
  o.brake_weight = 0;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace rdar::driving
