// The experiment's identity on the network: DDS domain id, topic prefix, QoS profile file and
// optional discovery server. Every process of one experiment loads the same `experiment:`
// section, so two experiments on one network never mix. Plain value; no synchronisation.
#pragma once

#include <string>
#include <vector>

#include "common/core/config.h"
#include "common/core/status.h"

namespace rdar::transport {

// DDS Security (Fast DDS's built-in plugins: PKI-DH authentication, Access-Permissions with a
// signed governance and permissions document, AES-GCM-GMAC encryption). Off by default. The
// keystore is the SROS2-like folder `deploy/rdar keystore CONFIG` writes: enclaves/<enclave>/
// holds each process's cert.pem, key.pem, identity_ca.cert.pem, permissions_ca.cert.pem,
// governance.p7s and permissions.p7s.
struct SecurityOptions {
  bool enabled = false;
  // Keystore folder; "" = <run_dir>/keystore. A relative path is resolved against the config
  // file's folder (like qos_file); the default one against the working directory (like run_dir).
  std::string keystore;
  // Enclave of this process inside <keystore>/enclaves; "" = "<topic_prefix>/local/<role>/<id>"
  // from the participant name "role/id" (deploy/rdar sets RDAR_EXPERIMENT_SECURITY_ENCLAVE for
  // processes on other hosts).
  std::string enclave;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

struct ExperimentOptions {
  // DDS domain id, 0..232 (Fast DDS derives UDP ports from it).
  int domain_id = 42;
  // Prefix of every topic name: "rdar/<topic_prefix>/<topic>". Letters, digits, '_' and '-'.
  std::string topic_prefix = "default";
  // Fast DDS XML profile file; a relative path is resolved against the config file's folder.
  // Empty: configs/qos/rdar_qos.xml of the source tree (RDAR_QOS_FILE env overrides).
  std::string qos_file;
  // "IP:PORT" of a Fast DDS discovery server, or "" for the profile's (simple) discovery.
  std::string discovery_server;
  // Simple discovery by unicast instead of the profile's multicast: "IP[,IP...]" of the hosts whose
  // participants this one announces itself to (participant ids 0..initial_peers_ids-1 of each, on
  // this domain's ports); "" = the profile's initial peers. Those participants answer, so a host
  // only needs the address of one central host (and 127.0.0.1 for its own). For DDS Security across
  // hosts: Fast DDS 2.9's discovery server does not work with secure participants (deploy/rdar
  // --slurm uses this instead). Not together with discovery_server.
  std::string initial_peers;
  // Participant ids announced to on each initial peer: at least the most participants one host runs.
  int initial_peers_ids = 16;
  // Where UDP goes: "loopback" (this machine only: the profile's transport rdar_udp) or "any"
  // (every interface, for experiments over several machines: transport rdar_udp_network of the
  // same QoS file).
  std::string network = "loopback";
  // Fast DDS's shared-memory transport (transport rdar_shm of the QoS file) between processes of
  // one machine, next to UDP. Off by default: in Fast DDS 2.9.1 a process killed (SIGKILL, crash,
  // OOM killer) while it writes into a peer's SHM port leaves that port's inter-process mutex
  // locked, and from then on the peer receives nothing over shared memory, and every process
  // that writes to it blocks, until the peer restarts (SharedMemGlobal::Port::try_push; measured:
  // 11 of 25 kill cycles left the reader deaf for good, 0 of 25 without SHM; tests/integration
  // transport_kill_test). On only for runs where no process can die uncleanly.
  bool shared_memory = false;
  // Folder where processes write logs, checkpoints and results.
  std::string run_dir = "runs/default";
  // experiment.security: DDS Security, see SecurityOptions.
  SecurityOptions security;

  Status LoadFrom(ConfigSection& s);
  Status Validate() const;
};

// The QoS file actually used: options.qos_file resolved, or the built-in default.
std::string ResolveQosFile(const ExperimentOptions& options);
// The addresses of experiment.initial_peers ("IP[,IP...]"), empty items dropped.
std::vector<std::string> SplitInitialPeers(const std::string& peers);
// Transport id (in the QoS file) of the UDP transport for `network` ("loopback" | "any").
const char* UdpTransportId(const std::string& network);
// Transport id (in the QoS file) of the shared-memory transport (experiment.shared_memory).
extern const char* kShmTransportId;
// Keystore folder actually used: security.keystore or <run_dir>/keystore.
std::string ResolveKeystore(const ExperimentOptions& options);
// The enclave folder of participant `name` ("role/id"): <keystore>/enclaves/<enclave>.
std::string EnclaveDir(const ExperimentOptions& options, const std::string& name);

}  // namespace rdar::transport
