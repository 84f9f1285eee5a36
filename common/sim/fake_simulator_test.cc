// FakeSimulator: valid scenes, moving agents, determinism, provokable events, errors as values.
#include "common/sim/fake_simulator.h"

#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

namespace rdar::sim {
namespace {

std::unique_ptr<FakeSimulator> Make(SimOptions o = {}, FakeOptions f = {}) {
  auto r = FakeSimulator::Create(o, f);
  EXPECT_TRUE(r.ok()) << r.status();
  return std::move(r).value();
}

TEST(FakeSimulator, ValidScenesMovingAgentsAndDeterminism) {
  auto a = Make(), b = Make();
  EpisodeRequest req{"fake", 7};
  auto ra = a->Reset(req), rb = b->Reset(req);
  ASSERT_TRUE(ra.ok() && rb.ok());
  ASSERT_TRUE(ra->scene.CheckAgainst(a->spec()).ok()) << ra->scene.CheckAgainst(a->spec());
  EXPECT_GT(ra->scene.num_agents(), 10);
  std::vector<float> first = ra->scene.agents;
  StepResult last;
  for (int t = 0; t < 20; ++t) {
    const Action act{0.5, 0.0};
    auto sa = a->Step(act), sb = b->Step(act);
    ASSERT_TRUE(sa.ok() && sb.ok());
    ASSERT_TRUE(sa->scene.CheckAgainst(a->spec()).ok());
    EXPECT_EQ(sa->scene.agents, sb->scene.agents);
    EXPECT_EQ(sa->scene.agent_ids, sb->scene.agent_ids);
    EXPECT_EQ(sa->reward, sb->reward);
    last = *sa;
  }
  EXPECT_NE(first, last.scene.agents);
  EXPECT_GT(last.ego.route_s, 10.0);
  // Another seed gives another scene.
  auto c = Make();
  auto rc = c->Reset({"fake", 8});
  EXPECT_NE(rc->scene.agents, ra->scene.agents);
}

TEST(FakeSimulator, LogEpisodeIsCleanAndReportsActions) {
  SimOptions o;
  o.episode_steps = 250;  // 50 s: through the light and the stop sign
  auto sim = Make(o);
  EpisodeRequest req{"fake", 3, EgoMode::kLog};
  ASSERT_TRUE(sim->Reset(req).ok());
  bool done = false;
  int steps = 0;
  while (!done) {
    auto r = sim->Step({});
    ASSERT_TRUE(r.ok());
    EXPECT_FALSE(r->events.collision) << "step " << r->step << " with " << r->events.collided_with;
    EXPECT_FALSE(r->events.off_road) << r->step;
    EXPECT_FALSE(r->events.red_light) << r->step;
    EXPECT_FALSE(r->events.stop_line) << r->step;
    done = r->done;
    ++steps;
  }
  EXPECT_GT(sim->Summary().progress_m, 200.0);  // passed both stop lines
}

TEST(FakeSimulator, CrossingOnGreenIsNoViolation) {
  SimOptions o;
  o.episode_steps = 60;
  auto sim = Make(o, FakeOptions{0, 0, -1});
  EpisodeRequest req{"fake", 1};
  req.ego_depart_pos_m = 80.0 - FakeSimulator::kRoadBegin - 2.25;  // front at x = 80, 8 m/s
  auto r0 = sim->Reset(req);
  ASSERT_TRUE(r0.ok());
  int crossed = -1;
  double front_prev = r0->ego.front.x;
  for (int t = 1; t <= 60; ++t) {
    auto r = sim->Step({0.0, 0.0});
    ASSERT_TRUE(r.ok());
    if (front_prev < FakeSimulator::kLightX && r->ego.front.x >= FakeSimulator::kLightX) crossed = t;
    EXPECT_FALSE(r->events.red_light);
    front_prev = r->ego.front.x;
  }
  EXPECT_EQ(crossed, 38);  // 60 m at 8 m/s = 7.5 s: green (0–10 s)
}

TEST(FakeSimulator, RedLightStopSignOffRoadAndPedestrianAreDetected) {
  SimOptions o;
  o.episode_steps = 400;
  o.events.terminate_on_collision = false;
  o.events.terminate_on_offroad = false;
  o.ego.depart_speed_mps = 0;
  auto sim = Make(o, FakeOptions{0, 0, -1});
  EpisodeRequest req{"fake", 1};
  req.ego_depart_pos_m = 120.0 - FakeSimulator::kRoadBegin - 2.25;  // front at x = 120, standing
  auto r = sim->Reset(req);
  ASSERT_TRUE(r.ok());
  // Wait until the light is red (t ≥ 13 s), then accelerate through it and through the stop sign.
  int red_step = -1, stop_step = -1, exp_red = -1, exp_stop = -1;
  double fprev = r->ego.front.x;
  int t = 0;
  while (r->sim_time < 13.01) {
    r = sim->Step({0, 0});
    ASSERT_TRUE(r.ok());
    ++t;
  }
  while (fprev < FakeSimulator::kStopX + 5) {
    const double v = r->ego.kin.speed;
    r = sim->Step({v < 12 ? 3.0 : 0.0, 0});
    ASSERT_TRUE(r.ok());
    ++t;
    const double f = r->ego.front.x;
    if (fprev < FakeSimulator::kLightX && f >= FakeSimulator::kLightX) exp_red = t;
    if (fprev < FakeSimulator::kStopX && f >= FakeSimulator::kStopX) exp_stop = t;
    if (r->events.red_light) red_step = t;
    if (r->events.stop_line) stop_step = t;
    fprev = f;
  }
  EXPECT_GT(exp_red, 0);
  EXPECT_EQ(red_step, exp_red);
  EXPECT_EQ(stop_step, exp_stop);
  EXPECT_LT(r->reward, 0.0 + 100);  // reward is finite
  EXPECT_TRUE(sim->Summary().red_light && sim->Summary().stop_line);
  EXPECT_FALSE(sim->Summary().off_road);
}

TEST(FakeSimulator, OffRoadAndPedestrianCollision) {
  SimOptions o;
  o.episode_steps = 200;
  o.events.terminate_on_collision = false;
  o.events.terminate_on_offroad = false;
  auto sim = Make(o, FakeOptions{0, 0, -1});
  EpisodeRequest req{"fake", 1};
  // Front at x = 200 at t = 0, 8 m/s: reaches the crossing (x = 250) near t = 6–7 s, when the
  // crossing pedestrian walks up from y = -6.2.
  req.ego_depart_pos_m = 200.0 - FakeSimulator::kRoadBegin - 2.25;
  ASSERT_TRUE(sim->Reset(req).ok());
  int off_step = -1, hit_step = -1, exp_off = -1;
  for (int t = 1; t <= 60; ++t) {
    // Swerve right onto the sidewalk from t = 1 s, then go straight.
    const double k = t >= 5 && t < 12 ? -0.04 : (t >= 12 && t < 19 ? 0.04 : 0.0);
    auto r = sim->Step({0, k});
    ASSERT_TRUE(r.ok());
    // Independent off-road check: right corners below the lane's right border (y = -3.2) − tol.
    Vec2 c[4];
    OrientedBox{r->ego.kin.centre.p, r->ego.kin.centre.yaw, o.ego.length_m, o.ego.width_m}.Corners(c);
    double ymin = 1e9;
    for (auto& p : c) ymin = std::min(ymin, p.y);
    if (exp_off < 0 && ymin < FakeSimulator::kLaneY - FakeSimulator::kLaneWidth / 2 - o.events.offroad_tolerance_m) exp_off = t;
    if (off_step < 0 && r->events.off_road) off_step = t;
    if (hit_step < 0 && r->events.collision) {
      hit_step = t;
      EXPECT_EQ(r->events.collided_with, "p:crosser");
    }
  }
  EXPECT_GT(exp_off, 0);
  EXPECT_EQ(off_step, exp_off);
  EXPECT_GT(hit_step, 0);
}

// The relevance policy's reward must not pay for hiding agents: over scripted episodes (constant
// accelerations from gentle to reckless, many seeds), every episode with a collision scores below
// every episode without one (and without other violations), and driving above the speed limit
// earns no more progress than driving at it.
TEST(FakeSimulator, RewardRanksEveryCollisionEpisodeBelowEveryCleanOne) {
  SimOptions o;
  o.episode_steps = 40;
  FakeOptions f;
  f.num_cars = 80;
  f.num_pedestrians = 60;
  auto sim = Make(o, f);
  double worst_clean = 1e9, best_collision = -1e9;
  int clean = 0, collided = 0;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    for (double accel : {-0.3, 0.0, 0.8, 2.0, 4.0}) {
      ASSERT_TRUE(sim->Reset({"fake", seed}).ok());
      double ret = 0;
      bool done = false;
      while (!done) {
        auto r = sim->Step({accel, 0.0});
        ASSERT_TRUE(r.ok()) << r.status();
        ret += r->reward;
        done = r->done;
      }
      const EpisodeSummary e = sim->Summary();
      EXPECT_NEAR(e.total_reward, ret, 1e-9);
      if (e.collision) {
        best_collision = std::max(best_collision, ret);
        ++collided;
      } else if (!e.off_road && !e.red_light && !e.stop_line) {
        worst_clean = std::min(worst_clean, ret);
        ++clean;
      }
    }
  }
  ASSERT_GT(collided, 3);
  ASSERT_GT(clean, 3);
  EXPECT_LT(best_collision, worst_clean) << collided << " collision and " << clean << " clean episodes";
  // Above the limit: no more progress reward than at the limit (same steps, no events: the reward
  // differs by the comfort term only, which is 0 at constant speed).
  auto constant_speed_return = [&](double speed_factor) {
    SimOptions q = o;
    q.episode_steps = 60;
    FakeOptions none;
    none.num_cars = 0;
    none.num_pedestrians = 0;
    auto s = Make(q, none);
    auto r = s->Reset({"fake", 1});
    EXPECT_TRUE(r.ok());
    const double target = speed_factor * r->scene.ego[scene::kEgoAllowedSpeed];
    // Reach the target speed, hold it two steps (no jerk left), then sum five steps' rewards.
    double ret = 0;
    int steady = 0;
    for (int t = 0; t < 55 && steady < 7; ++t) {
      const double v = r->scene.ego[scene::kEgoSpeed];
      const double a = std::abs(target - v) < 0.05 ? 0.0 : std::clamp((target - v) / q.step_s, -3.0, 2.0);
      r = s->Step({a, 0.0});
      EXPECT_TRUE(r.ok() && !r->done);
      steady = a == 0.0 ? steady + 1 : 0;
      if (steady > 2) ret += r->reward;
    }
    EXPECT_EQ(steady, 7) << "never held " << target << " m/s";
    return ret;
  };
  EXPECT_NEAR(constant_speed_return(1.5), constant_speed_return(1.0), 1e-6);
  EXPECT_GT(constant_speed_return(1.0), 0.05);
  EXPECT_NEAR(constant_speed_return(0.5), 0.5 * constant_speed_return(1.0), 1e-6);  // below the limit: proportional
}

TEST(FakeSimulator, BadInputsAreErrorsAndSimulatorStaysUsable) {
  auto sim = Make();
  EXPECT_TRUE(sim->Step({}).status().IsAborted());
  EpisodeRequest bad{"fake", 1};
  bad.ego_route = {"nowhere"};
  EXPECT_TRUE(sim->Reset(bad).status().IsNotFound());
  ASSERT_TRUE(sim->Reset({"fake", 1}).ok());
  EXPECT_TRUE(sim->Step({std::nan(""), 0}).status().IsInvalidArgument());
  EXPECT_TRUE(sim->Step({0, 5}).status().IsInvalidArgument());
  auto ok = sim->Step({0, 0});
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(ok->step, 1);  // the refused commands did not advance the episode
  auto inj = Make({}, FakeOptions{10, 10, 3});
  ASSERT_TRUE(inj->Reset({"fake", 2}).ok());
  StepResult r;
  for (int i = 0; i < 3; ++i) r = *inj->Step({});
  EXPECT_TRUE(r.done);
  EXPECT_EQ(r.done_reason, "sim_error: injected");
  EXPECT_TRUE(inj->Step({}).status().IsAborted());
  EXPECT_TRUE(inj->Reset({"fake", 2}).ok());
}

}  // namespace
}  // namespace rdar::sim
