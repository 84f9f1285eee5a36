// The project's one logging header (spdlog underneath). Level comes from RDAR_LOG_LEVEL
// (trace|debug|info|warn|error|off; default info) or SetLevel(). Thread-safe: spdlog's default
// logger is a multi-threaded sink; call InitLogging() once early in main (idempotent).
#pragma once

#include <string>

#include <spdlog/spdlog.h>

namespace rdar::log {

// Sets up the default logger with pattern "[time] [level] [name] msg" on stderr. `name` is the
// process role and id (e.g. "param_server/0"). Reads RDAR_LOG_LEVEL.
void InitLogging(const std::string& name);
// "trace".."off"; returns false (and leaves the level alone) for an unknown name.
bool SetLevel(const std::string& level);

template <typename... Args>
void Trace(spdlog::format_string_t<Args...> f, Args&&... a) { spdlog::trace(f, std::forward<Args>(a)...); }
template <typename... Args>
void Debug(spdlog::format_string_t<Args...> f, Args&&... a) { spdlog::debug(f, std::forward<Args>(a)...); }
template <typename... Args>
void Info(spdlog::format_string_t<Args...> f, Args&&... a) { spdlog::info(f, std::forward<Args>(a)...); }
template <typename... Args>
void Warn(spdlog::format_string_t<Args...> f, Args&&... a) { spdlog::warn(f, std::forward<Args>(a)...); }
template <typename... Args>
void Error(spdlog::format_string_t<Args...> f, Args&&... a) { spdlog::error(f, std::forward<Args>(a)...); }

}  // namespace rdar::log
