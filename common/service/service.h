// The common shape of every RDAR process (Fast DDS examples: main → factory → run() → signal →
// stop()): ServiceMain parses --config/--id/--log-level (and the service's own flags), loads the
// experiment config, builds the Service through its factory, runs it until SIGINT/SIGTERM, and
// exits 0, or non-zero with one clear line on stderr. The StopFlag is set from a signal thread
// and may be read from any thread.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

#include <CLI/CLI.hpp>

#include "common/core/config.h"
#include "common/core/status.h"
#include "common/scene/scene_spec.h"
#include "common/transport/experiment.h"

namespace rdar::service {

class StopFlag {
 public:
  void Request() {
    {
      std::lock_guard<std::mutex> l(mu_);
      stop_ = true;
    }
    cv_.notify_all();
  }
  bool requested() const { return stop_.load(); }
  // Sleeps up to `seconds`; returns true if a stop was requested (at once when it is).
  bool WaitFor(double seconds) const {
    std::unique_lock<std::mutex> l(mu_);
    return cv_.wait_for(l, std::chrono::duration<double>(seconds), [this] { return stop_.load(); });
  }

 private:
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
};

class Service {
 public:
  virtual ~Service() = default;
  // Runs until `stop` is requested or a fatal error; returns that error or Ok on a clean stop.
  virtual Status Run(const StopFlag& stop) = 0;
};

// What a factory gets: the parsed config file and the common sections.
struct ServiceContext {
  std::string role;                       // "param_server", "learner", ...
  std::string id;                         // --id, default "0"
  std::string config_path;                // "" when no --config was given (all defaults)
  transport::ExperimentOptions experiment;
  scene::SceneSpec scene;
  ConfigSection* section = nullptr;       // the service's own section (role name) of the file
  ConfigSection* root = nullptr;          // the whole file (for shared sections such as `rdar`)
  std::string name() const { return role + "/" + id; }
};

// Top-level sections a config file may have (each service reads its own and the shared ones).
const std::vector<std::string>& KnownSections();

// Loads `path` (or defaults when empty): experiment + scene sections validated; `*own` is the
// `role` section. Errors name the file and key. The environment variables RDAR_EXPERIMENT_DOMAIN_ID,
// RDAR_EXPERIMENT_TOPIC_PREFIX, RDAR_EXPERIMENT_DISCOVERY_SERVER, RDAR_EXPERIMENT_INITIAL_PEERS(_IDS),
// RDAR_EXPERIMENT_QOS_FILE (and
// RDAR_EXPERIMENT_NETWORK, RDAR_EXPERIMENT_SECURITY_ENCLAVE),
// when set, replace those experiment keys (how deploy/rdar --slurm gives each job its own identity).
Status LoadServiceConfig(const std::string& path, const std::string& role, ServiceContext* ctx,
                         std::unique_ptr<ConfigSection>* root, std::unique_ptr<ConfigSection>* own);

struct ServiceSpec {
  std::string role;
  std::string description;
  // Optional: adds service-specific command-line flags.
  std::function<void(CLI::App&)> add_flags;
  // Builds the service from the context; the factory must read its own section through
  // LoadAndValidate (unknown keys are errors).
  std::function<Result<std::unique_ptr<Service>>(ServiceContext&)> build;
};

// The whole main(): returns the process exit code.
int ServiceMain(int argc, char** argv, const ServiceSpec& spec);

}  // namespace rdar::service
