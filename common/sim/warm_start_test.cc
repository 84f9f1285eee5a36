// The warm-start cache logic (warm_start.h) through its seams: a fake simulation and an in-memory
// state store count the steps, loads, claims and publications of each start; and the real
// DirectoryStateStore's claim and publication between threads (each claim is its own flock).
#include "common/sim/warm_start.h"

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <stdexcept>
#include <thread>

#include <unistd.h>

#include <gtest/gtest.h>

#include "common/sim/sumo_home.h"

namespace rdar::sim {
namespace {
namespace fs = std::filesystem;

// Files of the fake store, shared with the fake engine (which "saves" and "loads" them).
using Files = std::map<std::string, std::string>;

// A simulation whose state is the history that produced it: "load(seed)", then "+n" per Steps;
// a start from a file has the file's history.
class FakeEngine final : public WarmupEngine {
 public:
  explicit FakeEngine(Files* files) : files_(files) {}
  Status Start(uint64_t seed, const std::string& file) override {
    ++loads;
    if (file.empty()) {
      state = "load(" + std::to_string(seed) + ")";
      return Status::Ok();
    }
    const auto it = files_->find(file);
    if (it == files_->end()) return Status::NotFound("no state file " + file);
    if (it->second == "torn") return Status::InvalidArgument("malformed state file " + file);
    state = it->second;
    return Status::Ok();
  }
  void Steps(int n) override {
    state += "+" + std::to_string(n);
    steps += n;
  }
  void SaveState(const std::string& file) override { (*files_)[file] = state; }
  // What Start(seed, "") + Steps(n) + SaveState would write, without touching this engine's state.
  Status FreshState(uint64_t seed, int n, const std::string& file) override {
    if (!fresh_error.ok()) return fresh_error;
    (*files_)[file] = "load(" + std::to_string(seed) + ")+" + std::to_string(n);
    ++fresh;
    steps += n;
    return Status::Ok();
  }

  std::string state;
  int loads = 0, steps = 0, fresh = 0;
  Status fresh_error;  // what FreshState returns instead of a state, when not ok

 private:
  Files* files_;
};

// States in memory; every claim is counted, and a hook may play another process that publishes
// while this one waits for the claim.
class FakeStore final : public StateStore {
 public:
  explicit FakeStore(Files* files) : files_(files) {}
  std::string PathOf(const std::string& name) const override { return "mem:/" + name; }
  bool Exists(const std::string& name) const override { return files_->count(PathOf(name)) > 0; }
  Result<std::unique_ptr<Claim>> Acquire(const std::string& name) override {
    ++claims;
    if (!held_.insert(name).second) ADD_FAILURE() << "claim '" << name << "' taken twice (a real store would deadlock)";
    if (on_acquire) on_acquire(name);
    return std::unique_ptr<Claim>(new Held(&held_, name));
  }
  Status Publish(const std::string& name, const std::function<void(const std::string&)>& write) override {
    const std::string tmp = "mem:/tmp/" + name;
    write(tmp);
    (*files_)[PathOf(name)] = files_->at(tmp);
    files_->erase(tmp);
    published.push_back(name);
    return Status::Ok();
  }
  void Remove(const std::string& name) override {
    files_->erase(PathOf(name));
    removed.push_back(name);
  }

  int claims = 0;
  std::vector<std::string> published, removed;
  std::function<void(const std::string&)> on_acquire;

 private:
  class Held final : public Claim {
   public:
    Held(std::set<std::string>* held, std::string name) : held_(held), name_(std::move(name)) {}
    ~Held() override { held_->erase(name_); }

   private:
    std::set<std::string>* held_;
    std::string name_;
  };
  Files* files_;
  std::set<std::string> held_;
};

class WarmStartTest : public ::testing::Test {
 protected:
  WarmStartTest() {
    opt.step_s = 0.2;
    opt.warmup_s = 120;  // 600 base steps
    sumo.state_cache_dir = "unused: the fake store keeps the files";
  }
  // One Reset's warm start, on a new engine.
  WarmStartResult Start(uint64_t seed, int warm, StateStore* s) {
    engine = std::make_unique<FakeEngine>(&files);
    auto r = WarmStart(opt, sumo, s, engine.get()).Run(scenario, seed, warm);
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? r.value() : WarmStartResult{};
  }
  std::string SeedState(uint64_t seed, int warm) const { return StateName(scenario, "s", seed, warm, opt, sumo); }

