// WorkerCore without DDS, on the fake simulator: one answer per command with echoed ids,
// ownership claim/refusal/release/timeout, refused actions and bad scenarios with the worker still
// serving, injected sim errors ending the episode, scenario-set resolution.
#include "services/sim_worker/worker_core.h"

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

namespace rdar::sim_worker {
namespace {

msg::DriveCommand Cmd(const std::string& actor, msg::CommandKind kind, uint64_t seq, uint64_t episode = 7) {
  msg::DriveCommand c;
  c.worker_id("w0");
  c.actor_id(actor);
  c.kind(kind);
  c.request_seq(seq);
  c.episode_id(episode);
  c.scenario_set("train");
  c.scenario_seed(3);
  return c;
}

// A STEP of `actor` with a gentle acceleration.
msg::DriveCommand StepCmd(const std::string& actor, uint64_t seq) {
  msg::DriveCommand c = Cmd(actor, msg::CMD_STEP, seq);
  c.accel(0.5f);
  return c;
}

std::unique_ptr<WorkerCore> MakeCore(int fail_at_step = -1, double timeout = 10) {
  sim::SimOptions o;
  o.episode_steps = 5;
  sim::FakeOptions f;
  f.fail_at_step = fail_at_step;
  return std::make_unique<WorkerCore>("w0", std::move(sim::FakeSimulator::Create(o, f).value()), ScenarioCatalog(), timeout);
}

// The fake simulator, recording every episode request it gets; `fail_seed` fails that reset.
class RecordingSimulator : public sim::Simulator {
 public:
  explicit RecordingSimulator(std::vector<sim::EpisodeRequest>* log, uint64_t fail_seed = ~0ull) : log_(log), fail_seed_(fail_seed) {
    sim::SimOptions o;
    o.episode_steps = 5;
    fake_ = std::move(sim::FakeSimulator::Create(o, sim::FakeOptions{}).value());
  }
  Result<sim::StepResult> Reset(const sim::EpisodeRequest& r) override {
    log_->push_back(r);
    if (r.seed == fail_seed_) return Status::Unavailable("no free spot for the ego");
    return fake_->Reset(r);
  }
  Result<sim::StepResult> Step(const sim::Action& a) override { return fake_->Step(a); }
  Result<sim::Action> ExpertAction() const override { return fake_->ExpertAction(); }
  sim::EpisodeSummary Summary() const override { return fake_->Summary(); }
  const scene::SceneSpec& spec() const override { return fake_->spec(); }
  bool episode_running() const override { return fake_->episode_running(); }

