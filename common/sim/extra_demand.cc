#include "common/sim/extra_demand.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <sstream>

#include <fmt/format.h>

#include "common/core/hash.h"
#include "common/core/log.h"
#include "common/sim/scenario_files.h"

namespace rdar::sim {
namespace fs = std::filesystem;

std::string ExtraDemand::Folder(const SumoOptions& o) {
  return !o.extra_demand_dir.empty()   ? o.extra_demand_dir
         : !o.state_cache_dir.empty() ? (fs::path(o.state_cache_dir) / "extra_demand").string()
                                      : (fs::temp_directory_path() / "rdar_extra_demand").string();
}

std::vector<std::string> ExtraDemand::TripsCommand(const std::string& net, const std::string& tmp, double begin, double duration_s,
                                                   const ExtraUserKind& kind, const SumoOptions& o, uint64_t seed) const {
  const double period_s = o.*kind.period_s, per_km_h = o.*kind.per_km_h;
  std::vector<std::string> argv = {"python3", sumo_home_ + "/tools/randomTrips.py",
                                   "-n", net,
                                   "-o", tmp + "/trips.xml",
                                   "-r", tmp + "/routes.rou.xml",
                                   "-b", fmt::format("{}", begin),
                                   "-e", fmt::format("{}", begin + duration_s),
                                   per_km_h > 0 ? "--insertion-density" : "-p",
                                   fmt::format("{}", per_km_h > 0 ? per_km_h : period_s),
                                   "--prefix", fmt::format("rdar_x{}", kind.name),
                                   "--seed", fmt::format("{}", (seed * 31 + static_cast<uint64_t>(kind.seed_offset)) % 2147483647)};
  std::stringstream extra(kind.trip_args);
  for (std::string a; extra >> a;) argv.push_back(a);
  return argv;
}

Status ExtraDemand::AddTo(const SumoOptions& o, const std::string& scenario, uint64_t seed, std::vector<std::string>* args) {
  if (!o.HasExtraUsers() && !o.add_sidewalks) return Status::Ok();
  // Net file, route files and begin time of the scenario.
  std::string net;
  std::vector<std::string> routes;
  double begin = 0;
  const bool cfg = (*args)[0] == "-c";
  if (cfg) {
    // The one reading of a .sumocfg (scenario_files.h): net, route files, <begin>.
    auto files = ResolveScenarioFiles((*args)[1]);
    if (!files.ok()) return files.status().WithContext("extra demand");
    net = files->net;
    routes = files->routes;
    begin = files->begin_s;
  } else {
    net = (*args)[1];
  }
  std::error_code ec;
  std::string net_abs = fs::absolute(net, ec).lexically_normal().string();
  const fs::path dir = Folder(o);
  if (o.add_sidewalks) {
    // Sidewalks, crossings and walking areas where the net has none (city_demand.h), cached.
    RDAR_ASSIGN_OR_RETURN(std::string sw, NetWithSidewalks(net_abs, (dir / "nets").string()));
    if (sw != net_abs) {
      net_abs = sw;
      if (cfg) args->insert(args->end(), {"-n", net_abs});
      else (*args)[1] = net_abs;
    }
  }
  // x3|dir|net content|seed|<periods>|begin|duration|d<densities>, kinds in kExtraUserKinds order
  // ("x2" had the net's path and mtime: a copied or checked-out net regenerated its demand).
  std::string key = fmt::format("x3|{}|{:016x}|{}", dir.string(), FileContentHash(net_abs), seed);
  for (const ExtraUserKind& k : kExtraUserKinds) key += fmt::format("|{}", o.*k.period_s);
  key += fmt::format("|{}|{}|d", begin, o.extra_demand_duration_s);
  for (size_t i = 0; i < kExtraUserKinds.size(); ++i) key += fmt::format("{}{}", i ? "|" : "", o.*kExtraUserKinds[i].per_km_h);
  auto it = routes_.find(key);
  if (it == routes_.end()) {
    const uint64_t h = Fnv1a(key);
    fs::create_directories(dir, ec);
    if (ec) return Status::IoError(fmt::format("extra demand: cannot create '{}': {}", dir.string(), ec.message()));
    std::string stem = fs::path(net_abs).filename().string();
    stem = stem.substr(0, stem.find('.'));
    std::vector<std::string> files;
    for (const ExtraUserKind& kind : kExtraUserKinds) {
      if (o.*kind.period_s <= 0 && o.*kind.per_km_h <= 0) continue;
      const fs::path out = dir / fmt::format("{}_s{}_{:016x}.{}.rou.xml", stem, seed, h, kind.name);
      if (!fs::exists(out)) {
        if (kind.pedestrians) {
          // Pedestrians only where the net has room for them: lanes that explicitly allow them
          // (sidewalks, shared paths) or crossings / walking areas. Default-permission lanes
          // would also take them, but that puts people walking on car lanes.
          if (!NetFileHasPedestrianWays(net_abs))
            return Status::InvalidArgument(fmt::format(
                "extra pedestrians (sumo.extra_ped_period_s / extra_ped_per_km_h): net '{}' has no sidewalk, crossing or walking area; set sumo.add_sidewalks: "
                "true to have netconvert guess them",
                net_abs));
        }
        const fs::path tmp = dir / fmt::format("tmp-{}-{:016x}-{}", static_cast<long>(::getpid()), h, kind.name);
        fs::create_directories(tmp, ec);
        const std::vector<std::string> argv = TripsCommand(net_abs, tmp.string(), begin, o.extra_demand_duration_s, kind, o, seed);
        const auto t0 = std::chrono::steady_clock::now();
        auto run = runner_->Run(argv);
        if (!run.ok() || run->exit_code != 0 || !fs::exists(tmp / "routes.rou.xml")) {
          std::string why = !run.ok()               ? run.status().ToString()
                            : run->exit_code != 0   ? fmt::format("exit status {}", run->exit_code)
                                                    : "exit status 0 but no routes.rou.xml written";
          std::string tail = run.ok() ? run->output : "";
          if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
          fs::remove_all(tmp, ec);
          return Status::Internal(fmt::format("extra {} demand for scenario '{}' (seed {}): randomTrips.py failed ({}): {}\n{}", kind.name,
                                              scenario, seed, why, CommandLine(argv), tail));
        }
        fs::rename(tmp / "routes.rou.xml", out, ec);
        if (ec) {
          const std::string msg = ec.message();
          fs::remove_all(tmp, ec);
          return Status::IoError(fmt::format("extra demand: rename → '{}': {}", out.string(), msg));
        }
        fs::remove_all(tmp, ec);
        log::Info("sim: extra {} demand for '{}' (seed {}, {}) → {} in {:.1f} s", kind.name, net_abs, seed,
                  o.*kind.per_km_h > 0 ? fmt::format("{} /h/km", o.*kind.per_km_h) : fmt::format("every {} s", o.*kind.period_s), out.string(),
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      }
      files.push_back(out.string());
    }
    it = routes_.emplace(key, std::move(files)).first;
  }
  if (it->second.empty()) return Status::Ok();
  std::string extra;
  for (const auto& f : it->second) extra += (extra.empty() ? "" : ",") + f;
  if (cfg) {
    // "-r" on the command line replaces the config's route files: list them all.
    std::string all;
    for (const auto& f : routes) all += f + ",";
    args->insert(args->end(), {"-r", all + extra});
  } else if (auto r_it = std::find(args->begin(), args->end(), "-r"); r_it != args->end()) {
    *(r_it + 1) += "," + extra;
  } else {
    args->insert(args->end(), {"-r", extra});
  }
  return Status::Ok();
}

}  // namespace rdar::sim
