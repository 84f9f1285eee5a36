#include <gtest/gtest.h>

#include "common/core/clock.h"
#include "common/sim/fake_simulator.h"
#include "services/actor/actor_core.h"

namespace rdar::actor {
namespace {

// A small π^D for the test: brake hard if any visible agent is ahead within 20 m, else cruise.
class BrakeIfAhead final : public driving::DrivingPolicy {
 public:
  explicit BrakeIfAhead(scene::SceneSpec spec) : spec_(spec) {}
  std::string name() const override { return "brake_if_ahead"; }
  uint64_t arch_hash() const override { return 0; }
  const scene::SceneSpec& spec() const override { return spec_; }
  int num_actions() const override { return 2; }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<driving::ActionProbs>* out) const override {
    out->clear();
    for (const auto* s : scenes) {
      bool ahead = false;
      for (int a = 0; a < spec_.max_agents; ++a) {
        const float* f = s->agent(a, spec_.agent_dim());
        ahead |= s->agent_mask[a] && f[scene::kAgX] > 0 && f[scene::kAgX] < 20 && std::abs(f[scene::kAgY]) < 2;
      }
      out->push_back(ahead ? driving::ActionProbs{0.9f, 0.1f} : driving::ActionProbs{0.1f, 0.9f});
    }
    return Status::Ok();
  }
  sim::Action ActionOf(const scene::Scene&, int index) const override { return {index == 0 ? -4.0 : 0.5, 0.0}; }

 private:
  scene::SceneSpec spec_;
};

// Never answers: the actor must drop it after the stall timeout.
class SilentEndpoint final : public EnvEndpoint {
 public:
  explicit SilentEndpoint(const FakeClock* c) : clock_(c), sent_(c->NowSeconds()) {}
  const std::string& id() const override { return id_; }
  Status SendReset(const std::string&, uint64_t) override { sent_ = clock_->NowSeconds(); return Status::Ok(); }
  Status SendStep(const sim::Action&) override { sent_ = clock_->NowSeconds(); return Status::Ok(); }
  bool Poll(EnvObservation*, Status*) override { return false; }
  double PendingSeconds() const override { return clock_->NowSeconds() - sent_; }

 private:
  const FakeClock* clock_;
  std::string id_ = "silent";
  double sent_;
};

struct Fixture {
  scene::SceneSpec spec;
  std::shared_ptr<const rl::RdarModel> model;
  std::shared_ptr<const driving::DrivingPolicy> driver;
  Fixture() {
    rl::ModelOptions mo;
    mo.arch = "agent_features";
    mo.d_model = 16;
    mo.heads = 2;
    mo.mlp_hidden = 16;
    mo.head_hidden = 16;
    model = rl::RdarModel::Create(mo, spec).value();
    driver = std::make_shared<BrakeIfAhead>(spec);
  }
  std::unique_ptr<EnvEndpoint> Fake(const std::string& id, int steps) {
    sim::SimOptions so;
    so.scene = spec;
    so.episode_steps = steps;
    return std::make_unique<LocalEnvEndpoint>(id, sim::FakeSimulator::Create(so).value(), std::vector<std::string>{"fake"});
  }
};

TEST(ActorCore, AssemblesValidUnrollsAcrossEpisodesAndSwapsWeights) {
  Fixture f;
  ActorOptions o;
  FakeClock clock;
  ActorCore actor(o, f.model, f.driver, 2, 6, 8, "actor/0", clock);
  ASSERT_TRUE(actor.AddEndpoint(f.Fake("w0", 5)).ok());
  ASSERT_TRUE(actor.AddEndpoint(f.Fake("w1", 7)).ok());
  std::vector<rl::Unroll> out;
  actor.Tick(&out);
  EXPECT_TRUE(out.empty());  // no weights yet: nothing acts
  auto p = f.model->InitParams();
  ASSERT_TRUE(actor.SetWeights(nn::ExportFlat(p).params, 3).ok());
  EXPECT_TRUE(actor.SetWeights(std::vector<float>(5, 0.f), 4).IsMismatch());
  for (int i = 0; i < 60 && out.size() < 6; ++i) actor.Tick(&out);
  ASSERT_GE(out.size(), 6u);
  rl::UnrollExpectations ex;
  ex.spec = f.spec;
  ex.arch_hash = f.model->arch_hash();
  ex.learner_version = 10;
  ex.expected_length = 8;
  int dones = 0;
  for (const auto& u : out) {
    auto v = rl::ValidateUnroll(u, ex);
    EXPECT_TRUE(v.ok()) << v.status;
    EXPECT_EQ(u.scenes.size(), 9u);
    EXPECT_EQ(u.policy_version, 3u);
    for (auto d : u.done) dones += d;
  }
  EXPECT_GT(dones, 0);  // episodes of 5 and 7 steps end inside 8-step unrolls
  // New weights are used from the next step on.
  ASSERT_TRUE(actor.SetWeights(nn::ExportFlat(p).params, 9).ok());
  out.clear();
  for (int i = 0; i < 60 && out.size() < 4; ++i) actor.Tick(&out);
  ASSERT_GE(out.size(), 2u);
  EXPECT_EQ(out.back().policy_version, 9u);
  const auto st = actor.stats();
  EXPECT_GT(st.episodes, 2u);
  EXPECT_GT(st.env_steps, 40u);
}

TEST(ActorCore, StalledEndpointIsDroppedWithItsPartialUnroll) {
  Fixture f;
  ActorOptions o;
  o.stall_timeout_s = 5;
  FakeClock clock;
  ActorCore actor(o, f.model, f.driver, 1, 4, 16, "actor/1", clock);
  ASSERT_TRUE(actor.SetWeights(nn::ExportFlat(f.model->InitParams()).params, 1).ok());
  ASSERT_TRUE(actor.AddEndpoint(std::make_unique<SilentEndpoint>(&clock)).ok());
  ASSERT_TRUE(actor.AddEndpoint(f.Fake("w0", 50)).ok());
  std::vector<rl::Unroll> out;
  for (int i = 0; i < 5; ++i) actor.Tick(&out);
  EXPECT_TRUE(actor.HasEndpoint("silent"));
  clock.Advance(6);
  actor.Tick(&out);
  EXPECT_FALSE(actor.HasEndpoint("silent"));
  EXPECT_EQ(actor.stats().dropped_endpoints, 1u);
  // The other endpoint goes on; dropping it mid-unroll publishes nothing of it.
  const size_t before = out.size();
  for (int i = 0; i < 3; ++i) actor.Tick(&out);
  actor.RemoveEndpoint("w0", "test");
  for (int i = 0; i < 10; ++i) actor.Tick(&out);
  EXPECT_EQ(out.size(), before);
  EXPECT_EQ(actor.stats().endpoints, 0);
}

}  // namespace
}  // namespace rdar::actor
