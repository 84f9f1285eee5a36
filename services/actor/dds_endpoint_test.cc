// DdsEnvEndpoint against a stand-in sim_worker in this process (loopback DDS, the project's QoS):
// an unanswered request is written again unchanged, after first_s, then after twice that, up to
// max_s; an answer to another request is ignored; once answered, nothing more is sent. The clock
// is a FakeClock: whether a copy is written is read from the endpoint's own count at exact times,
// and the test waits only for DDS deliveries (events, with a generous time-out).
#include "services/actor/dds_endpoint.h"

#include <gtest/gtest.h>

#include "common/testing/testing.h"
#include "common/transport/msg_convert.h"

namespace rdar::actor {
namespace {

constexpr double kDeliveryS = 20;  // time-out of a delivery that must come

// The worker's side of the topics: takes commands, writes answers.
struct StandIn {
  std::unique_ptr<transport::Reader<msg::DriveCommandPubSubType>> cmd;
  std::unique_ptr<transport::Writer<msg::ObservationPubSubType>> obs;
  // Waits for the next command (false on time-out).
  bool Next(msg::DriveCommand* c) {
    for (int i = 0; i < 100; ++i) {
      if (cmd->Take(c)) return true;
      cmd->Wait(kDeliveryS / 100);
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
  auto answered = std::make_shared<WakeSignal>();
  auto ep = std::move(DdsEnvEndpoint::Create(*p, "w", "actor/0", spec, answered, clock, ResendPolicy{0.2, 0.5, count}).value());
  ASSERT_TRUE(w.obs->WaitForMatched(1, kDeliveryS) && w.cmd->WaitForMatched(1, kDeliveryS));

  EnvObservation o;
  Status err;
  ASSERT_TRUE(ep->SendStep(sim::Action{1.5, 0.01}).ok());
  // The endpoint writes once it sees both directions matched (Poll flushes), the clock standing still.
  msg::DriveCommand first;
  bool written = false;
  for (int i = 0; i < 100 && !written; ++i) {
    EXPECT_FALSE(ep->Poll(&o, &err));
    written = w.cmd->Wait(kDeliveryS / 100) && w.cmd->Take(&first);
  }
  ASSERT_TRUE(written) << "the first copy of the request never arrived";
  EXPECT_EQ(ep->resent(), 0u);
  // The first copy is not answered (as if lost). Copies follow after waits of 0.2, 0.4 (doubled),
  // 0.5 (max_s) and 0.5 s, each counted from the copy before.
  uint64_t copies = 0;
  for (double gap : {0.2, 0.4, 0.5, 0.5}) {
    clock.Advance(gap - 0.01);
    EXPECT_FALSE(ep->Poll(&o, &err));
    EXPECT_EQ(ep->resent(), copies) << "resent " << gap - 0.01 << " s after the last copy, not " << gap;
    clock.Advance(0.011);  // 1 ms past it (the fake clock's sums are not exact)
    EXPECT_FALSE(ep->Poll(&o, &err));
    EXPECT_EQ(ep->resent(), ++copies) << "no resend " << gap << " s after the last copy";
    msg::DriveCommand c;
    ASSERT_TRUE(w.Next(&c)) << "copy " << copies << " never arrived";
    EXPECT_EQ(c.request_seq(), first.request_seq());
    EXPECT_EQ(c.kind(), msg::CMD_STEP);
    EXPECT_FLOAT_EQ(c.accel(), 1.5f);
    EXPECT_FLOAT_EQ(c.curvature(), 0.01f);
  }
  EXPECT_EQ(*count, 4u);
  // An answer to an older request is ignored; the answer to this one is taken.
  msg::Observation a;
  a.worker_id("w");
  a.actor_id("actor/0");
  a.spec_hash(spec.Hash());
  a.episode_id(first.episode_id());
  transport::SceneToMsg(transport::FullSizeScene(spec), &a.scene());
  a.request_seq(first.request_seq() - 1);
  a.step(6);  // taken by mistake, it would show
  ASSERT_TRUE(w.obs->Write(a).ok());
  a.request_seq(first.request_seq());
  a.step(7);
  ASSERT_TRUE(w.obs->Write(a).ok());
  bool got = false;
  for (int i = 0; i < 100 && !got; ++i) got = ep->Poll(&o, &err) || (answered->WaitFor(kDeliveryS / 100) && ep->Poll(&o, &err));
  ASSERT_TRUE(got);
  ASSERT_TRUE(err.ok()) << err.ToString();
  EXPECT_EQ(o.step, 7);
  // Answered: nothing more is written, however long it stays quiet.
  clock.Advance(10);
  EXPECT_FALSE(ep->Poll(&o, &err));
  EXPECT_EQ(ep->resent(), 4u);
}

}  // namespace
}  // namespace rdar::actor
