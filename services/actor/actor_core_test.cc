#include <gtest/gtest.h>

#include <functional>
#include <memory>
#include <string>

#include "common/core/clock.h"
#include "common/driving/rollout.h"
#include "common/eval/runner.h"
#include "common/eval/scorer.h"
#include "common/rl/unroll_testing.h"
#include "common/sim/fake_simulator.h"
#include "services/actor/actor_core.h"

namespace rdar::actor {
namespace {

// Test doubles of π^D with two actions, brake (−4 m/s²) and cruise (0.5 m/s²), whose
// distribution is a function of the scene.
class TwoActionPolicy final : public driving::DrivingPolicy {
 public:
  using Probs = std::function<driving::ActionProbs(const scene::Scene&)>;
  TwoActionPolicy(scene::SceneSpec spec, std::string name, Probs probs) : spec_(spec), name_(std::move(name)), probs_(std::move(probs)) {}
  std::string name() const override { return name_; }
  uint64_t arch_hash() const override { return 0; }
  const scene::SceneSpec& spec() const override { return spec_; }
  int num_actions() const override { return 2; }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<driving::ActionProbs>* out) const override {
    out->clear();
    for (const auto* s : scenes) out->push_back(probs_(*s));
    return Status::Ok();
  }
  sim::Action ActionOf(const scene::Scene&, int index) const override { return {index == 0 ? -4.0 : 0.5, 0.0}; }

 private:
  scene::SceneSpec spec_;
  std::string name_;
  Probs probs_;
};

// Brakes hard if any visible agent is ahead within 20 m, else cruises.
std::shared_ptr<const driving::DrivingPolicy> BrakeIfAhead(const scene::SceneSpec& spec) {
  return std::make_shared<TwoActionPolicy>(spec, "brake_if_ahead", [spec](const scene::Scene& s) {
    bool ahead = false;
    for (int a = 0; a < spec.max_agents; ++a) {
      const float* f = s.agent(a, spec.agent_dim());
      ahead |= s.agent_mask[a] && f[scene::kAgX] > 0 && f[scene::kAgX] < 20 && std::abs(f[scene::kAgY]) < 2;
    }
    return ahead ? driving::ActionProbs{0.9f, 0.1f} : driving::ActionProbs{0.1f, 0.9f};
  });
}

// p(brake) = n / (n + 1) of the n agents it sees, so hiding any agent changes its distribution
// (a test of the counterfactual shaping).
std::shared_ptr<const driving::DrivingPolicy> CountsVisible(const scene::SceneSpec& spec) {
  return std::make_shared<TwoActionPolicy>(spec, "counts_visible", [](const scene::Scene& s) {
    const float n = static_cast<float>(s.num_agents());
    return driving::ActionProbs{n / (n + 1), 1 / (n + 1)};
  });
}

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

// A sealed snapshot of `p` as the param server would publish it.
WeightSnapshotData Snap(const nn::Params<float>& p, uint64_t version) {
  return nn::ExportSnapshot(p, version);
}

// Refuses every reset with `refusal` (the kind the DDS endpoint gives a sim_worker's refusal code).
class RefusingEndpoint final : public EnvEndpoint {
 public:
  // `resets` counts the resets sent; it outlives the endpoint, which the actor destroys when it drops it.
  RefusingEndpoint(std::string id, Status refusal, std::shared_ptr<int> resets)
      : resets(std::move(resets)), id_(std::move(id)), refusal_(std::move(refusal)) {}
  const std::string& id() const override { return id_; }
  Status SendReset(const std::string&, uint64_t) override {
    ++*resets;
    pending_ = true;
    return Status::Ok();
  }
  Status SendStep(const sim::Action&) override { return Status::Ok(); }
  bool Poll(EnvObservation*, Status* error) override {
    if (!pending_) return false;
    pending_ = false;
    *error = refusal_;
    return true;
  }
  double PendingSeconds() const override { return 0; }
  std::shared_ptr<int> resets;