  SimOptions opt;
  SumoOptions sumo;
  Files files;
  FakeStore store{&files};
  std::unique_ptr<FakeEngine> engine;
  const std::string scenario = "/nonexistent/town_7";
};

TEST_F(WarmStartTest, WithoutAStoreEveryStartWarmsUpFromItsLoad) {
  for (int i = 0; i < 2; ++i) {
    const WarmStartResult r = Start(5, 700, nullptr);
    EXPECT_FALSE(r.from_cache);
    EXPECT_EQ(r.warmup_steps, 700);
    EXPECT_EQ(engine->state, "load(5)+700");
  }
  EXPECT_TRUE(files.empty());
}

TEST_F(WarmStartTest, ACachedSeedStateCostsNoWarmup) {
  const WarmStartResult first = Start(5, 700, &store);
  EXPECT_FALSE(first.from_cache);
  EXPECT_EQ(first.warmup_steps, 700);
  EXPECT_EQ(store.published, std::vector<std::string>{SeedState(5, 700)});
  EXPECT_EQ(store.claims, 1);
  // The first episode, too, starts from a fresh load + the file, like every later one.
  EXPECT_EQ(engine->loads, 1);
  EXPECT_EQ(engine->state, "load(5)+700");

  const WarmStartResult again = Start(5, 700, &store);
  EXPECT_TRUE(again.from_cache);
  EXPECT_EQ(again.warmup_steps, 0);
  EXPECT_EQ(engine->steps, 0);
  EXPECT_EQ(engine->loads, 1) << "one start, from the file";
  EXPECT_EQ(store.claims, 1) << "an existing state needs no claim";
  EXPECT_EQ(store.published.size(), 1u);
  EXPECT_EQ(engine->state, "load(5)+700");

  // Another seed or warm-up length is another state.
  EXPECT_FALSE(Start(6, 700, &store).from_cache);
  EXPECT_FALSE(Start(5, 701, &store).from_cache);
  EXPECT_EQ(store.published.size(), 3u);
}

TEST_F(WarmStartTest, AClaimantThatWaitedUsesTheStateTheOtherProcessPublished) {
  // While this process waits for the claim, another one computes and publishes the state.
  store.on_acquire = [&](const std::string& name) { files[store.PathOf(name)] = "load(5)+700(other process)"; };
  const WarmStartResult r = Start(5, 700, &store);
  EXPECT_EQ(store.claims, 1);
  EXPECT_TRUE(r.from_cache);
  EXPECT_EQ(engine->steps, 0);
  EXPECT_TRUE(store.published.empty());
  EXPECT_EQ(engine->state, "load(5)+700(other process)");
}

TEST_F(WarmStartTest, AStateThatCannotBeLoadedIsReplacedByAFreshWarmup) {
  files[store.PathOf(SeedState(5, 700))] = "torn";
  const WarmStartResult r = Start(5, 700, &store);
  EXPECT_FALSE(r.from_cache);
  EXPECT_EQ(store.removed, std::vector<std::string>{SeedState(5, 700)});
  EXPECT_EQ(r.warmup_steps, 700);
  EXPECT_EQ(engine->state, "load(5)+700");
  EXPECT_EQ(files.at(store.PathOf(SeedState(5, 700))), "load(5)+700");
  EXPECT_TRUE(Start(5, 700, &store).from_cache);
}

// A warm-up in a fresh process that fails (the sumo program missing or refusing the scenario) is
// the start's error, as the engine said it, and publishes nothing.
TEST_F(WarmStartTest, AFailedFreshWarmupIsTheErrorAndPublishesNothing) {
  engine = std::make_unique<FakeEngine>(&files);
  engine->fresh_error = Status::Internal("warm-up of scenario 'x' in a fresh sumo process failed (exit status 1)");
  auto r = WarmStart(opt, sumo, &store, engine.get()).Run(scenario, 3, 700);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().ToString(), engine->fresh_error.ToString());
  EXPECT_TRUE(store.published.empty());
  EXPECT_TRUE(files.empty());
  sumo.warmup_checkpoint_s = 10;  // a chain's first checkpoint too
  auto c = WarmStart(opt, sumo, &store, engine.get()).Run(scenario, 3, 700);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().ToString(), engine->fresh_error.ToString());
  EXPECT_TRUE(files.empty());
}

