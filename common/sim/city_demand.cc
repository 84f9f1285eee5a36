#include "common/sim/city_demand.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <regex>
#include <unordered_map>

#include <fmt/format.h>

#include "common/core/hash.h"
#include "common/sim/scenario_files.h"

namespace rdar::sim {
namespace fs = std::filesystem;

bool NetHasPedestrianWays(const std::string& net) {
  if (net.find("function=\"crossing\"") != std::string::npos || net.find("function=\"walkingarea\"") != std::string::npos) return true;
  for (size_t p = 0; (p = net.find("<lane ", p)) != std::string::npos; ++p) {
    const std::string tag = net.substr(p, net.find('>', p) - p);
    const size_t a = tag.find(" allow=\"");
    if (a == std::string::npos || tag.find("id=\":") != std::string::npos) continue;
    const size_t b = a + 8, e = tag.find('"', b);
    if ((" " + tag.substr(b, e - b) + " ").find(" pedestrian ") != std::string::npos) return true;
  }
  return false;
}

namespace {
std::string NetText(const std::string& path) {
  if (path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0) {
    // Compressed nets (SUMO reads them directly): decompress to look inside.
    std::string out;
    FILE* p = ::popen(fmt::format("gzip -dc '{}' 2>/dev/null", path).c_str(), "r");
    if (!p) return out;
    char buf[65536];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
    ::pclose(p);
    return out;
  }
  return ReadTextFile(path);
}
}  // namespace

bool NetFileHasPedestrianWays(const std::string& net_file) {
  // Memoised by content: asked at every reset with sidewalks on, and a city net is megabytes of XML.
  static std::mutex mu;
  static std::unordered_map<uint64_t, bool> memo;
  const uint64_t h = FileContentHash(net_file);
  if (h != 0) {
    std::lock_guard<std::mutex> lock(mu);
    if (auto it = memo.find(h); it != memo.end()) return it->second;
  }
  const bool has = NetHasPedestrianWays(NetText(net_file));
  if (h != 0) {
    std::lock_guard<std::mutex> lock(mu);
    memo[h] = has;
  }
  return has;
}

Result<std::string> NetWithSidewalks(const std::string& net, const std::string& cache_dir) {
  std::error_code ec;
  const std::string abs = fs::absolute(net, ec).lexically_normal().string();
  if (!fs::exists(abs, ec)) return Status::NotFound(fmt::format("net file '{}' does not exist", abs));
  if (NetFileHasPedestrianWays(abs)) return abs;
  const uint64_t h = Fnv1a(fmt::format("sw2|{:016x}", FileContentHash(abs)));  // by content ("sw1": path + mtime)
  std::string stem = fs::path(abs).filename().string();
  stem = stem.substr(0, stem.find('.'));
  fs::create_directories(cache_dir, ec);
  if (ec) return Status::IoError(fmt::format("sidewalks: cannot create '{}': {}", cache_dir, ec.message()));
  const fs::path out = fs::path(cache_dir) / fmt::format("{}_sw_{:016x}.net.xml", stem, h);
  if (fs::exists(out, ec)) return out.string();
  const fs::path tmp = fs::path(cache_dir) / fmt::format("tmp-sw-{}-{:016x}.net.xml", static_cast<long>(::getpid()), h);
  const std::string log = tmp.string() + ".log";
  const std::string cmd = fmt::format(
      "netconvert -s '{}' --sidewalks.guess true --crossings.guess true --walkingareas true --no-warnings true -o '{}' >'{}' 2>&1", abs,
      tmp.string(), log);
  const int rc = std::system(cmd.c_str());
  if (rc != 0 || !fs::exists(tmp, ec)) {
    std::string tail = ReadTextFile(log);
    if (tail.size() > 400) tail = tail.substr(tail.size() - 400);
    for (char& c : tail)
      if (c == '\n') c = ' ';
    fs::remove(tmp, ec);
    fs::remove(log, ec);
    return Status::InvalidArgument(fmt::format("net '{}' cannot take sidewalks: netconvert failed (rc {}): {}", abs, rc, tail));
  }
  fs::remove(log, ec);
  if (!NetHasPedestrianWays(ReadTextFile(tmp.string()))) {
    fs::remove(tmp, ec);
    return Status::InvalidArgument(fmt::format(
        "net '{}' cannot take sidewalks: netconvert's --sidewalks.guess / --crossings.guess added none",
        abs));
  }
  fs::rename(tmp, out, ec);
  if (ec) return Status::IoError(fmt::format("sidewalks: rename → '{}': {}", out.string(), ec.message()));
  return out.string();
}

int CountTrips(const std::string& route_file, const std::string& prefix) {
  const std::string text = ReadTextFile(route_file);
  int n = 0;
  const std::regex re("<(vehicle|person|trip)\\s+id=\"" + prefix);
  for (auto it = std::sregex_iterator(text.begin(), text.end(), re); it != std::sregex_iterator(); ++it) ++n;
  return n;
}

}  // namespace rdar::sim