 private:
  std::string id_;
  Status refusal_;
  bool pending_ = false;
};

struct Fixture {
  scene::SceneSpec spec;
  std::shared_ptr<const rl::RdarModel> model;
  std::shared_ptr<const driving::DrivingPolicy> driver;
  Fixture() {
    const rl::ModelOptions mo = rl::testing::SmallModelOptions("agent_features");
    model = rl::RdarModel::Create(mo, spec).value();
    driver = BrakeIfAhead(spec);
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
  ASSERT_TRUE(actor.SetWeights(Snap(p, 3)).ok());
  for (int i = 0; i < 60 && out.size() < 6; ++i) actor.Tick(&out);
  ASSERT_GE(out.size(), 6u);
  rl::UnrollExpectations ex;
  ex.spec = f.spec;
  ex.arch_hash = f.model->arch_hash();
  ex.learner_version = 10;
  ex.expected_length = 8;
  int dones = 0, truncations = 0;
  for (const auto& u : out) {
    auto v = rl::ValidateUnroll(u, ex);
    EXPECT_TRUE(v.ok()) << v.status;
    EXPECT_EQ(u.scenes.size(), 9u);
    EXPECT_EQ(u.policy_version, 3u);
    for (auto d : u.done) dones += d;
    for (auto x : u.truncated) truncations += x;
    EXPECT_EQ(u.final_scenes.size(), static_cast<size_t>(std::count(u.truncated.begin(), u.truncated.end(), 1)));
  }
  EXPECT_GT(dones, 0);  // episodes of 5 and 7 steps end inside 8-step unrolls
  // Those ends are time limits: truncations, each with the episode's last state to bootstrap from.
  EXPECT_EQ(truncations, dones);
  // New weights are used from the next step on.
  ASSERT_TRUE(actor.SetWeights(Snap(p, 9)).ok());
  out.clear();
  for (int i = 0; i < 60 && out.size() < 4; ++i) actor.Tick(&out);
  ASSERT_GE(out.size(), 2u);
  EXPECT_EQ(out.back().policy_version, 9u);
  const auto st = actor.stats();
  EXPECT_GT(st.episodes, 2u);
  EXPECT_GT(st.env_steps, 40u);
}

// Extension (a), dense counterfactual shaping: with actor.divergence_shaping = w, each step's reward
// is the env's minus w × JS(π^D on the scene the scorer left, π^D on the full scene); the same seeds
// give the same choices, so the two actors' unrolls differ in that term alone, and it is not 0
// where the hidden agents change π^D's decision.
TEST(ActorCore, DivergenceShapingSubtractsTheDriversDivergenceFromEachReward) {
  Fixture f;
  f.driver = CountsVisible(f.spec);
  auto p = f.model->InitParams();
  auto run = [&](double w) {
    ActorOptions o;
    o.divergence_shaping = w;
    EXPECT_TRUE(o.Validate().ok());
    FakeClock clock;
    ActorCore actor(o, f.model, f.driver, 1, 3, 8, "actor/0", clock);
    EXPECT_TRUE(actor.AddEndpoint(f.Fake("w0", 30)).ok());
    EXPECT_TRUE(actor.SetWeights(Snap(p, 1)).ok());
    std::vector<rl::Unroll> out;
    for (int i = 0; i < 200 && out.size() < 6; ++i) actor.Tick(&out);
    return out;
  };
  const auto plain = run(0.0), shaped = run(2.0);
  ASSERT_GE(plain.size(), 6u);
  ASSERT_GE(shaped.size(), 6u);
  int nonzero = 0, steps = 0;
  for (size_t u = 0; u < 6; ++u) {
    ASSERT_EQ(plain[u].sample_idx, shaped[u].sample_idx) << "the same choices";
    ASSERT_EQ(plain[u].reward.size(), shaped[u].reward.size());
    const int kmax = static_cast<int>(plain[u].sample_idx.size() / plain[u].reward.size());
    for (size_t t = 0; t < plain[u].reward.size(); ++t) {
      std::vector<int> shown;
      for (int j = 0; j < plain[u].k[t]; ++j) shown.push_back(plain[u].sample_idx[t * kmax + j]);
      const scene::Scene vis = driving::ApplyVisibility(plain[u].scenes[t], shown);
      std::vector<driving::ActionProbs> a, b;
      ASSERT_TRUE(f.driver->Distribution({&vis}, &a).ok());
      ASSERT_TRUE(f.driver->Distribution({&plain[u].scenes[t]}, &b).ok());
      const double js = driving::JensenShannon(a[0], b[0]);
      EXPECT_NEAR(shaped[u].reward[t], plain[u].reward[t] - 2.0 * js, 1e-5) << "unroll " << u << " step " << t;
      nonzero += js > 1e-3;
      ++steps;
    }
  }
  EXPECT_GT(nonzero, steps / 2) << "of " << steps << " steps: hiding agents changes π^D's decision";
  ActorOptions bad;
  bad.divergence_shaping = -1;
  EXPECT_FALSE(bad.Validate().ok());
}

TEST(ActorCore, RefusesSnapshotsOfAnotherArchitectureAndKeepsItsWeights) {
  Fixture f;
  FakeClock clock;
  ActorCore actor(ActorOptions(), f.model, f.driver, 2, 6, 8, "actor/0", clock);
  const auto p = f.model->InitParams();
  ASSERT_TRUE(actor.SetWeights(Snap(p, 3)).ok());
  // The same number of parameters under another architecture hash is refused (before, the actor
  // compared its model's hash with itself and checked only the size), as is a smaller model.
  WeightSnapshotData foreign = Snap(p, 4);
  foreign.arch_hash ^= 0x1234;
  EXPECT_TRUE(actor.SetWeights(foreign).IsMismatch());
  rl::ModelOptions other;
  other.arch = "agent_features";
  other.d_model = 8;
  other.heads = 2;
  other.mlp_hidden = 8;
  other.head_hidden = 8;
  auto small = rl::RdarModel::Create(other, f.spec).value();
  EXPECT_TRUE(actor.SetWeights(Snap(small->InitParams(), 5)).IsMismatch());
  WeightSnapshotData torn = Snap(p, 6);
  torn.params[0] += 1.f;  // checksum no longer matches
  EXPECT_TRUE(actor.SetWeights(torn).IsCorruption());
  EXPECT_EQ(actor.version(), 3u);
  EXPECT_EQ(actor.stats().snapshots_refused, 3u);
  EXPECT_EQ(actor.stats().version, 3u);
}

TEST(ActorCore, StalledEndpointIsDroppedWithItsPartialUnroll) {
  Fixture f;
  ActorOptions o;
  o.stall_timeout_s = 5;
  FakeClock clock;
  ActorCore actor(o, f.model, f.driver, 1, 4, 16, "actor/1", clock);
  ASSERT_TRUE(actor.SetWeights(Snap(f.model->InitParams(), 1)).ok());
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
  actor.RemoveEndpoint("w0", Status::Aborted("test"));
  for (int i = 0; i < 10; ++i) actor.Tick(&out);
  EXPECT_EQ(out.size(), before);
  EXPECT_EQ(actor.stats().endpoints, 0);
}

// A π^D whose Decode refines the bin (as the neural π^D's local-mean decoding does): every caller
// that drives it must send Decode's action, never the plain bin of ActionOf.
class RefiningDriver final : public driving::DrivingPolicy {
 public:
  explicit RefiningDriver(scene::SceneSpec spec) : spec_(spec) {}
  std::string name() const override { return "refining"; }
  uint64_t arch_hash() const override { return 0; }
  const scene::SceneSpec& spec() const override { return spec_; }
  int num_actions() const override { return 2; }
  Status Distribution(const std::vector<const scene::Scene*>& scenes, std::vector<driving::ActionProbs>* out) const override {
    out->assign(scenes.size(), driving::ActionProbs{0.3f, 0.7f});
    return Status::Ok();
  }
  sim::Action ActionOf(const scene::Scene&, int index) const override { return {index == 0 ? -4.0 : 0.5, 0.0}; }
  sim::Action Decode(const scene::Scene& s, const driving::ActionProbs& p, int index) const override {
    sim::Action a = ActionOf(s, index);
    a.accel += 0.25 * p[1];
    a.curvature = 0.01;
    return a;
  }

