// Extra demand generation (extra_demand.h) through the command-runner seam: the randomTrips.py
// argv built for given options, the route files added to the SUMO args, caching, and a failing
// program as a clear error that leaves nothing behind; and the real ProcessRunner (no shell).
#include "common/sim/extra_demand.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include <gtest/gtest.h>

#include "common/sim/command_runner.h"

namespace rdar::sim {
namespace {
namespace fs = std::filesystem;

// Records each argv; succeeds by writing the -r file (as randomTrips.py does), or fails after
// writing a partial trips file.
class FakeRunner final : public CommandRunner {
 public:
  Result<CommandResult> Run(const std::vector<std::string>& argv) override {
    calls.push_back(argv);
    auto arg = [&](const std::string& flag) {
      for (size_t i = 0; i + 1 < argv.size(); ++i)
        if (argv[i] == flag) return argv[i + 1];
      return std::string();
    };
    std::ofstream(arg("-o")) << "<trips>";  // randomTrips writes the trips first
    if (fail) return CommandResult{1, "Traceback (most recent call last):\nValueError: boom"};
    std::ofstream(arg("-r")) << "<routes/>";
    return CommandResult{0, "Success."};
  }
  std::vector<std::vector<std::string>> calls;
  bool fail = false;
};

class ExtraDemandTest : public ::testing::Test {
 protected:
  ExtraDemandTest() {
    fs::create_directories(dir);
    std::ofstream(net) << "<net/>";
    o.extra_demand_dir = dir + "/xd";
  }
  ~ExtraDemandTest() override { fs::remove_all(dir); }
  std::vector<std::string> Folder() const {
    std::vector<std::string> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(o.extra_demand_dir, ec)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  }

