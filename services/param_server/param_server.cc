// param_server: serves the latest weight snapshot of an experiment. Thin DDS adapter over
// ParamStore: submitted snapshots (topic weights_submit) are verified, checkpointed and
// republished on the TRANSIENT_LOCAL weights topic, so late joiners get the latest at once; the
// latest submitted again by its producer is served again (a reader that lost it gets it).
#include <filesystem>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/service/reporter.h"
#include "common/service/service.h"
#include "common/transport/msg_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/param_server/param_store.h"

namespace rdar::param_server {
namespace {

class ParamServerService final : public service::Service {
 public:
  static Result<std::unique_ptr<service::Service>> Build(service::ServiceContext& ctx) {
    ParamStoreOptions opt;
    RDAR_RETURN_IF_ERROR(opt.LoadFrom(*ctx.section));
    if (opt.checkpoint_dir.empty()) {
      opt.checkpoint_dir = (std::filesystem::path(ctx.experiment.run_dir) / "weights").string();
    }
    RDAR_RETURN_IF_ERROR(ctx.section->Finish());
    Status v = opt.Validate();
    if (!v.ok()) return v.WithContext(ctx.config_path);

    auto svc = std::unique_ptr<ParamServerService>(new ParamServerService(opt));
    std::vector<std::string> refusals;
    RDAR_RETURN_IF_ERROR(svc->store_.Restore(&refusals));
    RDAR_ASSIGN_OR_RETURN(svc->participant_, transport::Participant::Create(ctx.experiment, ctx.name()));
    RDAR_ASSIGN_OR_RETURN(svc->submit_, svc->participant_->MakeReader<msg::WeightSnapshotPubSubType>(
                                            transport::topics::kWeightsSubmit, transport::profiles::kSubmitReader));
    RDAR_ASSIGN_OR_RETURN(svc->weights_, svc->participant_->MakeWriter<msg::WeightSnapshotPubSubType>(
                                             transport::topics::kWeights, transport::profiles::kWeightsWriter));
    RDAR_ASSIGN_OR_RETURN(svc->reporter_, service::Reporter::Create(*svc->participant_, ctx.role, ctx.id));
    return std::unique_ptr<service::Service>(std::move(svc));
  }

  Status Run(const service::StopFlag& stop) override {
    if (auto latest = store_.Latest()) RDAR_RETURN_IF_ERROR(Publish(*latest));
    msg::WeightSnapshot in;  // reused: large samples are costly to allocate
    while (!stop.requested()) {
      if (submit_->Wait(0.1)) {
        while (submit_->Take(&in)) {
          WeightSnapshotData s = transport::SnapshotFromMsg(in);
          reporter_->Count("bytes_in", static_cast<double>(s.params.size() * sizeof(float)));
          const auto before = store_.counters();
          Status st = store_.Submit(s);
          if (!st.ok()) {
            log::Warn("snapshot from '{}' rejected: {}", s.producer, st.ToString());
            const auto after = store_.counters();
            const char* reason = after.rejected_checksum > before.rejected_checksum ? "checksum"
                                 : after.rejected_arch > before.rejected_arch       ? "arch"
                                 : after.rejected_size > before.rejected_size       ? "size"
                                 : after.rejected_stale > before.rejected_stale     ? "version"
                                                                                    : "other";
            reporter_->Count("refused", 1);
            reporter_->Count(std::string("refused_") + reason, 1);
            continue;
          }
          if (store_.counters().repeats > before.repeats) {
            // Its producer sent it again: a reader may have missed it. Served again as stored.
            reporter_->Count("repeats", 1);
            log::Info("'{}' v{} submitted again by '{}': serving it again", s.model_name, s.version, s.producer);
            RDAR_RETURN_IF_ERROR(Publish(*store_.Latest()));
            continue;
          }
          RDAR_RETURN_IF_ERROR(Publish(s));
        }
      }
      const auto c = store_.counters();
      const auto latest = store_.Latest();
      reporter_->Set("version", latest ? static_cast<double>(latest->version) : 0.0);
      reporter_->Set("accepted", static_cast<double>(c.accepted));
      reporter_->Set("rejected", static_cast<double>(c.rejected_checksum + c.rejected_arch + c.rejected_stale + c.rejected_size));
      reporter_->Set("readers", weights_->matched());
      Status r = reporter_->MaybeReport(store_.options().report_period_s,
                                        c.refused_files ? msg::HEALTH_DEGRADED : msg::HEALTH_OK,
                                        c.refused_files ? "refused corrupted checkpoint(s) at start" : "");
      if (!r.ok()) log::Debug("stats not published: {}", r.ToString());
    }
    return Status::Ok();
  }

 private:
  explicit ParamServerService(ParamStoreOptions opt) : store_(std::move(opt)) {}

  Status Publish(const WeightSnapshotData& s) {
    transport::SnapshotToMsg(s, &out_);
    RDAR_RETURN_IF_ERROR(weights_->Write(out_, 10.0));
    reporter_->Count("snapshots_out", 1);
    reporter_->Count("bytes_out", static_cast<double>(s.params.size() * sizeof(float)));
    log::Info("serving '{}' v{} ({} params)", s.model_name, s.version, s.params.size());
    return Status::Ok();
  }

  ParamStore store_;
  msg::WeightSnapshot out_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<transport::Reader<msg::WeightSnapshotPubSubType>> submit_;
  std::unique_ptr<transport::Writer<msg::WeightSnapshotPubSubType>> weights_;
  std::unique_ptr<service::Reporter> reporter_;
};

}  // namespace
}  // namespace rdar::param_server

int main(int argc, char** argv) {
  return rdar::service::ServiceMain(
      argc, argv,
      {"param_server",
       "RDAR parameter server: keeps weight versions, writes checkpoints, serves the latest to every "
       "actor and evaluator (late joiners included), restores from its checkpoint folder on restart.",
       nullptr, &rdar::param_server::ParamServerService::Build});
}
