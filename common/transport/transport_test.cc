#include <chrono>
#include <csignal>
#include <thread>

#include <gtest/gtest.h>

#include <fastdds/rtps/common/SerializedPayload.h>

#include "common/testing/testing.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"

namespace rdar::transport {
namespace {

template <typename P>
typename P::type RoundTrip(const typename P::type& in) {
  P pst;
  const uint32_t size = pst.getSerializedSizeProvider(const_cast<typename P::type*>(&in))();
  eprosima::fastrtps::rtps::SerializedPayload_t payload(size);
  EXPECT_TRUE(pst.serialize(const_cast<typename P::type*>(&in), &payload));
  typename P::type out;
  EXPECT_TRUE(pst.deserialize(&payload, &out));
  return out;
}

scene::Scene FullScene(const scene::SceneSpec& spec, int seed) {
  scene::Scene s = scene::Scene::Empty(spec);
  for (size_t i = 0; i < s.ego.size(); ++i) s.ego[i] = 0.5f * seed + i;
  for (int a = 0; a < spec.max_agents; ++a) {
    s.agent_mask[a] = 1;
    s.agent_ids[a] = seed * 1000 + a;
    for (int f = 0; f < spec.agent_dim(); ++f) s.agent(a, spec.agent_dim())[f] = 0.01f * (a + f + seed);
  }
  for (size_t i = 0; i < s.road.size(); ++i) s.road[i] = 0.001f * i;
  for (auto& m : s.road_mask) m = 1;
  for (size_t i = 0; i < s.route.size(); ++i) s.route[i] = 2.f * i;
  for (auto& m : s.route_mask) m = 1;
  return s;
}

TEST(IdlRoundTrip, EveryType) {
  msg::DriveCommand c;
  c.worker_id("w1"); c.actor_id("a0"); c.kind(msg::CMD_STEP); c.request_seq(7); c.episode_id(3);
  c.scenario_seed(11); c.scenario_set("train"); c.accel(-1.5f); c.curvature(0.02f);
  EXPECT_EQ(RoundTrip<msg::DriveCommandPubSubType>(c), c);

  scene::SceneSpec spec;
  msg::Observation o;
  o.worker_id("w1"); o.request_seq(7); o.step(4); o.spec_hash(spec.Hash()); o.reward(0.25f); o.done(true);
  o.done_reason("collision"); o.events().collision(true); o.events().comfort(0.8f);
  SceneToMsg(FullScene(spec, 1), &o.scene());
  auto o2 = RoundTrip<msg::ObservationPubSubType>(o);
  EXPECT_EQ(o2, o);
  scene::Scene back;
  ASSERT_TRUE(SceneFromMsg(o2.scene(), spec, &back).ok());
  EXPECT_EQ(back.agents, FullScene(spec, 1).agents);

  msg::Throughput t;
  t.role("actor"); t.id("0"); t.pid(5); t.seq(9); t.uptime_s(1.5);
  msg::Metric m; m.name("env_steps_per_s"); m.value(123.5);
  t.metrics().push_back(m);
  EXPECT_EQ(RoundTrip<msg::ThroughputPubSubType>(t), t);

  msg::Health h;
  h.role("sim_worker"); h.id("3"); h.state(msg::HEALTH_DEGRADED); h.message("slow"); h.owner("actor/0");
  EXPECT_EQ(RoundTrip<msg::HealthPubSubType>(h), h);

  msg::EvalReport e;
  e.evaluator_id("e0"); e.policy_version(12); e.method("rdar"); e.k(10); e.episodes(200);
  msg::MetricCI ci; ci.name("collision_rate"); ci.value(0.05); ci.ci_low(0.02); ci.ci_high(0.09); ci.count(200);
  e.metrics().push_back(ci);
  EXPECT_EQ(RoundTrip<msg::EvalReportPubSubType>(e), e);
}

TEST(IdlRoundTrip, EightMegabyteSnapshot) {
  std::vector<float> p(2 * 1024 * 1024);
  for (size_t i = 0; i < p.size(); ++i) p[i] = std::sin(0.001f * i);
  auto s = MakeSnapshot("rdar_c", 0x1234, 5, p, "learner/0", 99);
  auto s2 = RoundTrip<msg::WeightSnapshotPubSubType>(s);
  EXPECT_EQ(s2.params().size(), p.size());
  EXPECT_EQ(s2, s);
  EXPECT_TRUE(VerifySnapshot(s2, 0x1234).ok());
  EXPECT_TRUE(VerifySnapshot(s2, 0x9999).IsMismatch());
  s2.params()[17] += 1.f;
  EXPECT_TRUE(VerifySnapshot(s2).IsCorruption());
}

TEST(IdlRoundTrip, Trajectory32x128) {
  scene::SceneSpec spec;
  const int T = 32, kmax = 20;
  msg::Trajectory tr;
  tr.actor_id("actor/1"); tr.trajectory_seq(3); tr.policy_version(8); tr.arch_hash(77); tr.spec_hash(spec.Hash());
  tr.unroll_length(T); tr.k_max(kmax);
  for (int t = 0; t <= T; ++t) {
    msg::SceneTensors st;
    SceneToMsg(FullScene(spec, t), &st);
    tr.scenes().push_back(st);
  }
  for (int t = 0; t < T; ++t) {
    tr.k().push_back(10);
    for (int j = 0; j < kmax; ++j) tr.sample_idx().push_back(j < 10 ? (t + j) % spec.max_agents : -1);
    tr.behaviour_logp().push_back(-3.f - t);
    tr.reward().push_back(0.1f * t);
    tr.done().push_back(t == T - 1);
    tr.episode_id().push_back(1);
  }
  auto tr2 = RoundTrip<msg::TrajectoryPubSubType>(tr);
  EXPECT_EQ(tr2, tr);
  EXPECT_EQ(tr2.scenes().size(), static_cast<size_t>(T + 1));
  EXPECT_EQ(tr2.scenes()[T].agents().size(), static_cast<size_t>(spec.max_agents * spec.agent_dim()));
}

TEST(SceneFromMsg, RefusesWrongSizes) {
  scene::SceneSpec spec;
  msg::SceneTensors st;
  SceneToMsg(FullScene(spec, 2), &st);
  st.agents().pop_back();
  scene::Scene s;
  Status r = SceneFromMsg(st, spec, &s);
  EXPECT_TRUE(r.IsMismatch()) << r;
}

TEST(Participant, BadQosFileAndProfile) {
  ExperimentOptions ex = testing::LoopbackExperiment("badqos");
  ex.qos_file = "/nonexistent/qos.xml";
  auto p = Participant::Create(ex, "t");
  ASSERT_FALSE(p.ok());
  EXPECT_TRUE(p.status().IsNotFound()) << p.status();
  ex.qos_file = "";
  ex.topic_prefix = "bad prefix!";
  EXPECT_TRUE(Participant::Create(ex, "t").status().IsInvalidArgument());
}

TEST(Participant, InitialPeersAreIPv4AddressesWithoutADiscoveryServer) {
  ExperimentOptions ex = testing::LoopbackExperiment("peers");
  ex.initial_peers = "127.0.0.1,10.0.0.300";
  Status st = ex.Validate();
  EXPECT_TRUE(st.IsInvalidArgument()) << st;
  EXPECT_NE(st.message().find("'10.0.0.300'"), std::string::npos) << st;
  ex.initial_peers = "127.0.0.1";
  ex.discovery_server = "127.0.0.1:11811";
  EXPECT_TRUE(ex.Validate().IsInvalidArgument());
  ex.discovery_server = "";
  ex.initial_peers_ids = 0;
  st = ex.Validate();
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("experiment.initial_peers_ids"), std::string::npos) << st;
  ex.initial_peers_ids = 4;
  EXPECT_TRUE(ex.Validate().ok()) << ex.Validate();
  EXPECT_EQ(SplitInitialPeers("10.0.0.1,,127.0.0.1"), (std::vector<std::string>{"10.0.0.1", "127.0.0.1"}));
}

TEST(Participant, InProcessReliableDeliveryAndCleanup) {
  ExperimentOptions ex = testing::LoopbackExperiment("inproc");
  {
    auto p = Participant::Create(ex, "test");
    ASSERT_TRUE(p.ok()) << p.status();
    EXPECT_TRUE((*p)->MakeWriter<msg::HealthPubSubType>("health", "no_such_profile").status().IsInvalidArgument());
    auto w = (*p)->MakeWriter<msg::HealthPubSubType>(topics::kHealth, profiles::kStatsWriter);
    auto r = (*p)->MakeReader<msg::HealthPubSubType>(topics::kHealth, profiles::kStatsReader);
    ASSERT_TRUE(w.ok() && r.ok());
    ASSERT_TRUE((*w)->WaitForMatched(1, 5));
    for (int i = 0; i < 5; ++i) {
      msg::Health h;
      h.id(std::to_string(i));
      ASSERT_TRUE((*w)->Write(h).ok());
    }
    int got = 0;
    msg::Health h;
    for (int tries = 0; tries < 100 && got < 5; ++tries) {
      (*r)->Wait(0.05);
      while ((*r)->Take(&h)) EXPECT_EQ(h.id(), std::to_string(got++));
    }
    EXPECT_EQ(got, 5);
    EXPECT_EQ((*p)->TopicName("health"), "rdar/" + ex.topic_prefix + "/health");
  }
}

// Two processes: a writer publishes v1..v5 to the TRANSIENT_LOCAL weights topic; a reader that
// joins afterwards receives v5 and only v5.
TEST(TwoProcesses, LateJoinerGetsOnlyLatestSnapshot) {
  ExperimentOptions ex = testing::LoopbackExperiment("late");
  const std::string dir = ex.run_dir;
  const std::string common = "--domain=" + std::to_string(ex.domain_id);
  testing::ChildProcess writer({testing::BinaryPath("rdar_dds_peer"), "--mode=publish-weights", common,
                                "--prefix=" + ex.topic_prefix, "--count=5", "--params=250000", "--readers=0",
                                "--hold-s=30"},
                               dir + "/writer.log");
  ASSERT_TRUE(writer.started());
  for (int i = 0; i < 200 && writer.ReadLog().find("published 5") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_NE(writer.ReadLog().find("published 5"), std::string::npos) << writer.ReadLog();
  testing::ChildProcess reader({testing::BinaryPath("rdar_dds_peer"), "--mode=read-weights", common,
                                "--prefix=" + ex.topic_prefix, "--count=5", "--timeout-s=15"},
                               dir + "/reader.log");
  EXPECT_EQ(reader.Wait(30), 0) << reader.ReadLog();
  const std::string log = reader.ReadLog();
  EXPECT_NE(log.find("version 5 params 250000 ok 1"), std::string::npos) << log;
  EXPECT_NE(log.find("received 1"), std::string::npos) << log;
  for (int v = 1; v <= 4; ++v) EXPECT_EQ(log.find("version " + std::to_string(v) + " "), std::string::npos) << log;
  EXPECT_EQ(writer.Stop(SIGTERM, 10), 0) << writer.ReadLog();
}

}  // namespace
}  // namespace rdar::transport