TEST_F(WarmStartTest, CheckpointsAreComputedOnceAndSharedByTheSeedsOfAChain) {
  sumo.warmup_checkpoint_s = 10;  // 50 steps
  sumo.warmup_chains = 2;
  // Seed 4 (chain 0), 130 steps past the base: checkpoints 0, 1, 2, then 30 steps.
  const WarmStartResult a = Start(4, 730, &store);
  EXPECT_EQ(a.warmup_steps, 600 + 50 + 50 + 30);
  EXPECT_EQ(engine->state, "load(0)+600+50+50+30") << "the chain's seed, each checkpoint from the previous file";
  auto ck = [&](uint64_t chain, int c) { return StateName(scenario, "c", chain, 600 + c * 50, opt, sumo); };
  EXPECT_EQ(store.published, (std::vector<std::string>{ck(0, 0), ck(0, 1), ck(0, 2), SeedState(4, 730)}));
  // Seed 6 (chain 0), 180 past: only checkpoint 3 is new.
  store.published.clear();
  const WarmStartResult b = Start(6, 780, &store);
  EXPECT_EQ(b.warmup_steps, 50 + 30);
  EXPECT_EQ(engine->state, "load(0)+600+50+50+50+30");
  EXPECT_EQ(store.published, (std::vector<std::string>{ck(0, 3), SeedState(6, 780)}));
  // Seed 5 is chain 1: its own traffic, from its own first checkpoint.
  store.published.clear();
  const WarmStartResult c = Start(5, 610, &store);
  EXPECT_EQ(c.warmup_steps, 600 + 10);
  EXPECT_EQ(engine->state, "load(1)+600+10");
  EXPECT_EQ(store.published, (std::vector<std::string>{ck(1, 0), SeedState(5, 610)}));
}

TEST_F(WarmStartTest, StartsOnCheckpointsLoadTheEpisodeSeedAndWriteNoSeedState) {
  sumo.warmup_checkpoint_s = 10;
  sumo.start_on_checkpoints = true;
  const WarmStartResult first = Start(8, 730, &store);  // newest checkpoint at or before: 2
  EXPECT_FALSE(first.from_cache);
  EXPECT_EQ(first.warmup_steps, 700);
  EXPECT_EQ(engine->state, "load(0)+600+50+50");
  EXPECT_EQ(engine->loads, 3) << "2 checkpoint loads, then the episode's seed again";
  EXPECT_EQ(engine->fresh, 1) << "the chain's first checkpoint, from a fresh load, in a fresh process";
  const WarmStartResult later = Start(9, 749, &store);  // the same checkpoint
  EXPECT_TRUE(later.from_cache);
  EXPECT_EQ(later.warmup_steps, 0);
  EXPECT_EQ(engine->loads, 1);
  EXPECT_EQ(engine->state, "load(0)+600+50+50");
  for (const auto& [path, state] : files) EXPECT_EQ(path.find("_s"), std::string::npos) << path;
}

// A start from a state file begins at the file's time: read from its <snapshot> element, as SUMO
// wrote it; a file that is not a state is an error that names it.
TEST(StateFileTime, IsTheSnapshotsTimeAsWritten) {
  const fs::path dir = fs::temp_directory_path() / ("rdar_state_time_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream(dir / name) << text;
    return (dir / name).string();
  };
  const std::string ok = write("ok.xml", "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- generated by libsumo\n<configuration>\n"
                                         "<begin value=\"0\"/>\n</configuration>\n-->\n<snapshot xmlns:xsi=\"x\" version=\"1.15.0\" "
                                         "time=\"240.60\" type=\"micro\">\n<vehicle id=\"car1\" depart=\"3.00\"/>\n</snapshot>\n");
  auto t = StateFileTime(ok);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(*t, "240.60");
  auto missing = StateFileTime((dir / "missing.xml").string());
  EXPECT_EQ(missing.status().kind(), ErrorKind::kNotFound);
  auto routes = StateFileTime(write("routes.xml", "<routes><vehicle id=\"car1\" depart=\"3.00\"/></routes>"));
  EXPECT_EQ(routes.status().kind(), ErrorKind::kCorruption);
  EXPECT_NE(routes.status().ToString().find("routes.xml"), std::string::npos) << routes.status();
  auto no_time = StateFileTime(write("notime.xml", "<snapshot version=\"1.15.0\" type=\"micro\"></snapshot>"));
  EXPECT_EQ(no_time.status().kind(), ErrorKind::kCorruption);
  auto bad = StateFileTime(write("bad.xml", "<snapshot time=\"soon\"></snapshot>"));
  EXPECT_EQ(bad.status().kind(), ErrorKind::kCorruption);
  fs::remove_all(dir);
}

