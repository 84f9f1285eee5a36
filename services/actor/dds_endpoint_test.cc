// DdsEnvEndpoint against a stand-in sim_worker in this process (loopback DDS, the project's QoS):
// an unanswered request is written again unchanged, after first_s, then after twice that, up to
// max_s; an answer to another request is ignored; once answered, nothing more is sent. The clock
// is a FakeClock, so the resend times are exact and the test waits only for DDS delivery.
#include "services/actor/dds_endpoint.h"

#include <chrono>
#include <thread>

#include <gtest/gtest.h>

#include "common/testing/testing.h"
#include "common/transport/msg_convert.h"

namespace rdar::actor {
namespace {

// The worker's side of the topics: takes commands, writes answers.
struct StandIn {
  std::unique_ptr<transport::Reader<msg::DriveCommandPubSubType>> cmd;
  std::unique_ptr<transport::Writer<msg::ObservationPubSubType>> obs;
  // The next command to arrive within timeout_s (false if none).
  bool Next(msg::DriveCommand* c, double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      if (cmd->Take(c)) return true;
      cmd->Wait(0.02);
    }
    return false;
  }
};

TEST(DdsEnvEndpoint, ResendsAnUnansweredRequestUnchangedWithADoublingWait) {
  const auto ex = testing::LoopbackExperiment("dds_endpoint");
  auto p = std::move(transport::Participant::Create(ex, "test/actor").value());
  auto q = std::move(transport::Participant::Create(ex, "test/worker").value());
  StandIn w;
  w.cmd = std::move(q->MakeReader<msg::DriveCommandPubSubType>(transport::topics::SimCommand("w"),
                                                                transport::profiles::kCommandReader).value());
  w.obs = std::move(q->MakeWriter<msg::ObservationPubSubType>(transport::topics::SimObservation("w"),
                                                               transport::profiles::kCommandWriter).value());
  const scene::SceneSpec spec;
  FakeClock clock;
  auto count = std::make_shared<uint64_t>(0);
  auto ep = std::move(DdsEnvEndpoint::Create(*p, "w", "actor/0", spec, nullptr, clock, ResendPolicy{0.2, 0.5, count}).value());
  ASSERT_TRUE(w.obs->WaitForMatched(1, 20) && w.cmd->WaitForMatched(1, 20));

  EnvObservation o;
  Status err;
  ASSERT_TRUE(ep->SendStep(sim::Action{1.5, 0.01}).ok());
  while (!ep->Poll(&o, &err) && w.cmd->matched() && ep->PendingSeconds() >= 0) {
    msg::DriveCommand first;
    if (w.Next(&first, 0.05)) {
      // The first copy: not answered (as if lost). Copies follow after waits of 0.2, 0.4 (doubled),
      // 0.5 (max_s) and 0.5 s, each counted from the copy before.
      const double gaps[] = {0.2, 0.4, 0.5, 0.5};
      for (double gap : gaps) {
        clock.Advance(gap - 0.01);
        EXPECT_FALSE(ep->Poll(&o, &err));
        msg::DriveCommand c;
        EXPECT_FALSE(w.Next(&c, 0.3)) << "resent " << gap - 0.01 << " s after the last copy, not " << gap;
        clock.Advance(0.011);  // 1 ms past it (the fake clock's sums are not exact)
        EXPECT_FALSE(ep->Poll(&o, &err));
        ASSERT_TRUE(w.Next(&c, 5)) << "no resend " << gap << " s after the last copy";
        EXPECT_EQ(c.request_seq(), first.request_seq());
        EXPECT_EQ(c.kind(), msg::CMD_STEP);
        EXPECT_FLOAT_EQ(c.accel(), 1.5f);
        EXPECT_FLOAT_EQ(c.curvature(), 0.01f);
      }
      EXPECT_EQ(ep->resent(), 4u);
      EXPECT_EQ(*count, 4u);
      // An answer to an older request is ignored; the answer to this one is taken.
      msg::Observation a;
      a.worker_id("w");
      a.actor_id("actor/0");
      a.spec_hash(spec.Hash());
      a.episode_id(first.episode_id());
      a.step(7);
      transport::SceneToMsg(transport::FullSizeScene(spec), &a.scene());
      a.request_seq(first.request_seq() - 1);
      ASSERT_TRUE(w.obs->Write(a).ok());
      a.request_seq(first.request_seq());
      ASSERT_TRUE(w.obs->Write(a).ok());
      const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
      bool got = false;
      while (!got && std::chrono::steady_clock::now() < end) {
        got = ep->Poll(&o, &err);
        if (!got) std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      ASSERT_TRUE(got);
      ASSERT_TRUE(err.ok()) << err.ToString();
      EXPECT_EQ(o.step, 7);
      // Answered: no further copy, however long it stays quiet.
      clock.Advance(10);
      EXPECT_FALSE(ep->Poll(&o, &err));
      msg::DriveCommand c;
      EXPECT_FALSE(w.Next(&c, 0.3));
      EXPECT_EQ(ep->resent(), 4u);
      return;
    }
  }
  FAIL() << "the first copy of the request never arrived";
}

}  // namespace
}  // namespace rdar::actor
