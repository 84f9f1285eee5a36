// YAML config reading with errors that name the file, the key and what was expected. A
// ConfigSection wraps one mapping and remembers which keys were read, so that Finish() can
// report the first unknown key (a typo is an error, never silently ignored). Options structs of
// every service are filled through it: `LoadFrom(ConfigSection&)` then `Validate()`.
// Not thread-safe; use from one thread (start-up).
#pragma once

#include <cmath>
#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "common/core/status.h"

namespace rdar {

// Parses a YAML file; NotFound if absent, Corruption (with line/column) if it does not parse.
Result<YAML::Node> LoadYamlFile(const std::string& path);

class ConfigSection {
 public:
  // `file` is used in messages; `path` is the dotted key path of this section ("" for the root).
  ConfigSection(YAML::Node node, std::string file, std::string path = "");
  // An empty section (all defaults), e.g. when a section is absent from the file.
  static ConfigSection Empty(std::string file, std::string path);

  // Optional scalar or list keys: absent → *out keeps its default; wrong type → InvalidArgument
  // "config.yaml: key 'learner.batch_size': expected an integer, got 'abc'".
  Status Read(const std::string& key, bool* out);
  Status Read(const std::string& key, int* out);
  Status Read(const std::string& key, long long* out);
  Status Read(const std::string& key, unsigned* out);
  Status Read(const std::string& key, uint64_t* out);
  Status Read(const std::string& key, double* out);
  Status Read(const std::string& key, float* out);
  Status Read(const std::string& key, std::string* out);
  Status Read(const std::string& key, std::vector<int>* out);
  Status Read(const std::string& key, std::vector<double>* out);
  Status Read(const std::string& key, std::vector<std::string>* out);

  // A nested mapping; absent → an empty section. Not a mapping → InvalidArgument.
  Result<ConfigSection> Section(const std::string& key);
  bool Has(const std::string& key) const;
  // Marks keys as known without reading them (e.g. sections other services own).
  void Allow(const std::vector<std::string>& keys);
  // InvalidArgument naming the first key present in the file but never read or allowed.
  Status Finish() const;

  const std::string& file() const { return file_; }
  // Dotted name of `key` within the file, e.g. "learner.batch_size".
  std::string KeyPath(const std::string& key) const;
  // "<file>: key '<path>': <what>" as an InvalidArgument / OutOfRange Status.
  Status Invalid(const std::string& key, const std::string& what) const;

 private:
  template <typename T>
  Status ReadScalar(const std::string& key, T* out, const char* expected);
  template <typename T>
  Status ReadList(const std::string& key, std::vector<T>* out, const char* expected);

  YAML::Node node_;
  std::string file_;
  std::string path_;
  std::set<std::string> read_;
};

// Range checks for Validate(): OutOfRange "key = v: expected <lo..hi>" (message names the key,
// the loader adds the file).
Status CheckRange(const std::string& key, double value, double lo, double hi);
Status CheckPositive(const std::string& key, double value);
Status CheckNonEmpty(const std::string& key, const std::string& value);

// Runs `options.LoadFrom(section)`, `section.Finish()` and `options.Validate()`, adding the file
// name to every error. Options must provide `Status LoadFrom(ConfigSection&)` and
// `Status Validate() const`.
template <typename Options>
Status LoadAndValidate(ConfigSection& section, Options* options) {
  RDAR_RETURN_IF_ERROR(options->LoadFrom(section));
  RDAR_RETURN_IF_ERROR(section.Finish());
  Status v = options->Validate();
  if (!v.ok()) return v.WithContext(section.file());
  return Status::Ok();
}

}  // namespace rdar