TEST(StateName, IsStableAndNamesScenarioTagAndSeed) {
  // The name existing caches hold (a change silently recomputes every cached state): no scenario
  // files, so no content enters it.
  EXPECT_EQ(StateName("/nonexistent/town_7", "s", 5, 700, SimOptions{}, SumoOptions{}), "town_7_s5_f2717ea700a840cc.xml");
  const fs::path dir = fs::temp_directory_path() / ("wtest_state_name_" + std::to_string(::getpid()));
  fs::create_directories(dir / "town_3");
  std::ofstream(dir / "town_3" / "net.net.xml") << "<net/>";
  SimOptions opt;
  SumoOptions sumo;
  const std::string name = StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo);
  EXPECT_EQ(name.rfind("town_3_s12_", 0), 0u) << name;
  EXPECT_EQ(name.size(), std::string("town_3_s12_").size() + 16 + 4) << name;
  EXPECT_EQ(name, StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo));
  EXPECT_NE(name, StateName((dir / "town_3").string(), "s", 12, 901, opt, sumo));
  sumo.warmup_checkpoint_s = 10;
  EXPECT_NE(name, StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo)) << "chain states are other states";
  sumo.warmup_checkpoint_s = 0;
  sumo.extra_bike_per_km_h = 5;
  EXPECT_NE(name, StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo)) << "extra demand is another traffic";
  sumo.extra_bike_per_km_h = 0;
  // A touched file (a copy, a checkout) is the same scenario; a rewritten one is another.
  fs::last_write_time(dir / "town_3" / "net.net.xml", fs::file_time_type(std::chrono::seconds(1700000001)));
  EXPECT_EQ(name, StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo));
  std::ofstream(dir / "town_3" / "net.net.xml") << "<net> </net>";
  EXPECT_NE(name, StateName((dir / "town_3").string(), "s", 12, 900, opt, sumo));
  fs::remove_all(dir);
}

// A .sumocfg's states are keyed by every file it names: the same scenario copied elsewhere keeps
// them, an edited route file (the config itself unchanged) does not.
TEST(StateName, FollowsTheFilesASumocfgNamesNotItsPath) {
  const fs::path dir = fs::temp_directory_path() / ("wtest_state_cfg_" + std::to_string(::getpid()));
  auto write = [](const fs::path& f, const std::string& text) { std::ofstream(f) << text; };
  for (const char* d : {"a", "b"}) {
    fs::create_directories(dir / d);
    write(dir / d / "city.sumocfg",
          "<configuration><input><net-file value=\"city.net.xml\"/><route-files value=\"city.rou.xml\"/></input></configuration>");
    write(dir / d / "city.net.xml", "<net/>");
    write(dir / d / "city.rou.xml", "<routes/>");
  }
  const SimOptions opt;
  const SumoOptions sumo;
  auto name = [&](const char* d) { return StateName((dir / d / "city.sumocfg").string(), "s", 3, 600, opt, sumo); };
  const std::string a = name("a");
  EXPECT_EQ(a, name("b")) << "the same files elsewhere are the same scenario";
  write(dir / "b" / "city.rou.xml", "<routes><vehicle id=\"x\"/></routes>");
  EXPECT_NE(a, name("b")) << "an edited route file is another scenario";
  EXPECT_EQ(a, name("a"));
  fs::remove_all(dir);
}

