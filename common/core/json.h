// JSON for the files we write and read (episode results, monitor lines, evaluator reports), via
// nlohmann-json: one way to dump a line, so every writer treats invalid UTF-8 and non-finite
// numbers alike. Pure functions; thread-safe.
#pragma once

#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace rdar {

// Keys keep their insertion order: files list them in the order their writers always have.
using Json = nlohmann::ordered_json;

// One line of compact JSON (no newline). Invalid UTF-8 in strings becomes U+FFFD instead of an
// exception; NaN and ±inf become null.
inline std::string JsonLine(const Json& j) { return j.dump(-1, ' ', false, Json::error_handler_t::replace); }

// Parses `text`; a discarded value (Json::is_discarded()) when it is not JSON.
inline Json ParseJson(const std::string& text) { return Json::parse(text, nullptr, /*allow_exceptions=*/false); }

// `v` as an integer of type T: std::invalid_argument when it is not an integer number (a float
// such as 4.5 or 8.9e20, a string), std::out_of_range when it does not fit T. nlohmann's get<T>()
// would cast a float to T, which is undefined behaviour out of range (found by fuzz_episodes).
template <typename T>
T JsonInteger(const Json& v) {
  static_assert(std::is_integral_v<T>);
  if (!v.is_number_integer()) throw std::invalid_argument("expected an integer, got " + v.dump());
  if (v.is_number_unsigned()) {
    const uint64_t u = v.get<uint64_t>();
    if (u > static_cast<uint64_t>(std::numeric_limits<T>::max())) throw std::out_of_range(std::to_string(u) + " is out of range");
    return static_cast<T>(u);
  }
  const int64_t s = v.get<int64_t>();
  if constexpr (std::is_unsigned_v<T>) {
    if (s < 0) throw std::out_of_range(std::to_string(s) + " is negative");
    if (static_cast<uint64_t>(s) > static_cast<uint64_t>(std::numeric_limits<T>::max())) throw std::out_of_range(std::to_string(s) + " is out of range");
  } else {
    if (s < static_cast<int64_t>(std::numeric_limits<T>::min()) || s > static_cast<int64_t>(std::numeric_limits<T>::max()))
      throw std::out_of_range(std::to_string(s) + " is out of range");
  }
  return static_cast<T>(s);
}

}  // namespace rdar
