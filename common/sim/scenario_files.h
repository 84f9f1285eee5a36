// What a SUMO scenario name refers to on disk, and a check that it loads, for refusing a bad
// scenario before any work starts (rdar_eval's preflight) instead of failing every episode of it.
// A scenario is a .sumocfg, a folder holding scenario.sumocfg, a .net.xml, or "net,routes,…".
// Plain functions; ProbeSumoScenario forks a child process (libsumo allows one simulation per
// process and some broken inputs abort SUMO), so call it from a single-threaded moment.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::sim {

// Scenario name → SUMO command-line args ({"-c", cfg} or {"-n", net[, "-r", routes]}), after
// checking that the config / net / route files exist. NotFound names the missing file.
Status ScenarioArgs(const std::string& scenario, std::vector<std::string>* args);

// The files a scenario reads: for a .sumocfg its net, route and additional files (resolved
// against the config's folder), else the comma-separated parts. NotFound names the first missing
// one ("<file> (net-file of <cfg>) does not exist").
struct ScenarioFiles {
  std::string config;               // .sumocfg, or "" for net[,routes]
  std::string net;                  // absolute path of the net file
  std::vector<std::string> routes;  // route files (absolute)
  std::vector<std::string> additional;
  double begin_s = 0;               // the config's <begin> (0 if none)
};
Result<ScenarioFiles> ResolveScenarioFiles(const std::string& scenario);

// The whole file as a string ("" if unreadable).
std::string ReadTextFile(const std::string& path);

// FNV-1a of a file's bytes (0 if it cannot be read), memoised per process by (absolute path,
// size, mtime): a file is read once while it is unchanged. Thread-safe.
uint64_t FileContentHash(const std::string& path);

// What a scenario holds, for keying caches of what is computed from it (warm-start states, extra
// demand): the content hashes of every file it reads (ResolveScenarioFiles: the config, net,
// route and additional files, in that order; a name that does not resolve: the regular files of
// the folder, or the comma-separated parts, that exist) combined. Unlike an mtime or a path it
// survives a copy, a checkout or a moved repository, and it notices an edit to any file a
// .sumocfg names. 0 if no file exists. Thread-safe.
uint64_t ScenarioContentHash(const std::string& scenario);

// Loads the scenario in SUMO in a child process (net, routes, additional files; `timeout_s` wall
// clock) and checks that the network has a lane passenger cars may use. Ok, or one line naming
// the file and SUMO's reason (InvalidArgument: does not load; NotFound: a file is missing;
// Aborted: SUMO crashed while loading; Timeout).
Status ProbeSumoScenario(const std::string& scenario, double timeout_s = 300);

}  // namespace rdar::sim