class DirectoryStateStoreTest : public ::testing::Test {
 protected:
  void TearDown() override { fs::remove_all(dir); }
  const std::string dir = (fs::temp_directory_path() / ("wtest_state_store_" + std::to_string(::getpid()))).string();
  DirectoryStateStore store{dir};
};

TEST_F(DirectoryStateStoreTest, PublishesWholeFilesOnly) {
  EXPECT_EQ(store.PathOf("a.xml"), dir + "/a.xml");
  EXPECT_FALSE(store.Exists("a.xml"));
  ASSERT_TRUE(store.Publish("a.xml", [&](const std::string& tmp) {
    EXPECT_NE(tmp, store.PathOf("a.xml"));
    std::ofstream(tmp) << "half";
    EXPECT_FALSE(store.Exists("a.xml")) << "visible before it is complete";
    std::ofstream(tmp, std::ios::app) << " and whole";
  }).ok());
  EXPECT_TRUE(store.Exists("a.xml"));
  std::ifstream in(store.PathOf("a.xml"));
  std::string text;
  std::getline(in, text);
  EXPECT_EQ(text, "half and whole");
  // A writer that fails half-way leaves nothing behind.
  EXPECT_THROW(store.Publish("b.xml",
                             [](const std::string& tmp) {
                               std::ofstream(tmp) << "half";
                               throw std::runtime_error("saveState failed");
                             }),
               std::runtime_error);
  EXPECT_FALSE(store.Exists("b.xml"));
  std::vector<std::string> left;
  for (const auto& e : fs::directory_iterator(dir)) left.push_back(e.path().filename().string());
  EXPECT_EQ(left, std::vector<std::string>{"a.xml"});
  store.Remove("a.xml");
  EXPECT_FALSE(store.Exists("a.xml"));
}

TEST_F(DirectoryStateStoreTest, AConcurrentClaimantWaitsForTheHolder) {
  auto held = store.Acquire("s.xml");
  ASSERT_TRUE(held.ok()) << held.status();
  EXPECT_TRUE(fs::exists(dir + "/s.xml.lock"));
  std::atomic<bool> got{false}, saw_state{false};
  std::thread other([&] {
    DirectoryStateStore second(dir);  // as another process would: its own descriptor
    auto claim = second.Acquire("s.xml");
    EXPECT_TRUE(claim.ok()) << claim.status();
    saw_state = second.Exists("s.xml");
    got = true;
  });
  // However long the holder takes, the other claimant does not get in before it releases.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_FALSE(got.load());
  ASSERT_TRUE(store.Publish("s.xml", [](const std::string& tmp) { std::ofstream(tmp) << "state"; }).ok());
  held.value().reset();
  other.join();
  EXPECT_TRUE(got.load());
  EXPECT_TRUE(saw_state.load()) << "the claimant finds what the holder published";
  // Another name is another claim: no waiting.
  auto a = store.Acquire("x.xml");
  auto b = store.Acquire("y.xml");
  EXPECT_TRUE(a.ok() && b.ok());
}

TEST(SumoHome, SettledToTheDefaultWhenUnsetAndReadBack) {
  const char* before = std::getenv("SUMO_HOME");
  const std::string saved = before ? before : "";
  ::setenv("SUMO_HOME", "/opt/my_sumo", 1);
  EXPECT_TRUE(SettleSumoHome().ok());
  EXPECT_EQ(SumoHome().value(), "/opt/my_sumo") << "a set value is kept";
  ::unsetenv("SUMO_HOME");
  const auto unset = SumoHome();
  EXPECT_TRUE(unset.status().IsNotFound());
  EXPECT_NE(unset.status().ToString().find("SUMO_HOME"), std::string::npos);
  const Status s = SettleSumoHome();
  if (fs::is_directory(kDefaultSumoHome)) {
    EXPECT_TRUE(s.ok()) << s;
    EXPECT_EQ(SumoHome().value(), kDefaultSumoHome);
  } else {
    EXPECT_TRUE(s.IsNotFound());
    EXPECT_NE(s.ToString().find("SUMO_HOME"), std::string::npos);
  }
  if (before) ::setenv("SUMO_HOME", saved.c_str(), 1);
  else ::unsetenv("SUMO_HOME");
}

}  // namespace
}  // namespace rdar::sim