 private:
  std::vector<sim::EpisodeRequest>* log_;
  uint64_t fail_seed_;
  std::unique_ptr<sim::FakeSimulator> fake_;
};

TEST(WorkerCore, TrainEpisodesGoOnInTheTrafficOfTheTownStartedLast) {
  // continue_episodes 2: after a start from its seed, two train episodes may go on in its
  // traffic (same town, continue_traffic), then the next starts from its seed again. An eval
  // episode or a failed start in between: the next train episode starts from its seed.
  std::vector<sim::EpisodeRequest> log;
  WorkerCore core("w0", std::make_unique<RecordingSimulator>(&log, 9), ScenarioCatalog(), 10);
  core.set_continue_episodes(2);
  msg::Observation o;
  uint64_t seq = 0;
  auto reset = [&](const std::string& set, uint64_t seed) {
    auto c = Cmd("a", msg::CMD_RESET, ++seq);
    c.scenario_set(set);
    c.scenario_seed(seed);
    core.Handle(c, 0, &o);
  };
  for (uint64_t seed : {3, 4, 5, 6, 7}) reset("train", seed);
  reset("eval", 8);
  reset("train", 10);
  reset("train", 9);  // fails
  reset("train", 11);
  reset("train", 12);
  ASSERT_EQ(log.size(), 10u);
  const std::vector<bool> goes_on = {false, true, true, false, true, false, false, true, false, true};
  for (size_t i = 0; i < log.size(); ++i) {
    EXPECT_EQ(log[i].continue_traffic, goes_on[i]) << "reset " << i << " (seed " << log[i].seed << ")";
    EXPECT_EQ(log[i].seed, std::vector<uint64_t>({3, 4, 5, 6, 7, 8, 10, 9, 11, 12})[i]) << "the seed still draws the ego's route";
  }
  core.set_continue_episodes(0);
  reset("train", 13);
  reset("train", 14);
  EXPECT_FALSE(log[10].continue_traffic);
  EXPECT_FALSE(log[11].continue_traffic) << "0: every episode from its seed";
  WorkerOptions bad;
  bad.continue_episodes = -1;
  EXPECT_NE(bad.Validate().ToString().find("sim_worker.continue_episodes"), std::string::npos);
}

TEST(WorkerCore, ResetStepsEchoIdsAndEndsEpisode) {
  auto core = MakeCore();
  msg::Observation o;
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0, &o);
  ASSERT_EQ(o.error(), "");
  EXPECT_EQ(o.worker_id(), "w0");
  EXPECT_EQ(o.actor_id(), "a");
  EXPECT_EQ(o.request_seq(), 1u);
  EXPECT_EQ(o.episode_id(), 7u);
  EXPECT_EQ(o.step(), 0u);
  EXPECT_EQ(o.spec_hash(), core->simulator().spec().Hash());
  EXPECT_GT(o.scene().agent_mask().size(), 0u);
  EXPECT_EQ(core->owner(), "a");
  for (int i = 1; i <= 5; ++i) {
    core->Handle(StepCmd("a", 1 + i), i, &o);
    ASSERT_EQ(o.error(), "") << i;
    EXPECT_EQ(o.step(), static_cast<uint32_t>(i));
    EXPECT_EQ(o.request_seq(), static_cast<uint64_t>(1 + i));
    EXPECT_EQ(o.done(), i == 5);
    EXPECT_GT(o.events().progress_m(), 0.f);
  }
  EXPECT_EQ(o.done_reason(), "time_limit");
  core->Handle(Cmd("a", msg::CMD_STEP, 10), 6, &o);  // after done: refused, worker still owned
  EXPECT_NE(o.error().find("no running episode"), std::string::npos) << o.error();
  EXPECT_EQ(core->counters().env_steps, 5u);
  EXPECT_EQ(core->counters().episodes, 1u);
}

TEST(WorkerCore, AResentCommandGetsTheSameAnswerAndNothingIsDoneTwice) {
  // The command topics are best-effort: an actor whose answer was lost sends the same command again.
  auto core = MakeCore();
  msg::Observation first, again;
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0, &first);
  ASSERT_EQ(first.error(), "");
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0.1, &again);  // the reset is not started twice
  EXPECT_EQ(again, first);
  EXPECT_EQ(core->counters().resets, 1u);
  const auto step = StepCmd("a", 2);
  core->Handle(step, 1, &first);
  ASSERT_EQ(first.error(), "");
  ASSERT_EQ(first.step(), 1u);
  // Another actor's command comes between: refused, and it does not displace the owner's answer.
  core->Handle(Cmd("b", msg::CMD_RESET, 2), 1.1, &again);
  EXPECT_EQ(again.refusal(), msg::REFUSAL_OWNED);
  core->Handle(step, 1.2, &again);
  EXPECT_EQ(again, first);
  EXPECT_EQ(core->counters().env_steps, 1u);
  EXPECT_EQ(core->counters().repeated, 2u);
  // The next request is carried out.
  core->Handle(StepCmd("a", 3), 2, &again);
  ASSERT_EQ(again.error(), "");
  EXPECT_EQ(again.step(), 2u);
  EXPECT_EQ(again.request_seq(), 3u);
  EXPECT_EQ(core->counters().env_steps, 2u);
  // A refusal to the owner is its answer too: resent, it is refused again without a second look.
  core->Handle(Cmd("a", msg::CMD_STEP, 4, /*episode=*/99), 3, &first);
  EXPECT_EQ(first.refusal(), msg::REFUSAL_BAD_COMMAND);
  core->Handle(Cmd("a", msg::CMD_STEP, 4, 99), 3.1, &again);
  EXPECT_EQ(again, first);
  EXPECT_EQ(core->counters().refused, 2u);  // b's and the first of the two
  // A resend keeps the owner alive: the owner timeout counts from it.
  EXPECT_FALSE(core->ExpireOwner(3.1 + 9.95));  // 10.05 s after the last new command
  // A release is answered again too, and the worker stays free.
  core->Handle(Cmd("a", msg::CMD_RELEASE, 5), 4, &first);
  EXPECT_EQ(core->owner(), "");
  core->Handle(Cmd("a", msg::CMD_RELEASE, 5), 4.1, &again);
  EXPECT_EQ(again, first);
  EXPECT_EQ(core->owner(), "");
  EXPECT_EQ(core->counters().repeated, 4u);
}

