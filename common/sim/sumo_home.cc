#include "common/sim/sumo_home.h"

#include <cstdlib>
#include <filesystem>

#include <fmt/format.h>

namespace rdar::sim {

Status SettleSumoHome() {
  if (std::getenv("SUMO_HOME")) return Status::Ok();
  std::error_code ec;
  if (!std::filesystem::is_directory(kDefaultSumoHome, ec))
    return Status::NotFound(fmt::format("SUMO_HOME is not set and the default SUMO installation '{}' does not exist: set SUMO_HOME to "
                                        "the folder holding SUMO's data and tools",
                                        kDefaultSumoHome));
  // The only write of the environment: called from main before threads start (see the header).
  if (::setenv("SUMO_HOME", kDefaultSumoHome, 0) != 0) return Status::Internal("setenv(SUMO_HOME) failed");
  return Status::Ok();
}

Result<std::string> SumoHome() {
  const char* home = std::getenv("SUMO_HOME");
  if (!home)
    return Status::NotFound(
        "SUMO_HOME is not set: export it, or call rdar::sim::SettleSumoHome() at the start of main (before threads start)");
  return std::string(home);
}

}  // namespace rdar::sim
