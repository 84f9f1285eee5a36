#include "common/sim/scenario_gen.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

namespace rdar::sim {
namespace fs = std::filesystem;

Status TownOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("shapes", &shapes));
  RDAR_RETURN_IF_ERROR(s.Read("tls_fraction", &tls_fraction));
  RDAR_RETURN_IF_ERROR(s.Read("allway_fraction", &allway_fraction));
  RDAR_RETURN_IF_ERROR(s.Read("density", &density));
  RDAR_RETURN_IF_ERROR(s.Read("car_period_s", &car_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("truck_period_s", &truck_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("bus_period_s", &bus_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("bike_period_s", &bike_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("ped_period_s", &ped_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("reference_road_m", &reference_road_m));
  RDAR_RETURN_IF_ERROR(s.Read("spider_demand", &spider_demand));
  RDAR_RETURN_IF_ERROR(s.Read("duration_s", &duration_s));
  RDAR_RETURN_IF_ERROR(s.Read("sumo_home", &sumo_home));
  return s.Finish();
}

Status TownOptions::Validate() const {
  if (shapes.empty()) return Status::InvalidArgument("town.shapes: expected at least one of grid, spider, rand");
  for (const auto& sh : shapes)
    if (sh != "grid" && sh != "spider" && sh != "rand") return Status::InvalidArgument(fmt::format("town.shapes: unknown shape '{}' (grid, spider, rand)", sh));
  RDAR_RETURN_IF_ERROR(CheckRange("town.tls_fraction", tls_fraction, 0, 1));
  RDAR_RETURN_IF_ERROR(CheckRange("town.allway_fraction", allway_fraction, 0, 1 - tls_fraction));
  RDAR_RETURN_IF_ERROR(CheckRange("town.density", density, 0.01, 100));
  for (auto [k, v] : {std::pair{"car_period_s", car_period_s}, {"truck_period_s", truck_period_s}, {"bus_period_s", bus_period_s},
                      {"bike_period_s", bike_period_s}, {"ped_period_s", ped_period_s}})
    RDAR_RETURN_IF_ERROR(CheckRange(std::string("town.") + k, v, 0.05, 1e5));
  RDAR_RETURN_IF_ERROR(CheckRange("town.duration_s", duration_s, 10, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("town.reference_road_m", reference_road_m, 0, 1e7));
  RDAR_RETURN_IF_ERROR(CheckRange("town.spider_demand", spider_demand, 0.01, 100));
  if (!fs::exists(fs::path(sumo_home) / "tools" / "randomTrips.py"))
    return Status::NotFound(fmt::format("town.sumo_home = '{}': tools/randomTrips.py not found (install sumo-tools)", sumo_home));
  return Status::Ok();
}

namespace {
Status Run(const std::string& cmd, const std::string& log) {
  const std::string full = fmt::format("{} >>'{}' 2>&1", cmd, log);
  const int rc = std::system(full.c_str());
  if (rc != 0) {
    std::ifstream f(log);
    std::stringstream ss;
    ss << f.rdbuf();
    std::string tail = ss.str();
    if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
    return Status::Internal(fmt::format("command failed (rc {}): {}\n{}", rc, cmd, tail));
  }
  return Status::Ok();
}
// Total length of the non-internal lanes a passenger car may use, from a net.xml text.
double CarLaneLength(const std::string& net) {
  auto attr = [](const std::string& tag, const char* name, std::string* v) {
    const std::string key = std::string(" ") + name + "=\"";
    const size_t p = tag.find(key);
    if (p == std::string::npos) return false;
    const size_t b = p + key.size(), e = tag.find('"', b);
    *v = tag.substr(b, e - b);
    return true;
  };
  double total = 0;
  bool internal = false;
  for (size_t p = 0; (p = net.find('<', p)) != std::string::npos; ++p) {
    if (net.compare(p, 6, "<edge ") == 0) {
      const std::string tag = net.substr(p, net.find('>', p) - p);
      std::string id, fn;
      internal = (attr(tag, "id", &id) && !id.empty() && id[0] == ':') || (attr(tag, "function", &fn) && fn == "internal");
    } else if (net.compare(p, 6, "<lane ") == 0 && !internal) {
      const std::string tag = net.substr(p, net.find('>', p) - p);
      std::string allow, disallow, len;
      const bool car = attr(tag, "allow", &allow) ? (" " + allow + " ").find(" passenger ") != std::string::npos
                                                  : !(attr(tag, "disallow", &disallow) && (" " + disallow + " ").find(" passenger ") != std::string::npos);
      if (car && attr(tag, "length", &len)) total += std::atof(len.c_str());
    }
  }
  return total;
}
std::string ReadAll(const std::string& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}
}  // namespace

Result<TownInfo> GenerateTown(const TownOptions& o, uint64_t seed, const std::string& dir_in) {
  RDAR_RETURN_IF_ERROR(o.Validate());
  std::error_code ec;
  fs::create_directories(dir_in, ec);
  if (ec) return Status::IoError(fmt::format("cannot create '{}': {}", dir_in, ec.message()));
  const std::string dir = fs::absolute(dir_in).string();
  const std::string log = dir + "/generate.log";
  fs::remove(log, ec);
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 12345);
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto pick = [&](int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); };
  TownInfo info;
  info.dir = dir;
  info.shape = o.shapes[rng() % o.shapes.size()];
  const std::string env = fmt::format("SUMO_HOME='{}'", o.sumo_home);
  std::string shape_args;
  if (info.shape == "grid") {
    shape_args = fmt::format("--grid --grid.x-number {} --grid.y-number {} --grid.x-length {:.0f} --grid.y-length {:.0f} --grid.attach-length 80",
                             pick(3, 4), pick(3, 4), uni(100, 150), uni(100, 150));
  } else if (info.shape == "spider") {
    shape_args = fmt::format("--spider --spider.arm-number {} --spider.circle-number {} --spider.space-radius {:.0f} --spider.omit-center true",
                             pick(5, 6), pick(2, 3), uni(60, 85));
  } else {
    shape_args = fmt::format("--rand --rand.iterations {} --rand.bidi-probability 1 --rand.min-distance 70 --rand.max-distance 160 "
                             "--rand.min-angle 60 --rand.connectivity 0.9",
                             pick(16, 26));
  }
  const std::string net1 = dir + "/base.net.xml", net = dir + "/net.net.xml";
  RDAR_RETURN_IF_ERROR(Run(fmt::format("{} netgenerate {} -L {} -S 13.89 --default-junction-type priority_stop --sidewalks.guess "
                                       "--crossings.guess --walkingareas --bikelanes.guess --no-turnarounds --seed {} -o '{}'",
                                       env, shape_args, info.shape == "rand" ? 1 : pick(1, 2), seed % 2147483647, net1),
                           log));
  // Real junctions (≥ 3 approaching edges) → traffic light / all-way stop / priority stop.
  const std::string text = ReadAll(net1);
  std::regex jre("<junction id=\"([^\":]+)\" type=\"([a-z_]+)\"[^>]*incLanes=\"([^\"]*)\"");
  std::vector<std::string> real;
  for (auto it = std::sregex_iterator(text.begin(), text.end(), jre); it != std::sregex_iterator(); ++it) {
    if ((*it)[2].str() == "dead_end") continue;
    std::set<std::string> edges;
    std::stringstream ss((*it)[3].str());
    for (std::string l; ss >> l;)
      if (l[0] != ':') edges.insert(l.substr(0, l.rfind('_')));
    if (edges.size() >= 3) real.push_back((*it)[1].str());
  }
  std::sort(real.begin(), real.end());
  std::shuffle(real.begin(), real.end(), rng);
  const size_t n_tls = static_cast<size_t>(std::round(o.tls_fraction * real.size()));
  const size_t n_aw = std::min(real.size() - n_tls, static_cast<size_t>(std::round(o.allway_fraction * real.size())));
  info.junctions = static_cast<int>(real.size());
  info.traffic_lights = static_cast<int>(n_tls);
  info.allway_stops = static_cast<int>(n_aw);
  {
    std::ofstream nod(dir + "/patch.nod.xml");
    nod << "<nodes>\n";
    for (size_t i = 0; i < n_tls + n_aw; ++i)
      nod << fmt::format("  <node id=\"{}\" type=\"{}\"/>\n", real[i], i < n_tls ? "traffic_light" : "allway_stop");
    nod << "</nodes>\n";
    // All-way stops with pedestrian crossings abort SUMO 1.15 (sumo.md): give those crossings priority.
    std::ofstream con(dir + "/patch.con.xml");
    con << "<connections>\n";
    std::regex cre("<edge id=\":([^\"]+)_c[0-9]+\" function=\"crossing\" crossingEdges=\"([^\"]+)\"");
    std::set<std::string> aw(real.begin() + n_tls, real.begin() + n_tls + n_aw);
    for (auto it = std::sregex_iterator(text.begin(), text.end(), cre); it != std::sregex_iterator(); ++it)
      if (aw.count((*it)[1].str())) con << fmt::format("  <crossing node=\"{}\" edges=\"{}\" priority=\"true\"/>\n", (*it)[1].str(), (*it)[2].str());
    con << "</connections>\n";
  }
  RDAR_RETURN_IF_ERROR(Run(fmt::format("{} netconvert -s '{}' --node-files '{}/patch.nod.xml' --connection-files '{}/patch.con.xml' "
                                       "--tls.default-type static --seed {} -o '{}'",
                                       env, net1, dir, dir, seed % 2147483647, net),
                           log));
  // Demand, scaled to the road length of this town.
  info.car_lane_m = CarLaneLength(ReadAll(net));
  info.demand_scale = o.density * (o.reference_road_m > 0 && info.car_lane_m > 0 ? info.car_lane_m / o.reference_road_m : 1.0) *
                      (info.shape == "spider" ? o.spider_demand : 1.0);
  const std::string tools = o.sumo_home + "/tools/randomTrips.py";
  struct Demand { const char* prefix; const char* args; double period; };
  const Demand demand[] = {{"car", "--vehicle-class passenger --fringe-factor 5 --validate", o.car_period_s},
                           {"truck", "--vehicle-class truck --fringe-factor 5 --validate", o.truck_period_s},
                           {"bus", "--vehicle-class bus --fringe-factor 5 --validate", o.bus_period_s},
                           {"bike", "--vehicle-class bicycle --validate", o.bike_period_s},
                           {"ped", "--pedestrians --max-distance 600", o.ped_period_s}};
  std::string routes;
  int k = 0;
  for (const Demand& d : demand) {
    const std::string rou = fmt::format("{}/{}.rou.xml", dir, d.prefix);
    RDAR_RETURN_IF_ERROR(Run(fmt::format("{} python3 '{}' -n '{}' -o '{}/{}.trips.xml' -r '{}' -b 0 -e {:.0f} -p {:.3f} --prefix {} --seed {} {}",
                                         env, tools, net, dir, d.prefix, rou, o.duration_s, d.period / info.demand_scale, d.prefix,
                                         (seed * 31 + k++) % 2147483647, d.args),
                             log));
    routes += (routes.empty() ? "" : ",") + fs::path(rou).filename().string();
  }
  info.sumocfg = dir + "/scenario.sumocfg";
  std::ofstream cfg(info.sumocfg);
  cfg << "<configuration>\n  <input>\n    <net-file value=\"net.net.xml\"/>\n    <route-files value=\"" << routes
      << "\"/>\n  </input>\n  <time>\n    <begin value=\"0\"/>\n    <end value=\"" << o.duration_s + 600
      << "\"/>\n  </time>\n</configuration>\n";
  if (!cfg) return Status::IoError(fmt::format("cannot write '{}'", info.sumocfg));
  return info;
}

Status WriteScenarioSets(const ScenarioSets& sets, const std::string& path) {
  YAML::Emitter e;
  e << YAML::BeginMap << YAML::Key << "train" << YAML::Value << YAML::BeginSeq;
  for (const auto& t : sets.train) e << t;
  e << YAML::EndSeq << YAML::Key << "eval" << YAML::Value << YAML::BeginSeq;
  for (const auto& [s, seed] : sets.eval) e << YAML::Flow << YAML::BeginMap << YAML::Key << "scenario" << YAML::Value << s << YAML::Key << "seed" << YAML::Value << seed << YAML::EndMap;
  e << YAML::EndSeq << YAML::EndMap;
  std::ofstream f(path);
  f << e.c_str() << "\n";
  if (!f) return Status::IoError(fmt::format("cannot write '{}'", path));
  return Status::Ok();
}

Result<ScenarioSets> ReadScenarioSets(const std::string& path) {
  auto y = LoadYamlFile(path);
  if (!y.ok()) return y.status();
  ScenarioSets s;
  try {
    for (const auto& t : y.value()["train"]) s.train.push_back(t.as<std::string>());
    for (const auto& t : y.value()["eval"]) s.eval.emplace_back(t["scenario"].as<std::string>(), t["seed"].as<uint64_t>());
  } catch (const std::exception& e) {
    return Status::Corruption(fmt::format("{}: not a scenario-set file: {}", path, e.what()));
  }
  if (s.train.empty()) return Status::Corruption(fmt::format("{}: no train scenarios", path));
  return s;
}

}  // namespace rdar::sim