TEST(WorkerCore, OwnershipRefusalReleaseAndTimeout) {
  auto core = MakeCore(-1, 2.0);
  msg::Observation o;
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0, &o);
  ASSERT_EQ(o.error(), "");
  core->Handle(Cmd("b", msg::CMD_RESET, 1), 0.5, &o);
  EXPECT_EQ(o.refusal(), msg::REFUSAL_OWNED);
  EXPECT_NE(o.error().find("owned by a"), std::string::npos) << o.error();
  EXPECT_EQ(o.actor_id(), "b");
  core->Handle(Cmd("b", msg::CMD_STEP, 2), 0.6, &o);
  EXPECT_EQ(o.refusal(), msg::REFUSAL_OWNED);
  EXPECT_NE(o.error().find("owned by a"), std::string::npos) << o.error();
  core->Handle(Cmd("a", msg::CMD_RELEASE, 2), 1.0, &o);
  EXPECT_EQ(o.error(), "");
  EXPECT_EQ(core->owner(), "");
  core->Handle(Cmd("b", msg::CMD_RESET, 3, 9), 1.1, &o);
  ASSERT_EQ(o.error(), "");
  EXPECT_EQ(core->owner(), "b");
  EXPECT_FALSE(core->ExpireOwner(2.9));
  EXPECT_TRUE(core->ExpireOwner(3.2));  // b silent for 2.1 s
  EXPECT_EQ(core->owner(), "");
  core->Handle(Cmd("b", msg::CMD_STEP, 4, 9), 3.3, &o);  // episode dropped with the ownership
  EXPECT_NE(o.error().find("free"), std::string::npos) << o.error();
  core->Handle(Cmd("a", msg::CMD_RESET, 5), 3.4, &o);
  EXPECT_EQ(o.error(), "");
  EXPECT_EQ(core->owner(), "a");
}

TEST(WorkerCore, RefusesBadActionsAndScenariosAndKeepsServing) {
  auto core = MakeCore();
  msg::Observation o;
  auto bad = Cmd("a", msg::CMD_RESET, 1);
  bad.scenario_set("/nonexistent/town.sumocfg");
  core->Handle(bad, 0, &o);
  EXPECT_NE(o.error().find("NotFound"), std::string::npos) << o.error();
  EXPECT_EQ(core->owner(), "");  // a failed reset claims nothing
  core->Handle(Cmd("a", msg::CMD_RESET, 2), 0, &o);
  ASSERT_EQ(o.error(), "");
  auto nan = Cmd("a", msg::CMD_STEP, 3);
  nan.accel(std::nanf(""));
  core->Handle(nan, 1, &o);
  EXPECT_NE(o.error().find("not finite"), std::string::npos) << o.error();
  EXPECT_EQ(o.request_seq(), 3u);
  auto far = Cmd("a", msg::CMD_STEP, 4);
  far.curvature(5.f);
  core->Handle(far, 1, &o);
  EXPECT_NE(o.error().find("curvature"), std::string::npos) << o.error();
  auto stale = Cmd("a", msg::CMD_STEP, 5, 99);
  core->Handle(stale, 1, &o);
  EXPECT_NE(o.error().find("episode_id 99"), std::string::npos) << o.error();
  core->Handle(Cmd("a", msg::CMD_STEP, 6), 1, &o);
  EXPECT_EQ(o.error(), "");
  EXPECT_EQ(o.step(), 1u);  // refused commands did not step
  auto other = Cmd("a", msg::CMD_STEP, 7);
  other.worker_id("w1");
  core->Handle(other, 1, &o);
  EXPECT_NE(o.error().find("worker 'w1'"), std::string::npos) << o.error();
}

