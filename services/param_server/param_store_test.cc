#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/core/weights.h"
#include "services/param_server/param_store.h"

namespace rdar::param_server {
namespace {

namespace fs = std::filesystem;

std::string TempDir() {
  static int n = 0;
  auto p = fs::path(::testing::TempDir()) / ("pstore_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

WeightSnapshotData Snap(uint64_t version, uint64_t arch = 7, size_t n = 1000) {
  WeightSnapshotData s;
  s.model_name = "rdar_c";
  s.arch_hash = arch;
  s.version = version;
  s.params.resize(n);
  for (size_t i = 0; i < n; ++i) s.params[i] = 0.5f * version + 0.001f * i;
  s.producer = "learner/0";
  s.created_unix_ns = 123;
  s.Seal();
  return s;
}

ParamStoreOptions Opts(const std::string& dir) {
  ParamStoreOptions o;
  o.checkpoint_dir = dir;
  o.keep_checkpoints = 3;
  return o;
}

TEST(SnapshotFile, RoundTripAndCorruption) {
  const std::string dir = TempDir();
  const std::string path = dir + "/x.rdarw";
  ASSERT_TRUE(WriteSnapshotFile(path, Snap(4)).ok());
  auto r = ReadSnapshotFile(path);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->params, Snap(4).params);
  EXPECT_EQ(r->version, 4u);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  // Flip one byte in the middle of the params.
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(200);
    f.put('\x7f');
  }
  auto bad = ReadSnapshotFile(path);
  ASSERT_FALSE(bad.ok());
  EXPECT_TRUE(bad.status().IsCorruption());
  EXPECT_NE(bad.status().message().find("checksum"), std::string::npos) << bad.status();
  // Truncated.
  fs::resize_file(path, 100);
  EXPECT_TRUE(ReadSnapshotFile(path).status().IsCorruption());
  EXPECT_TRUE(ReadSnapshotFile(dir + "/missing.rdarw").status().IsNotFound());
}

TEST(ParamStore, AcceptsNewerRejectsStaleWrongArchAndBadChecksum) {
  ParamStore store(Opts(TempDir()));
  ASSERT_TRUE(store.Submit(Snap(1)).ok());
  ASSERT_TRUE(store.Submit(Snap(2)).ok());
  EXPECT_TRUE(store.Submit(Snap(1)).IsOutOfRange());
  EXPECT_TRUE(store.Submit(Snap(3, /*arch=*/8)).IsMismatch());
  auto bad = Snap(3);
  bad.params[5] = 42.f;  // checksum no longer matches
  EXPECT_TRUE(store.Submit(bad).IsCorruption());
  auto other = Snap(3);
  other.model_name = "other";
  other.Seal();
  EXPECT_TRUE(store.Submit(other).IsMismatch());
  const auto c = store.counters();
  EXPECT_EQ(c.accepted, 2u);
  EXPECT_EQ(c.rejected_stale, 1u);
  EXPECT_EQ(c.rejected_arch, 2u);
  EXPECT_EQ(c.rejected_checksum, 1u);
  EXPECT_EQ(store.Latest()->version, 2u);
}

// The latest version again from its producer with the same weights is a repeat (a learner resends
// a version that readers may have lost): accepted, counted, not stored again. The same version
// with other weights, or from someone else, is refused as a version conflict.
TEST(ParamStore, TheLatestAgainFromItsProducerIsARepeatAnythingElseAtItsVersionIsRefused) {
  const std::string dir = TempDir();
  ParamStore store(Opts(dir));
  ASSERT_TRUE(store.Submit(Snap(1)).ok());
  ASSERT_TRUE(store.Submit(Snap(2)).ok());
  const auto files_before = std::distance(fs::directory_iterator(dir), fs::directory_iterator());
  auto again = Snap(2);
  again.created_unix_ns = 456;  // sent later: the weights are what counts
  ASSERT_TRUE(store.Submit(again).ok());
  auto other_weights = Snap(2);
  other_weights.params[3] += 1.f;
  other_weights.Seal();
  const Status w = store.Submit(other_weights);
  EXPECT_TRUE(w.IsOutOfRange()) << w;
  EXPECT_NE(w.message().find("held already"), std::string::npos) << w;
  auto other_producer = Snap(2);
  other_producer.producer = "learner/1";
  EXPECT_TRUE(store.Submit(other_producer).IsOutOfRange());
  const auto c = store.counters();
  EXPECT_EQ(c.accepted, 2u);
  EXPECT_EQ(c.repeats, 1u);
  EXPECT_EQ(c.rejected_stale, 2u);
  EXPECT_EQ(store.Latest()->version, 2u);
  EXPECT_EQ(store.Latest()->params, Snap(2).params);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), files_before);
  // A restarted store (restored from its checkpoint) knows the producer too: the repeat holds.
  ParamStore restored(Opts(dir));
  ASSERT_TRUE(restored.Restore().ok());
  EXPECT_TRUE(restored.Submit(again).ok());
  EXPECT_EQ(restored.counters().repeats, 1u);
}

