#include "common/transport/dds.h"

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/rtps/attributes/ServerAttributes.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>
#include <fastrtps/xmlparser/XMLProfileManager.h>

#include <algorithm>
#include <filesystem>

#include "common/core/log.h"

namespace rdar::transport {

using eprosima::fastdds::dds::DomainParticipantFactory;
using eprosima::fastrtps::types::ReturnCode_t;

namespace {

// The DDS Security properties of participant `name` (Fast DDS built-in plugins), from its enclave
// folder in the keystore; NotFound naming the first missing file.
Status AddSecurityProperties(const ExperimentOptions& options, const std::string& name,
                             eprosima::fastdds::dds::DomainParticipantQos* qos) {
  const std::string dir = EnclaveDir(options, name);
  const std::pair<const char*, const char*> files[] = {
      {"dds.sec.auth.builtin.PKI-DH.identity_ca", "identity_ca.cert.pem"},
      {"dds.sec.auth.builtin.PKI-DH.identity_certificate", "cert.pem"},
      {"dds.sec.auth.builtin.PKI-DH.private_key", "key.pem"},
      {"dds.sec.access.builtin.Access-Permissions.permissions_ca", "permissions_ca.cert.pem"},
      {"dds.sec.access.builtin.Access-Permissions.governance", "governance.p7s"},
      {"dds.sec.access.builtin.Access-Permissions.permissions", "permissions.p7s"},
  };
  auto& props = qos->properties().properties();
  props.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
  props.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
  props.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
  for (const auto& [prop, file] : files) {
    const std::string path = std::filesystem::absolute(std::filesystem::path(dir) / file).string();
    if (!std::filesystem::exists(path)) {
      return Status::NotFound(fmt::format(
          "experiment.security is on but '{}' does not exist (participant '{}', enclave folder '{}'): "
          "create the keystore with deploy/rdar keystore CONFIG", path, name, dir));
    }
    props.emplace_back(prop, "file://" + path);  // Fast DDS takes file:// URIs (then the absolute path)
  }
  return Status::Ok();
}

}  // namespace

namespace detail {

ParticipantCore::~ParticipantCore() {
  if (!participant) return;
  participant->delete_contained_entities();
  DomainParticipantFactory::get_instance()->delete_participant(participant);
}

Status LoadProfilesOnce(const std::string& qos_file) {
  static std::mutex mu;
  static std::string loaded;
  std::lock_guard<std::mutex> lock(mu);
  if (loaded == qos_file) return Status::Ok();
  if (!loaded.empty()) {
    return Status::InvalidArgument(fmt::format("QoS profiles '{}' already loaded; cannot also load '{}'", loaded, qos_file));
  }
  if (DomainParticipantFactory::get_instance()->load_XML_profiles_file(qos_file) != ReturnCode_t::RETCODE_OK) {
    return Status::Corruption(fmt::format("QoS profile file '{}' could not be loaded (XML error?)", qos_file));
  }
  loaded = qos_file;
  return Status::Ok();
}

}  // namespace detail

Result<std::unique_ptr<Participant>> Participant::Create(const ExperimentOptions& options, const std::string& name) {
  RDAR_RETURN_IF_ERROR(options.Validate());
  const std::string qos_file = ResolveQosFile(options);
  RDAR_RETURN_IF_ERROR(detail::LoadProfilesOnce(qos_file));
  auto* factory = DomainParticipantFactory::get_instance();
  eprosima::fastdds::dds::DomainParticipantQos qos;
  if (factory->get_participant_qos_from_profile(profiles::kParticipant, qos) != ReturnCode_t::RETCODE_OK) {
    return Status::NotFound(fmt::format("QoS file '{}' has no participant profile '{}'", qos_file, profiles::kParticipant));
  }
  qos.name(name);
  if (options.security.enabled) RDAR_RETURN_IF_ERROR(AddSecurityProperties(options, name, &qos));
  if (options.network != "loopback") {
    // The profile's UDP transport is the loopback one; the other comes from the same file.
    const std::string id = UdpTransportId(options.network);
    auto udp = eprosima::fastrtps::xmlparser::XMLProfileManager::getTransportById(id);
    if (!udp) return Status::NotFound(fmt::format("QoS file '{}' has no transport '{}' (experiment.network: {})", qos_file, id, options.network));
    bool replaced = false;
    for (auto& t : qos.transport().user_transports) {
      if (dynamic_cast<eprosima::fastdds::rtps::UDPv4TransportDescriptor*>(t.get())) {
        t = udp;
        replaced = true;
      }
    }
    if (!replaced) qos.transport().user_transports.push_back(udp);
  }
  {
    // experiment.shared_memory decides, whatever the profile lists: a SIGKILLed writer can leave a
    // peer's SHM port locked for good in Fast DDS 2.9.1 (see ExperimentOptions::shared_memory).
    auto& ts = qos.transport().user_transports;
    ts.erase(std::remove_if(ts.begin(), ts.end(), [](const auto& t) {
               return dynamic_cast<eprosima::fastdds::rtps::SharedMemTransportDescriptor*>(t.get()) != nullptr;
             }), ts.end());
    if (options.shared_memory) {
      auto shm = eprosima::fastrtps::xmlparser::XMLProfileManager::getTransportById(kShmTransportId);
      if (!shm) {
        return Status::NotFound(fmt::format("QoS file '{}' has no transport '{}' (experiment.shared_memory: true)", qos_file,
                                            kShmTransportId));
      }
      ts.push_back(shm);
    }
  }
  if (!options.discovery_server.empty()) {
    // Client of a Fast DDS discovery server (server id 0's well-known GUID prefix).
    const auto colon = options.discovery_server.rfind(':');
    const std::string ip = options.discovery_server.substr(0, colon);
    const int port = std::atoi(options.discovery_server.c_str() + colon + 1);
    eprosima::fastrtps::rtps::RemoteServerAttributes server;
    server.ReadguidPrefix("44.53.00.5f.45.50.52.4f.53.49.4d.41");
    eprosima::fastrtps::rtps::Locator_t loc;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(loc, ip);
    loc.port = static_cast<uint32_t>(port);
    server.metatrafficUnicastLocatorList.push_back(loc);
    auto& disc = qos.wire_protocol().builtin.discovery_config;
    disc.discoveryProtocol = eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT;
    disc.m_DiscoveryServers.push_back(server);
  }
  if (!options.initial_peers.empty()) {
    // Simple discovery announced by unicast to participant ids 0..initial_peers_ids-1 of each peer
    // host (their metatraffic unicast ports on this domain), replacing the profile's initial peers.
    auto& builtin = qos.wire_protocol().builtin;
    builtin.initialPeersList.clear();
    const auto& pp = qos.wire_protocol().port;  // the RTPS port formula: PB + DG·domain + d1 + PG·id
    const uint32_t first_port = pp.portBase + pp.domainIDGain * options.domain_id + pp.offsetd1;
    for (const std::string& ip : SplitInitialPeers(options.initial_peers)) {
      for (int p = 0; p < options.initial_peers_ids; ++p) {
        eprosima::fastrtps::rtps::Locator_t loc;
        eprosima::fastrtps::rtps::IPLocator::setIPv4(loc, ip);
        const uint32_t port = first_port + pp.participantIDGain * p;
        if (port > 65535) break;  // ids past the last UDP port of this domain do not exist
        loc.port = port;
        builtin.initialPeersList.push_back(loc);
      }
    }
  }
  auto core = std::make_shared<detail::ParticipantCore>();
  core->prefix = options.topic_prefix;
  core->participant = factory->create_participant(options.domain_id, qos);
  if (!core->participant) {
    return Status::Unavailable(fmt::format("cannot create DDS participant '{}' on domain {} (profile '{}' in '{}'{})",
                                           name, options.domain_id, profiles::kParticipant, qos_file,
                                           options.security.enabled ? ", security from " + EnclaveDir(options, name) +
                                                                          ": see the Fast DDS log for the refused document"
                                                                    : ""));
  }
  core->publisher = core->participant->create_publisher(eprosima::fastdds::dds::PUBLISHER_QOS_DEFAULT);
  core->subscriber = core->participant->create_subscriber(eprosima::fastdds::dds::SUBSCRIBER_QOS_DEFAULT);
  if (!core->publisher || !core->subscriber) return Status::Internal("cannot create DDS publisher/subscriber");
  log::Debug("participant '{}' on domain {} with topics rdar/{}/*", name, options.domain_id, options.topic_prefix);
  return std::unique_ptr<Participant>(new Participant(std::move(core)));
}

}  // namespace rdar::transport