 private:
  scene::SceneSpec spec_;
};

// Records every action it is asked to step with.
class RecordingSim final : public sim::Simulator {
 public:
  RecordingSim(std::unique_ptr<sim::Simulator> inner, std::vector<sim::Action>* log) : inner_(std::move(inner)), log_(log) {}
  Result<sim::StepResult> Reset(const sim::EpisodeRequest& r) override { return inner_->Reset(r); }
  Result<sim::StepResult> Step(const sim::Action& a) override {
    log_->push_back(a);
    return inner_->Step(a);
  }
  Result<sim::Action> ExpertAction() const override { return inner_->ExpertAction(); }
  sim::EpisodeSummary Summary() const override { return inner_->Summary(); }
  const scene::SceneSpec& spec() const override { return inner_->spec(); }
  bool episode_running() const override { return inner_->episode_running(); }

 private:
  std::unique_ptr<sim::Simulator> inner_;
  std::vector<sim::Action>* log_;
};

TEST(ActorCore, ActorEvaluatorAndDriveReportDriveTheSameDecodedAction) {
  Fixture f;
  auto driver = std::make_shared<RefiningDriver>(f.spec);
  const sim::Action want = driver->Decode(scene::Scene(), {0.3f, 0.7f}, 1);
  ASSERT_NE(want.accel, driver->ActionOf(scene::Scene(), 1).accel);
  sim::SimOptions so;
  so.scene = f.spec;
  so.episode_steps = 6;
  auto recording = [&](std::vector<sim::Action>* log) {
    return std::make_unique<RecordingSim>(sim::FakeSimulator::Create(so).value(), log);
  };
  // The actor (training).
  std::vector<sim::Action> by_actor, by_runner, by_rollout;
  FakeClock clock;
  ActorCore actor(ActorOptions(), f.model, driver, 2, 4, 4, "actor/0", clock);
  ASSERT_TRUE(actor.SetWeights(Snap(f.model->InitParams(), 1)).ok());
  ASSERT_TRUE(actor.AddEndpoint(std::make_unique<LocalEnvEndpoint>("w0", recording(&by_actor), std::vector<std::string>{"fake"})).ok());
  std::vector<rl::Unroll> out;
  for (int i = 0; i < 10; ++i) actor.Tick(&out);
  // The evaluation runner (the evaluator service and rdar_eval run their episodes through it).
  auto sim = recording(&by_runner);
  eval::NoFilterScorer all;
  sim::EpisodeRequest req;
  req.scenario = "fake";
  ASSERT_TRUE(eval::RunEpisode(sim.get(), *driver, &all, req, eval::RunnerOptions()).ok());
  // The driving rollout (rdar_drive_report, data collection).
  auto sim2 = recording(&by_rollout);
  ASSERT_TRUE(driving::RunEpisode(sim2.get(), req, driver.get(), driving::RolloutOptions()).ok());
  for (const auto* log : {&by_actor, &by_runner, &by_rollout}) {
    ASSERT_FALSE(log->empty());
    for (const sim::Action& a : *log) {
      EXPECT_DOUBLE_EQ(a.accel, want.accel);
      EXPECT_DOUBLE_EQ(a.curvature, want.curvature);
    }
  }
}

TEST(ActorCore, RefusalByCodeOwnedElsewhereDropsFailedResetRetries) {
  Fixture f;
  ActorOptions o;
  FakeClock clock;
  ActorCore actor(o, f.model, f.driver, 1, 4, 16, "actor/2", clock);
  auto owned_resets = std::make_shared<int>(0), failing_resets = std::make_shared<int>(0);
  ASSERT_TRUE(actor.AddEndpoint(std::make_unique<RefusingEndpoint>("owned", Status::PermissionDenied("refused: someone else's"), owned_resets)).ok());
  ASSERT_TRUE(actor.AddEndpoint(std::make_unique<RefusingEndpoint>(
                  "failing", Status::Unavailable("refused: owned by nobody, reset failed"), failing_resets)).ok());
  std::vector<rl::Unroll> out;
  actor.Tick(&out);
  // Owned by another actor: dropped at once, no other scenario tried (the words do not matter).
  EXPECT_FALSE(actor.HasEndpoint("owned"));
  EXPECT_EQ(*owned_resets, 1);
  // A failed reset, even one whose text says "owned by": another scenario, then dropped after
  // the allowed failures.
  ASSERT_TRUE(actor.HasEndpoint("failing"));
  EXPECT_EQ(*failing_resets, 2);
  for (int i = 0; i < 20 && actor.HasEndpoint("failing"); ++i) actor.Tick(&out);
  EXPECT_FALSE(actor.HasEndpoint("failing"));
  EXPECT_EQ(actor.stats().dropped_endpoints, 2u);
  EXPECT_GT(actor.stats().reset_failures, 0u);
}

}  // namespace
}  // namespace rdar::actor
