// Where SUMO's installation is (its XML schemas, which libsumo looks up through the SUMO_HOME
// environment variable, and tools/randomTrips.py): the SUMO_HOME variable, settled once by each
// program's main. SettleSumoHome() may write the environment, and setenv is not safe while other
// threads read it (getenv in libsumo, DDS, logging), so it runs at the start of main, before any
// thread starts; library code only reads the variable (SumoHome()) and never sets it.
// Thread-safety: SettleSumoHome single-threaded only; SumoHome from any thread once settled.
#pragma once

#include <string>

#include "common/core/status.h"

namespace rdar::sim {

// Debian's (and Ubuntu's) sumo package installs here; used when SUMO_HOME is unset.
inline constexpr const char* kDefaultSumoHome = "/usr/share/sumo";

// Leaves SUMO_HOME set: an existing value is kept as it is; when unset, it becomes
// kDefaultSumoHome if that folder exists (so programs work without SUMO_HOME on Debian).
// NotFound naming SUMO_HOME when it is unset and the default folder is absent.
Status SettleSumoHome();

// The value of SUMO_HOME; NotFound naming SUMO_HOME (and SettleSumoHome) when it is unset.
Result<std::string> SumoHome();

}  // namespace rdar::sim
