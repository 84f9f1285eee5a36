// Small typed wrappers over Fast DDS 2.9: one Participant per process (QoS from the XML profile
// file, domain id and topic prefix from ExperimentOptions), Writer<T>/Reader<T> per topic with
// QoS profiles named in configs/qos/rdar_qos.xml (never QoS in code). Failures are Status values;
// write() is retried until its deadline, never ignored. With experiment.security.enabled the
// participant is created with Fast DDS's built-in DDS Security plugins and the documents of its
// enclave in the keystore (the one place participants are made, so every process gets them).
// Threading: Participant::MakeWriter/MakeReader are mutex-protected; Writer::Write and
// Reader::Take may be called from several threads (Fast DDS entities are thread-safe), but one
// sample object must not be shared by concurrent calls. Writers and readers keep the participant
// alive; everything is deleted (SHM segments released) when the last of them is destroyed.
#pragma once

#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fmt/format.h>

#include "common/core/signal.h"
#include "common/core/status.h"
#include "common/transport/experiment.h"

namespace rdar::transport {

// Topic name suffixes; the full name is "rdar/<topic_prefix>/<suffix>".
namespace topics {
inline constexpr const char* kTrajectory = "trajectory";
inline constexpr const char* kWeights = "weights";               // param_server → consumers
inline constexpr const char* kWeightsSubmit = "weights_submit";  // learner → param_server
inline constexpr const char* kThroughput = "throughput";
inline constexpr const char* kHealth = "health";
inline constexpr const char* kEvalReport = "eval_report";
inline std::string SimCommand(const std::string& worker) { return "sim/" + worker + "/cmd"; }
inline std::string SimObservation(const std::string& worker) { return "sim/" + worker + "/obs"; }
}  // namespace topics

// Writer/reader QoS profile names in the XML file.
namespace profiles {
inline constexpr const char* kParticipant = "rdar_participant";
inline constexpr const char* kTrajectoryWriter = "trajectory_writer";
inline constexpr const char* kTrajectoryReader = "trajectory_reader";
inline constexpr const char* kWeightsWriter = "weights_writer";
inline constexpr const char* kWeightsReader = "weights_reader";
inline constexpr const char* kSubmitWriter = "submit_writer";
inline constexpr const char* kSubmitReader = "submit_reader";
inline constexpr const char* kStatsWriter = "stats_writer";
inline constexpr const char* kStatsReader = "stats_reader";
inline constexpr const char* kCommandWriter = "command_writer";
inline constexpr const char* kCommandReader = "command_reader";
}  // namespace profiles

namespace detail {
// Polls `pred` every 10 ms until it holds or `timeout_s` passes; returns its last value.
template <typename Pred>
bool WaitUntil(Pred pred, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (!pred()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return true;
}

// Shared participant state; deleted (with every contained entity) when its last holder goes.
struct ParticipantCore {
  eprosima::fastdds::dds::DomainParticipant* participant = nullptr;
  eprosima::fastdds::dds::Publisher* publisher = nullptr;
  eprosima::fastdds::dds::Subscriber* subscriber = nullptr;
  std::mutex mu;
  std::map<std::string, eprosima::fastdds::dds::Topic*> topics;
  std::string prefix;
  ~ParticipantCore();
};
Status LoadProfilesOnce(const std::string& qos_file);
}  // namespace detail

template <typename PubSubT>
class Writer {
 public:
  using T = typename PubSubT::type;
  Writer(std::shared_ptr<detail::ParticipantCore> core, eprosima::fastdds::dds::DataWriter* w, std::string topic)
      : core_(std::move(core)), w_(w), topic_(std::move(topic)) {}
  ~Writer() {
    std::lock_guard<std::mutex> lock(core_->mu);
    core_->publisher->delete_datawriter(w_);
  }
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  // Writes one sample; retries while Fast DDS refuses (full KEEP_ALL history) until timeout_s.
  Status Write(const T& sample, double timeout_s = 5.0) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (true) {
      if (w_->write(const_cast<T*>(&sample))) return Status::Ok();
      if (std::chrono::steady_clock::now() >= deadline) {
        return Status::Timeout(fmt::format("write on topic '{}' refused for {:.1f} s (history full or reader stalled)",
                                           topic_, timeout_s));
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
  int matched() const {
    eprosima::fastdds::dds::PublicationMatchedStatus st;
    w_->get_publication_matched_status(st);
    return st.current_count;
  }
  bool WaitForMatched(int n, double timeout_s) const {
    return detail::WaitUntil([&] { return matched() >= n; }, timeout_s);
  }
  // Blocks until every matched reliable reader acknowledged all samples.
  Status WaitForAcks(double timeout_s) {
    eprosima::fastrtps::Duration_t d(timeout_s);
    if (w_->wait_for_acknowledgments(d) != eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK) {
      return Status::Timeout(fmt::format("topic '{}': samples not acknowledged within {:.1f} s", topic_, timeout_s));
    }
    return Status::Ok();
  }
  const std::string& topic() const { return topic_; }

 private:
  std::shared_ptr<detail::ParticipantCore> core_;
  eprosima::fastdds::dds::DataWriter* w_;
  std::string topic_;
};

template <typename PubSubT>
class Reader {
 public:
  using T = typename PubSubT::type;
  Reader(std::shared_ptr<detail::ParticipantCore> core, eprosima::fastdds::dds::DataReader* r, std::string topic)
      : core_(std::move(core)), r_(r), topic_(std::move(topic)) {}
  ~Reader() {
    if (listener_) r_->set_listener(nullptr);
    std::lock_guard<std::mutex> lock(core_->mu);
    core_->subscriber->delete_datareader(r_);
  }
  // From now on every arriving sample also notifies `signal` (from a DDS thread), so a loop that
  // polls several readers can sleep in signal->WaitFor() while none has data.
  void NotifyOnData(std::shared_ptr<WakeSignal> signal) {
    listener_ = std::make_unique<SignalListener>(std::move(signal));
    r_->set_listener(listener_.get(), eprosima::fastdds::dds::StatusMask::data_available());
  }
  Reader(const Reader&) = delete;
  Reader& operator=(const Reader&) = delete;

  // Waits up to timeout_s for an unread sample; true if one is there.
  bool Wait(double timeout_s) { return r_->wait_for_unread_message(eprosima::fastrtps::Duration_t(timeout_s)); }
  // Takes the next valid sample into *out: true if one was taken, false if none is available.
  bool Take(T* out) {
    eprosima::fastdds::dds::SampleInfo info;
    while (r_->take_next_sample(out, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK) {
      if (info.valid_data) return true;
    }
    return false;
  }
  // As Take; *writer receives the GUID of the DataWriter that wrote the sample.
  bool Take(T* out, eprosima::fastrtps::rtps::GUID_t* writer) {
    eprosima::fastdds::dds::SampleInfo info;
    while (r_->take_next_sample(out, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK) {
      if (info.valid_data) {
        *writer = info.sample_identity.writer_guid();
        return true;
      }
    }
    return false;
  }
  int matched() const {
    eprosima::fastdds::dds::SubscriptionMatchedStatus st;
    r_->get_subscription_matched_status(st);
    return st.current_count;
  }
  bool WaitForMatched(int n, double timeout_s) const {
    return detail::WaitUntil([&] { return matched() >= n; }, timeout_s);
  }
  const std::string& topic() const { return topic_; }

 private:
  struct SignalListener final : eprosima::fastdds::dds::DataReaderListener {
    explicit SignalListener(std::shared_ptr<WakeSignal> s) : signal(std::move(s)) {}
    void on_data_available(eprosima::fastdds::dds::DataReader*) override { signal->Notify(); }
    std::shared_ptr<WakeSignal> signal;
  };
  std::shared_ptr<detail::ParticipantCore> core_;
  eprosima::fastdds::dds::DataReader* r_;
  std::string topic_;
  std::unique_ptr<SignalListener> listener_;
};

class Participant {
 public:
  // Creates the process's participant named `name` (e.g. "learner/0") on the experiment's domain.
  static Result<std::unique_ptr<Participant>> Create(const ExperimentOptions& options, const std::string& name);

  // This participant's GUID (its prefix is shared by every writer it creates).
  eprosima::fastrtps::rtps::GUID_t guid() const { return core_->participant->guid(); }

  // Full DDS topic name of a suffix: "rdar/<prefix>/<suffix>".
  std::string TopicName(const std::string& suffix) const { return "rdar/" + core_->prefix + "/" + suffix; }

  template <typename PubSubT>
  Result<std::unique_ptr<Writer<PubSubT>>> MakeWriter(const std::string& suffix, const std::string& profile) {
    std::lock_guard<std::mutex> lock(core_->mu);
    RDAR_ASSIGN_OR_RETURN(auto* topic, TopicLocked<PubSubT>(suffix));
    auto* w = core_->publisher->create_datawriter_with_profile(topic, profile);
    if (!w) return Status::InvalidArgument(fmt::format("cannot create writer for '{}' with QoS profile '{}' (missing or invalid profile?)", topic->get_name(), profile));
    return std::make_unique<Writer<PubSubT>>(core_, w, topic->get_name());
  }

  template <typename PubSubT>
  Result<std::unique_ptr<Reader<PubSubT>>> MakeReader(const std::string& suffix, const std::string& profile) {
    std::lock_guard<std::mutex> lock(core_->mu);
    RDAR_ASSIGN_OR_RETURN(auto* topic, TopicLocked<PubSubT>(suffix));
    auto* r = core_->subscriber->create_datareader_with_profile(topic, profile);
    if (!r) return Status::InvalidArgument(fmt::format("cannot create reader for '{}' with QoS profile '{}' (missing or invalid profile?)", topic->get_name(), profile));
    return std::make_unique<Reader<PubSubT>>(core_, r, topic->get_name());
  }

 private:
  explicit Participant(std::shared_ptr<detail::ParticipantCore> core) : core_(std::move(core)) {}

  template <typename PubSubT>
  Result<eprosima::fastdds::dds::Topic*> TopicLocked(const std::string& suffix) {
    const std::string name = TopicName(suffix);
    auto it = core_->topics.find(name);
    if (it != core_->topics.end()) return it->second;
    eprosima::fastdds::dds::TypeSupport type(new PubSubT());
    if (!core_->participant->find_type(type.get_type_name()).get()) {
      if (type.register_type(core_->participant) != eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK) {
        return Status::Internal(fmt::format("cannot register type '{}'", type.get_type_name()));
      }
    }
    auto* topic = core_->participant->create_topic(name, type.get_type_name(), eprosima::fastdds::dds::TOPIC_QOS_DEFAULT);
    if (!topic) return Status::Internal(fmt::format("cannot create topic '{}'", name));
    core_->topics[name] = topic;
    return topic;
  }

  std::shared_ptr<detail::ParticipantCore> core_;
};

}  // namespace rdar::transport
