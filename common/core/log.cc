#include "common/core/log.h"

#include <cstdlib>

#include <spdlog/sinks/stdout_color_sinks.h>

namespace rdar::log {

bool SetLevel(const std::string& level) {
  auto lvl = spdlog::level::from_str(level);
  if (lvl == spdlog::level::off && level != "off") return false;
  spdlog::set_level(lvl);
  return true;
}

void InitLogging(const std::string& name) {
  auto logger = spdlog::get(name);
  if (!logger) {
    logger = spdlog::stderr_color_mt(name);
  }
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] [%n] %v");
  spdlog::set_level(spdlog::level::info);
  if (const char* env = std::getenv("RDAR_LOG_LEVEL")) SetLevel(env);
}

}  // namespace rdar::log