TEST(WorkerCore, SimErrorEndsEpisodeWithReason) {
  auto core = MakeCore(2);
  msg::Observation o;
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0, &o);
  core->Handle(Cmd("a", msg::CMD_STEP, 2), 0, &o);
  EXPECT_FALSE(o.done());
  core->Handle(Cmd("a", msg::CMD_STEP, 3), 0, &o);
  EXPECT_EQ(o.error(), "");
  EXPECT_TRUE(o.done());
  EXPECT_EQ(o.done_reason().rfind("sim_error", 0), 0u) << o.done_reason();
  EXPECT_EQ(core->counters().sim_errors, 1u);
  core->Handle(Cmd("a", msg::CMD_RESET, 4, 8), 0, &o);  // the worker goes on
  EXPECT_EQ(o.error(), "");
  EXPECT_EQ(o.episode_id(), 8u);
}

// The answer message is reused from command to command (its sequences keep their capacity):
// nothing of one answer may show in the next.
TEST(WorkerCore, AnAnswerCarriesNothingOfTheOneBefore) {
  auto core = MakeCore(2);
  msg::Observation o;
  core->Handle(Cmd("a", msg::CMD_RESET, 1), 0, &o);
  core->Handle(Cmd("a", msg::CMD_STEP, 2), 0, &o);
  ASSERT_FALSE(o.scene().ego().empty());
  core->Handle(Cmd("a", msg::CMD_STEP, 3), 0, &o);  // the injected sim error ends the episode
  ASSERT_TRUE(o.done());
  ASSERT_FALSE(o.done_reason().empty());
  auto nan = Cmd("a", msg::CMD_STEP, 4);
  nan.accel(std::nanf(""));
  core->Handle(nan, 0, &o);  // refused: an error, and no scene, reward, end or events of the step before
  ASSERT_FALSE(o.error().empty());
  EXPECT_NE(o.refusal(), msg::REFUSAL_NONE);
  EXPECT_TRUE(o.scene().ego().empty());
  EXPECT_TRUE(o.scene().agents().empty());
  EXPECT_TRUE(o.scene().agent_mask().empty());
  EXPECT_FALSE(o.done());
  EXPECT_FALSE(o.truncated());
  EXPECT_EQ(o.done_reason(), "");
  EXPECT_EQ(o.reward(), 0.f);
  EXPECT_TRUE(o.events() == msg::DrivingEvents());
  EXPECT_EQ(o.step(), 0u);
  core->Handle(Cmd("a", msg::CMD_RESET, 5, 8), 0, &o);  // and a good answer carries no refusal
  EXPECT_EQ(o.error(), "");
  EXPECT_EQ(o.refusal(), msg::REFUSAL_NONE);
  EXPECT_FALSE(o.done());
  EXPECT_EQ(o.done_reason(), "");
  EXPECT_FALSE(o.scene().ego().empty());
}

TEST(ScenarioCatalog, ResolvesSetsDeterministically) {
  sim::ScenarioSets s;
  s.train = {"/t/a", "/t/b", "/t/c"};
  s.eval = {{"/e/x", 11}, {"/e/y", 12}};
  ScenarioCatalog c(s);
  EXPECT_EQ(c.Resolve("train", 4).value(), std::make_pair(std::string("/t/b"), uint64_t{4}));
  EXPECT_EQ(c.Resolve("eval", 3).value(), std::make_pair(std::string("/e/y"), uint64_t{12}));
  EXPECT_TRUE(c.Resolve("/no/such/file.sumocfg", 1).status().IsNotFound());
  EXPECT_TRUE(c.Resolve("", 1).status().IsInvalidArgument());
  const std::string here = std::filesystem::temp_directory_path().string();
  EXPECT_EQ(c.Resolve(here, 5).value().first, here);
  EXPECT_EQ(ScenarioCatalog().Resolve("eval", 5).value().first, "eval");
}

}  // namespace
}  // namespace rdar::sim_worker
