#include "common/transport/experiment.h"

#include <arpa/inet.h>

#include <cstdlib>
#include <filesystem>

#include <fmt/format.h>

#ifndef RDAR_DEFAULT_QOS_FILE
#define RDAR_DEFAULT_QOS_FILE ""
#endif

namespace rdar::transport {

Status ExperimentOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("domain_id", &domain_id));
  RDAR_RETURN_IF_ERROR(s.Read("topic_prefix", &topic_prefix));
  RDAR_RETURN_IF_ERROR(s.Read("qos_file", &qos_file));
  RDAR_RETURN_IF_ERROR(s.Read("discovery_server", &discovery_server));
  RDAR_RETURN_IF_ERROR(s.Read("initial_peers", &initial_peers));
  RDAR_RETURN_IF_ERROR(s.Read("initial_peers_ids", &initial_peers_ids));
  RDAR_RETURN_IF_ERROR(s.Read("network", &network));
  RDAR_RETURN_IF_ERROR(s.Read("shared_memory", &shared_memory));
  RDAR_RETURN_IF_ERROR(s.Read("run_dir", &run_dir));
  RDAR_ASSIGN_OR_RETURN(ConfigSection sec, s.Section("security"));
  RDAR_RETURN_IF_ERROR(security.LoadFrom(sec));
  RDAR_RETURN_IF_ERROR(sec.Finish());
  if (!qos_file.empty() && std::filesystem::path(qos_file).is_relative()) {
    qos_file = (std::filesystem::path(s.file()).parent_path() / qos_file).lexically_normal().string();
  }
  return Status::Ok();
}

Status ExperimentOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("experiment.domain_id", domain_id, 0, 232));
  RDAR_RETURN_IF_ERROR(CheckNonEmpty("experiment.topic_prefix", topic_prefix));
  for (char c : topic_prefix) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-')) {
      return Status::InvalidArgument(fmt::format(
          "key 'experiment.topic_prefix' = '{}': only letters, digits, '_' and '-' are allowed", topic_prefix));
    }
  }
  if (network != "loopback" && network != "any") {
    return Status::InvalidArgument(fmt::format("key 'experiment.network' = '{}': expected loopback | any", network));
  }
  std::string q = ResolveQosFile(*this);
  if (std::filesystem::path(q).filename() == "rdar_qos_network.xml" && !std::filesystem::exists(q)) {
    return Status::NotFound(fmt::format(
        "key 'experiment.qos_file': '{}' no longer exists: configs/qos/rdar_qos.xml holds both transports; "
        "drop qos_file and set 'experiment.network: any'", q));
  }
  if (q.empty() || !std::filesystem::exists(q)) {
    return Status::NotFound(fmt::format("key 'experiment.qos_file': QoS profile file '{}' does not exist", q));
  }
  if (!discovery_server.empty() && discovery_server.find(':') == std::string::npos) {
    return Status::InvalidArgument(fmt::format(
        "key 'experiment.discovery_server' = '{}': expected IP:PORT", discovery_server));
  }
  if (!initial_peers.empty()) {
    if (!discovery_server.empty()) {
      return Status::InvalidArgument(fmt::format(
          "key 'experiment.initial_peers' = '{}': not together with experiment.discovery_server ('{}'): choose one",
          initial_peers, discovery_server));
    }
    for (const std::string& ip : SplitInitialPeers(initial_peers)) {
      in_addr a{};
      if (inet_pton(AF_INET, ip.c_str(), &a) != 1) {
        return Status::InvalidArgument(fmt::format(
            "key 'experiment.initial_peers' = '{}': '{}' is not an IPv4 address (expected IP[,IP...])", initial_peers, ip));
      }
    }
  }
  RDAR_RETURN_IF_ERROR(CheckRange("experiment.initial_peers_ids", initial_peers_ids, 1, 120));
  RDAR_RETURN_IF_ERROR(CheckNonEmpty("experiment.run_dir", run_dir));
  return security.Validate();
}

Status SecurityOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("enabled", &enabled));
  RDAR_RETURN_IF_ERROR(s.Read("keystore", &keystore));
  RDAR_RETURN_IF_ERROR(s.Read("enclave", &enclave));
  if (!keystore.empty() && std::filesystem::path(keystore).is_relative()) {
    keystore = (std::filesystem::path(s.file()).parent_path() / keystore).lexically_normal().string();
  }
  return Status::Ok();
}

Status SecurityOptions::Validate() const {
  if (enclave.find("..") != std::string::npos) {
    return Status::InvalidArgument(fmt::format("key 'experiment.security.enclave' = '{}': '..' is not allowed", enclave));
  }
  return Status::Ok();
}

std::string ResolveKeystore(const ExperimentOptions& o) {
  if (!o.security.keystore.empty()) return o.security.keystore;
  return (std::filesystem::path(o.run_dir) / "keystore").string();
}

std::string EnclaveDir(const ExperimentOptions& o, const std::string& name) {
  std::string enclave = o.security.enclave;
  if (enclave.empty()) {
    const auto slash = name.find('/');
    const std::string role = name.substr(0, slash);
    const std::string id = slash == std::string::npos ? "0" : name.substr(slash + 1);
    enclave = o.topic_prefix + "/local/" + role + "/" + id;
  }
  while (!enclave.empty() && enclave.front() == '/') enclave.erase(0, 1);
  return (std::filesystem::path(ResolveKeystore(o)) / "enclaves" / enclave).string();
}

std::vector<std::string> SplitInitialPeers(const std::string& peers) {
  std::vector<std::string> out;
  for (size_t a = 0, b; a <= peers.size(); a = b + 1) {
    b = peers.find(',', a);
    if (b == std::string::npos) b = peers.size();
    if (b > a) out.push_back(peers.substr(a, b - a));
  }
  return out;
}

const char* kShmTransportId = "rdar_shm";

const char* UdpTransportId(const std::string& network) { return network == "any" ? "rdar_udp_network" : "rdar_udp"; }

std::string ResolveQosFile(const ExperimentOptions& options) {
  if (!options.qos_file.empty()) return options.qos_file;
  if (const char* env = std::getenv("RDAR_QOS_FILE")) return env;
  return RDAR_DEFAULT_QOS_FILE;
}

}  // namespace rdar::transport
