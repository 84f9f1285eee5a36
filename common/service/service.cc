#include "common/service/service.h"

#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include <fmt/format.h>
#include <pthread.h>

#include "common/core/log.h"

namespace rdar::service {

const std::vector<std::string>& KnownSections() {
  static const std::vector<std::string> k = {"experiment", "scene",    "param_server", "learner", "actor",
                                             "sim_worker", "sim",      "evaluator",    "monitor", "driving",
                                             "rdar",       "scenarios", "deploy",      "eval",
                                             "sumo",       "fake",      "town",        "methods",  "pictures"};
  return k;
}

// Launchers (deploy/rdar start --slurm) give one job its own identity without rewriting the
// config: RDAR_EXPERIMENT_DOMAIN_ID, _TOPIC_PREFIX, _DISCOVERY_SERVER, _INITIAL_PEERS, _INITIAL_PEERS_IDS,
// _QOS_FILE and _NETWORK, when set and
// non-empty, replace the experiment keys of the same name (validated like them afterwards);
// RDAR_EXPERIMENT_SECURITY_ENCLAVE replaces experiment.security.enclave (deploy/rdar, hosts mode).
Status ApplyExperimentEnvironment(transport::ExperimentOptions* ex) {
  if (const char* v = std::getenv("RDAR_EXPERIMENT_DOMAIN_ID"); v && *v) {
    char* end = nullptr;
    const long d = std::strtol(v, &end, 10);
    if (*end != '\0' || d < 0 || d > 232) {
      return Status::InvalidArgument(fmt::format("environment RDAR_EXPERIMENT_DOMAIN_ID = '{}': expected an integer 0..232", v));
    }
    ex->domain_id = static_cast<int>(d);
  }
  if (const char* v = std::getenv("RDAR_EXPERIMENT_TOPIC_PREFIX"); v && *v) ex->topic_prefix = v;
  if (const char* v = std::getenv("RDAR_EXPERIMENT_DISCOVERY_SERVER"); v && *v) ex->discovery_server = v;
  if (const char* v = std::getenv("RDAR_EXPERIMENT_INITIAL_PEERS"); v && *v) ex->initial_peers = v;
  if (const char* v = std::getenv("RDAR_EXPERIMENT_INITIAL_PEERS_IDS"); v && *v) {
    char* end = nullptr;
    const long n = std::strtol(v, &end, 10);
    if (*end || n < 1 || n > 120) {
      return Status::InvalidArgument(fmt::format("environment RDAR_EXPERIMENT_INITIAL_PEERS_IDS = '{}': expected an integer 1..120", v));
    }
    ex->initial_peers_ids = static_cast<int>(n);
  }
  if (const char* v = std::getenv("RDAR_EXPERIMENT_QOS_FILE"); v && *v) ex->qos_file = v;
  if (const char* v = std::getenv("RDAR_EXPERIMENT_NETWORK"); v && *v) ex->network = v;
  if (const char* v = std::getenv("RDAR_EXPERIMENT_SECURITY_ENCLAVE"); v && *v) ex->security.enclave = v;
  return ex->Validate();
}

Status LoadServiceConfig(const std::string& path, const std::string& role, ServiceContext* ctx,
                         std::unique_ptr<ConfigSection>* root, std::unique_ptr<ConfigSection>* own) {
  YAML::Node node(YAML::NodeType::Map);
  std::string file = path.empty() ? "<defaults>" : path;
  if (!path.empty()) {
    RDAR_ASSIGN_OR_RETURN(node, LoadYamlFile(path));
  }
  *root = std::make_unique<ConfigSection>(node, file);
  RDAR_ASSIGN_OR_RETURN(ConfigSection ex, (*root)->Section("experiment"));
  RDAR_RETURN_IF_ERROR(LoadAndValidate(ex, &ctx->experiment));
  RDAR_RETURN_IF_ERROR(ApplyExperimentEnvironment(&ctx->experiment));
  RDAR_ASSIGN_OR_RETURN(ConfigSection sc, (*root)->Section("scene"));
  RDAR_RETURN_IF_ERROR(LoadAndValidate(sc, &ctx->scene));
  RDAR_ASSIGN_OR_RETURN(ConfigSection mine, (*root)->Section(role));
  *own = std::make_unique<ConfigSection>(std::move(mine));
  (*root)->Allow(KnownSections());
  RDAR_RETURN_IF_ERROR((*root)->Finish());
  ctx->config_path = path;
  return Status::Ok();
}

int ServiceMain(int argc, char** argv, const ServiceSpec& spec) {
  CLI::App app{spec.description, spec.role};
  ServiceContext ctx;
  ctx.role = spec.role;
  ctx.id = "0";
  std::string config_path, log_level;
  app.add_option("--config", config_path, "experiment YAML file (configs/*.yaml); defaults when omitted")
      ->check(CLI::ExistingFile);
  app.add_option("--id", ctx.id, "this process's id within its role (default 0)");
  app.add_option("--log-level", log_level, "trace|debug|info|warn|error|off (env RDAR_LOG_LEVEL)");
  if (spec.add_flags) spec.add_flags(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  log::InitLogging(ctx.name());
  if (!log_level.empty() && !log::SetLevel(log_level)) {
    std::fprintf(stderr, "%s: --log-level '%s' is not one of trace|debug|info|warn|error|off\n", spec.role.c_str(),
                 log_level.c_str());
    return 2;
  }

  // First line of every life of the process (deploy/rdar chaos splits a log into lives by pid).
  log::Info("{} starting (pid {})", ctx.name(), static_cast<long>(getpid()));

  // Block the stop signals in every thread (DDS threads inherit the mask); one thread waits.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  std::unique_ptr<ConfigSection> root, own;
  Status st = LoadServiceConfig(config_path, spec.role, &ctx, &root, &own);
  if (!st.ok()) {
    std::fprintf(stderr, "%s: config error: %s\n", spec.role.c_str(), st.message().c_str());
    return 2;
  }
  ctx.section = own.get();
  ctx.root = root.get();

  StopFlag stop;
  std::atomic<bool> exiting{false};
  std::thread sig_thread([&set, &stop, &exiting] {
    int sig = 0;
    sigwait(&set, &sig);
    if (sig != 0 && !exiting) {
      log::Info("signal {} received: stopping", sig);
      stop.Request();
    }
  });
  auto finish_signal_thread = [&] {
    exiting = true;
    if (!stop.requested()) {
      stop.Request();
      pthread_kill(sig_thread.native_handle(), SIGTERM);  // wakes sigwait (signal is blocked)
    }
    sig_thread.join();
  };

  int code = 0;
  try {
    auto svc = spec.build(ctx);
    if (!svc.ok()) {
      std::fprintf(stderr, "%s: cannot start: %s\n", spec.role.c_str(), svc.status().ToString().c_str());
      finish_signal_thread();
      return svc.status().IsInvalidArgument() || svc.status().IsOutOfRange() ? 2 : 1;
    }
    log::Info("{} started (domain {}, topics rdar/{}/*)", ctx.name(), ctx.experiment.domain_id,
              ctx.experiment.topic_prefix);
    Status run = (*svc)->Run(stop);
    if (!run.ok()) {
      std::fprintf(stderr, "%s: %s\n", spec.role.c_str(), run.ToString().c_str());
      code = 1;
    }
    svc->reset();  // entities deleted: SHM segments released before exit
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: fatal: %s\n", spec.role.c_str(), e.what());
    code = 1;
  }
  finish_signal_thread();
  if (code == 0) log::Info("{} stopped cleanly", ctx.name());
  return code;
}

}  // namespace rdar::service
