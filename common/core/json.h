// JSON for the files we write and read (episode results, monitor lines, evaluator reports), via
// nlohmann-json: one way to dump a line, so every writer treats invalid UTF-8 and non-finite
// numbers alike. Pure functions; thread-safe.
#pragma once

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

}  // namespace rdar