// A model name that cannot be a file name (NUL, '/', leading '.') is refused before anything is
// written: its checkpoint would land elsewhere and be lost on restart (found by fuzz_snapshot).
TEST(ParamStore, RefusesModelNamesThatAreNotFileSafe) {
  const std::string dir = TempDir();
  ParamStore store(Opts(dir));
  for (std::string name : {std::string("a\0b", 3), std::string("../x"), std::string(".hidden"), std::string(""),
                           std::string(200, 'm')}) {
    auto s = Snap(1);
    s.model_name = name;
    s.Seal();
    EXPECT_TRUE(store.Submit(s).IsMismatch()) << name.size();
  }
  EXPECT_EQ(store.counters().accepted, 0u);
  EXPECT_TRUE(fs::is_empty(dir) || !fs::exists(dir));
  ASSERT_TRUE(store.Submit(Snap(1)).ok());
}

TEST(ParamStore, RestoresLatestAndKeepsOnlyNewest) {
  const std::string dir = TempDir();
  {
    ParamStore store(Opts(dir));
    for (uint64_t v = 1; v <= 5; ++v) ASSERT_TRUE(store.Submit(Snap(v)).ok());
  }
  int files = 0;
  for (auto& e : fs::directory_iterator(dir)) files += e.path().extension() == ".rdarw";
  EXPECT_EQ(files, 3);
  ParamStore restored(Opts(dir));
  ASSERT_TRUE(restored.Restore().ok());
  ASSERT_TRUE(restored.Latest().has_value());
  EXPECT_EQ(restored.Latest()->version, 5u);
  EXPECT_EQ(restored.Latest()->params, Snap(5).params);
  EXPECT_EQ(restored.counters().restored_version, 5u);
  // The restored architecture is enforced.
  EXPECT_TRUE(restored.Submit(Snap(6, 99)).IsMismatch());
  EXPECT_TRUE(restored.Submit(Snap(6)).ok());
}

TEST(ParamStore, CorruptedNewestIsRefusedAndPreviousUsed) {
  const std::string dir = TempDir();
  std::string newest;
  {
    ParamStore store(Opts(dir));
    ASSERT_TRUE(store.Submit(Snap(1)).ok());
    ASSERT_TRUE(store.Submit(Snap(2)).ok());
    newest = store.CheckpointPath("rdar_c", 2);
  }
  {
    std::fstream f(newest, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(120);
    f.put('\x01');
  }
  ParamStore restored(Opts(dir));
  std::vector<std::string> refusals;
  ASSERT_TRUE(restored.Restore(&refusals).ok());
  ASSERT_EQ(refusals.size(), 1u);
  EXPECT_NE(refusals[0].find(newest), std::string::npos) << refusals[0];
  EXPECT_NE(refusals[0].find("Corruption"), std::string::npos) << refusals[0];
  ASSERT_TRUE(restored.Latest().has_value());
  EXPECT_EQ(restored.Latest()->version, 1u);
  EXPECT_EQ(restored.counters().refused_files, 1u);
}

TEST(ParamStoreOptions, Validate) {
  ParamStoreOptions o;
  EXPECT_FALSE(o.Validate().ok());  // no dir
  o.checkpoint_dir = "/tmp/x";
  EXPECT_TRUE(o.Validate().ok());
  o.keep_checkpoints = 0;
  EXPECT_TRUE(o.Validate().IsOutOfRange());
}

}  // namespace
}  // namespace rdar::param_server