  const std::string dir = (fs::temp_directory_path() / ("wtest_extra_demand_" + std::to_string(::getpid()))).string();
  const std::string net = dir + "/town.net.xml";
  SumoOptions o;
  FakeRunner runner;
  ExtraDemand demand{&runner, "/opt/sumo"};
};

TEST_F(ExtraDemandTest, NothingAskedRunsNothing) {
  std::vector<std::string> args = {"-n", net};
  ASSERT_TRUE(demand.AddTo(o, "town", 7, &args).ok());
  EXPECT_TRUE(runner.calls.empty());
  EXPECT_EQ(args, (std::vector<std::string>{"-n", net}));
}

TEST_F(ExtraDemandTest, BicyclesOnANetGiveTheRandomTripsArgvAndARouteFile) {
  o.extra_bike_period_s = 2.5;
  std::vector<std::string> args = {"-n", net};
  ASSERT_TRUE(demand.AddTo(o, "my_town", 7, &args).ok());
  ASSERT_EQ(runner.calls.size(), 1u);
  const std::vector<std::string>& argv = runner.calls[0];
  ASSERT_EQ(argv.size(), 20u) << CommandLine(argv);
  const std::string tmp = fs::path(argv[5]).parent_path().string();
  EXPECT_EQ(fs::path(tmp).parent_path().string(), o.extra_demand_dir);
  EXPECT_EQ(fs::path(tmp).filename().string().rfind("tmp-" + std::to_string(::getpid()) + "-", 0), 0u) << tmp;
  EXPECT_EQ(argv, (std::vector<std::string>{"python3", "/opt/sumo/tools/randomTrips.py", "-n", net, "-o", tmp + "/trips.xml", "-r",
                                            tmp + "/routes.rou.xml", "-b", "0", "-e", "3600", "-p", "2.5", "--prefix", "rdar_xbike",
                                            "--seed", "218", "--vehicle-class", "bicycle"}))
      << CommandLine(argv);
  ASSERT_EQ(args.size(), 4u);
  EXPECT_EQ(args[2], "-r");
  const fs::path out = args[3];
  EXPECT_EQ(out.parent_path().string(), o.extra_demand_dir);
  EXPECT_EQ(out.filename().string().rfind("town_s7_", 0), 0u) << out;
  EXPECT_EQ(out.filename().string().substr(out.filename().string().size() - 13), ".bike.rou.xml");
  EXPECT_EQ(Folder(), std::vector<std::string>{out.filename().string()}) << "the temporary folder is gone";
  // Generated once: the same request (in this or a new instance) reuses the file.
  std::vector<std::string> again = {"-n", net};
  ASSERT_TRUE(demand.AddTo(o, "my_town", 7, &again).ok());
  ExtraDemand fresh(&runner, "/opt/sumo");
  std::vector<std::string> third = {"-n", net};
  ASSERT_TRUE(fresh.AddTo(o, "my_town", 7, &third).ok());
  EXPECT_EQ(runner.calls.size(), 1u);
  EXPECT_EQ(again, args);
  EXPECT_EQ(third, args);
}

TEST_F(ExtraDemandTest, CarsAndBusesForAConfigKeepItsRoutesAndBegin) {
  std::ofstream(dir + "/city.sumocfg") << "<configuration><input><net-file value=\"town.net.xml\"/>"
                                          "<route-files value=\"a.rou.xml,b.rou.xml\"/></input><time><begin value=\"100\"/></time>"
                                          "</configuration>";
  for (const char* r : {"/a.rou.xml", "/b.rou.xml"}) std::ofstream(dir + r) << "<routes/>";
  o.extra_car_period_s = 3;
  o.extra_bus_period_s = 30;
  o.extra_demand_duration_s = 600;
  std::vector<std::string> args = {"-c", dir + "/city.sumocfg"};
  ASSERT_TRUE(demand.AddTo(o, "city", 2, &args).ok());
  ASSERT_EQ(runner.calls.size(), 2u);
  const auto& car = runner.calls[0];
  const auto& bus = runner.calls[1];
  EXPECT_EQ(std::vector<std::string>(car.begin() + 8, car.end()),
            (std::vector<std::string>{"-b", "100", "-e", "700", "-p", "3", "--prefix", "rdar_xcar", "--seed", "65", "--vehicle-class",
                                      "passenger", "--min-distance", "200", "--validate"}));
  EXPECT_EQ(std::vector<std::string>(bus.begin() + 8, bus.end()),
            (std::vector<std::string>{"-b", "100", "-e", "700", "-p", "30", "--prefix", "rdar_xbus", "--seed", "66", "--vehicle-class", "bus",
                                      "--min-distance", "300", "--validate"}));
  ASSERT_EQ(args.size(), 4u);
  EXPECT_EQ(args[2], "-r");
  // "-r" replaces the config's route files: theirs first, then the car and bus files.
  const std::string routes = args[3];
  EXPECT_EQ(routes.rfind(dir + "/a.rou.xml," + dir + "/b.rou.xml," + o.extra_demand_dir + "/town_s2_", 0), 0u) << routes;
  EXPECT_NE(routes.find(".car.rou.xml,"), std::string::npos) << routes;
  EXPECT_EQ(routes.substr(routes.size() - 12), ".bus.rou.xml") << routes;
}

// Demand by density (sumo.extra_*_per_km_h): randomTrips.py --insertion-density instead of -p, its
// own files (another cache key than the same kinds by period), and a kind given both ways refused.
TEST_F(ExtraDemandTest, DemandByDensityAsksRandomTripsForDeparturesPerKmOfLane) {
  std::ofstream(dir + "/city.sumocfg") << "<configuration><input><net-file value=\"town.net.xml\"/></input></configuration>";
  o.extra_car_per_km_h = 12.5;
  o.extra_bike_per_km_h = 4;
  std::vector<std::string> args = {"-c", dir + "/city.sumocfg"};
  ASSERT_TRUE(demand.AddTo(o, "city", 2, &args).ok());
  ASSERT_EQ(runner.calls.size(), 2u);
  const auto& bike = runner.calls[0];
  const auto& car = runner.calls[1];
  EXPECT_EQ(std::vector<std::string>(bike.begin() + 8, bike.begin() + 14),
            (std::vector<std::string>{"-b", "0", "-e", "3600", "--insertion-density", "4"}));
  EXPECT_EQ(std::vector<std::string>(car.begin() + 8, car.begin() + 14),
            (std::vector<std::string>{"-b", "0", "-e", "3600", "--insertion-density", "12.5"}));
  EXPECT_EQ(std::find(car.begin(), car.end(), "-p"), car.end());
  // The same periods by period are other files.
  SumoOptions by_period = o;
  by_period.extra_car_per_km_h = 0;
  by_period.extra_bike_per_km_h = 0;
  by_period.extra_car_period_s = 12.5;
  by_period.extra_bike_period_s = 4;
  std::vector<std::string> args2 = {"-c", dir + "/city.sumocfg"};
  ASSERT_TRUE(demand.AddTo(by_period, "city", 2, &args2).ok());
  EXPECT_EQ(runner.calls.size(), 4u);
  EXPECT_NE(args, args2);
  SumoOptions both = o;
  both.extra_car_period_s = 2;
  const std::string why = both.Validate().ToString();
  EXPECT_NE(why.find("sumo.extra_car_period_s = 2 and sumo.extra_car_per_km_h = 12.5"), std::string::npos) << why;
  SumoOptions tiny;
  tiny.extra_ped_per_km_h = 0.001;
  EXPECT_NE(tiny.Validate().ToString().find("sumo.extra_ped_per_km_h"), std::string::npos);
}

TEST_F(ExtraDemandTest, AFailingProgramIsAnInternalErrorNamingItAndLeavesNothing) {
  o.extra_bike_period_s = 2.5;
  runner.fail = true;
  std::vector<std::string> args = {"-n", net};
  const Status s = demand.AddTo(o, "my_town", 7, &args);
  ASSERT_TRUE(s.IsInternal()) << s;
  const std::string m = s.ToString();
  for (const char* part : {"randomTrips.py", "my_town", "seed 7", "exit status 1", "ValueError: boom", "--prefix rdar_xbike"})
    EXPECT_NE(m.find(part), std::string::npos) << part << " not in: " << m;
  EXPECT_EQ(args, (std::vector<std::string>{"-n", net}));
  EXPECT_TRUE(Folder().empty()) << "left: " << Folder().front();
  // Not remembered as done: the next request runs it again.
  runner.fail = false;
  ASSERT_TRUE(demand.AddTo(o, "my_town", 7, &args).ok());
  EXPECT_EQ(runner.calls.size(), 2u);
  EXPECT_EQ(Folder().size(), 1u);
}

TEST_F(ExtraDemandTest, PedestriansOnANetWithoutSidewalksAreRefusedBeforeAnyRun) {
  o.extra_ped_period_s = 1;
  std::vector<std::string> args = {"-n", net};
  const Status s = demand.AddTo(o, "my_town", 7, &args);
  EXPECT_TRUE(s.IsInvalidArgument()) << s;
  EXPECT_NE(s.ToString().find("add_sidewalks"), std::string::npos) << s;
  EXPECT_TRUE(runner.calls.empty());
}

TEST(ProcessRunner, PassesArgumentsVerbatimAndReportsHowTheProgramEnded) {
  ProcessRunner run;
  auto printed = run.Run({"printf", "%s|", "a b", "it's", "$HOME", ">x"});
  ASSERT_TRUE(printed.ok()) << printed.status();
  EXPECT_EQ(printed->exit_code, 0);
  EXPECT_EQ(printed->output, "a b|it's|$HOME|>x|") << "no shell: spaces, quotes, $ and > are plain characters";
  auto both = run.Run({"sh", "-c", "echo out; echo err >&2; exit 3"});
  ASSERT_TRUE(both.ok()) << both.status();
  EXPECT_EQ(both->exit_code, 3);
  EXPECT_NE(both->output.find("out"), std::string::npos);
  EXPECT_NE(both->output.find("err"), std::string::npos);
  auto killed = run.Run({"sh", "-c", "kill -9 $$"});
  ASSERT_TRUE(killed.ok());
  EXPECT_EQ(killed->exit_code, 128 + 9);
  auto stdin_closed = run.Run({"cat"});
  ASSERT_TRUE(stdin_closed.ok());
  EXPECT_EQ(stdin_closed->output, "") << "stdin is /dev/null: the program does not wait for input";
  EXPECT_TRUE(run.Run({"rdar-no-such-program-x"}).status().IsNotFound());
  EXPECT_TRUE(run.Run({}).status().IsInvalidArgument());
}

}  // namespace
}  // namespace rdar::sim
