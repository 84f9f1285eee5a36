#include "common/core/config.h"

#include <filesystem>
#include <sstream>

#include <fmt/format.h>

namespace rdar {

Result<YAML::Node> LoadYamlFile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    return Status::NotFound(fmt::format("config file '{}' does not exist", path));
  }
  try {
    YAML::Node n = YAML::LoadFile(path);
    if (n.IsNull()) n = YAML::Node(YAML::NodeType::Map);
    if (!n.IsMap()) return Status::InvalidArgument(fmt::format("{}: top level must be a mapping of keys", path));
    return n;
  } catch (const YAML::ParserException& e) {
    return Status::Corruption(fmt::format("{}: YAML syntax error at line {}, column {}: {}", path,
                                          e.mark.line + 1, e.mark.column + 1, e.msg));
  } catch (const YAML::Exception& e) {
    return Status::IoError(fmt::format("{}: cannot read: {}", path, e.what()));
  }
}

ConfigSection::ConfigSection(YAML::Node node, std::string file, std::string path)
    : node_(std::move(node)), file_(std::move(file)), path_(std::move(path)) {}

ConfigSection ConfigSection::Empty(std::string file, std::string path) {
  return ConfigSection(YAML::Node(YAML::NodeType::Map), std::move(file), std::move(path));
}

std::string ConfigSection::KeyPath(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

Status ConfigSection::Invalid(const std::string& key, const std::string& what) const {
  return Status::InvalidArgument(fmt::format("{}: key '{}': {}", file_, KeyPath(key), what));
}

bool ConfigSection::Has(const std::string& key) const { return node_.IsMap() && node_[key].IsDefined(); }

void ConfigSection::Allow(const std::vector<std::string>& keys) {
  for (const auto& k : keys) read_.insert(k);
}

namespace {
std::string Describe(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + n.Scalar() + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "nothing";
}
}  // namespace

template <typename T>
Status ConfigSection::ReadScalar(const std::string& key, T* out, const char* expected) {
  read_.insert(key);
  if (!node_.IsMap()) return Status::Ok();
  YAML::Node n = node_[key];
  if (!n.IsDefined() || n.IsNull()) return Status::Ok();
  if (!n.IsScalar()) return Invalid(key, fmt::format("expected {}, got {}", expected, Describe(n)));
  try {
    T v = n.as<T>();
    if constexpr (std::is_floating_point_v<T>) {
      if (!std::isfinite(v)) return Invalid(key, fmt::format("expected a finite {}, got {}", expected, Describe(n)));
    }
    *out = v;
  } catch (const YAML::Exception&) {
    return Invalid(key, fmt::format("expected {}, got {}", expected, Describe(n)));
  }
  return Status::Ok();
}

template <typename T>
Status ConfigSection::ReadList(const std::string& key, std::vector<T>* out, const char* expected) {
  read_.insert(key);
  if (!node_.IsMap()) return Status::Ok();
  YAML::Node n = node_[key];
  if (!n.IsDefined() || n.IsNull()) return Status::Ok();
  if (!n.IsSequence()) return Invalid(key, fmt::format("expected a list of {}, got {}", expected, Describe(n)));
  std::vector<T> v;
  for (std::size_t i = 0; i < n.size(); ++i) {
    try {
      v.push_back(n[i].as<T>());
    } catch (const YAML::Exception&) {
      return Invalid(key, fmt::format("element {}: expected {}, got {}", i, expected, Describe(n[i])));
    }
  }
  *out = std::move(v);
  return Status::Ok();
}

Status ConfigSection::Read(const std::string& key, bool* out) { return ReadScalar(key, out, "true or false"); }
Status ConfigSection::Read(const std::string& key, int* out) { return ReadScalar(key, out, "an integer"); }
Status ConfigSection::Read(const std::string& key, long long* out) { return ReadScalar(key, out, "an integer"); }
Status ConfigSection::Read(const std::string& key, unsigned* out) { return ReadScalar(key, out, "a non-negative integer"); }
Status ConfigSection::Read(const std::string& key, uint64_t* out) {
  return ReadScalar(key, out, "a non-negative integer");
}
Status ConfigSection::Read(const std::string& key, double* out) { return ReadScalar(key, out, "a number"); }
Status ConfigSection::Read(const std::string& key, float* out) { return ReadScalar(key, out, "a number"); }
Status ConfigSection::Read(const std::string& key, std::string* out) { return ReadScalar(key, out, "a string"); }
Status ConfigSection::Read(const std::string& key, std::vector<int>* out) { return ReadList(key, out, "integers"); }
Status ConfigSection::Read(const std::string& key, std::vector<double>* out) { return ReadList(key, out, "numbers"); }
Status ConfigSection::Read(const std::string& key, std::vector<std::string>* out) { return ReadList(key, out, "strings"); }

Result<ConfigSection> ConfigSection::Section(const std::string& key) {
  read_.insert(key);
  if (!node_.IsMap() || !node_[key].IsDefined() || node_[key].IsNull()) {
    return ConfigSection::Empty(file_, KeyPath(key));
  }
  YAML::Node n = node_[key];
  if (!n.IsMap()) return Invalid(key, fmt::format("expected a mapping of keys, got {}", Describe(n)));
  return ConfigSection(n, file_, KeyPath(key));
}

Status ConfigSection::Finish() const {
  if (!node_.IsMap()) return Status::Ok();
  for (auto it = node_.begin(); it != node_.end(); ++it) {
    // A complex key ("? [a, b]: c" in YAML) is no setting name (as<std::string> would throw).
    if (!it->first.IsScalar())
      return Status::InvalidArgument(fmt::format("{}: {}: a key that is {}, not a setting name", file_,
                                                 path_.empty() ? std::string("top level") : "section '" + path_ + "'", Describe(it->first)));
    std::string k = it->first.as<std::string>();
    if (!read_.count(k)) {
      std::ostringstream known;
      bool first = true;
      for (const auto& r : read_) {
        known << (first ? "" : ", ") << r;
        first = false;
      }
      return Invalid(k, fmt::format("unknown key (known keys here: {})", known.str()));
    }
  }
  return Status::Ok();
}

Status CheckRange(const std::string& key, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    return Status::OutOfRange(fmt::format("key '{}' = {}: expected a value in [{}, {}]", key, value, lo, hi));
  }
  return Status::Ok();
}

Status CheckPositive(const std::string& key, double value) {
  if (!(value > 0)) return Status::OutOfRange(fmt::format("key '{}' = {}: expected a value > 0", key, value));
  return Status::Ok();
}

Status CheckNonEmpty(const std::string& key, const std::string& value) {
  if (value.empty()) return Status::InvalidArgument(fmt::format("key '{}': expected a non-empty string", key));
  return Status::Ok();
}

}  // namespace rdar
