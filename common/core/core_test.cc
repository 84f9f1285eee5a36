#include <cstdio>
#include <fstream>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include <pthread.h>
#include <sched.h>

#include "common/core/affinity.h"
#include "common/core/budget.h"
#include "common/core/config.h"
#include "common/core/hash.h"
#include "common/core/status.h"
#include "common/core/checksum.h"
#include "common/core/weights.h"
#include <cstring>
#include <filesystem>
#include <iterator>

namespace rdar {
namespace {

Result<int> Half(int x) {
  if (x % 2) return Status::InvalidArgument("odd");
  return x / 2;
}
Status UseHalf(int x, int* out) {
  RDAR_ASSIGN_OR_RETURN(*out, Half(x));
  return Status::Ok();
}

TEST(Status, KindsAndMessages) {
  EXPECT_TRUE(Status::Ok().ok());
  Status s = Status::Corruption("bad checksum");
  EXPECT_TRUE(s.IsCorruption());
  EXPECT_FALSE(s.IsNotFound());
  EXPECT_EQ(s.ToString(), "Corruption: bad checksum");
  EXPECT_EQ(s.WithContext("ckpt").message(), "ckpt: bad checksum");
  int v = 0;
  EXPECT_TRUE(UseHalf(4, &v).ok());
  EXPECT_EQ(v, 2);
  EXPECT_TRUE(UseHalf(3, &v).IsInvalidArgument());
}

struct DemoOptions {
  int batch = 8;
  double lr = 1e-3;
  std::string name = "x";
  Status LoadFrom(ConfigSection& s) {
    RDAR_RETURN_IF_ERROR(s.Read("batch", &batch));
    RDAR_RETURN_IF_ERROR(s.Read("lr", &lr));
    RDAR_RETURN_IF_ERROR(s.Read("name", &name));
    return Status::Ok();
  }
  Status Validate() const { return CheckRange("demo.batch", batch, 1, 64); }
};

std::string WriteTemp(const std::string& text) {
  std::string path = ::testing::TempDir() + "/cfg_" + std::to_string(std::rand()) + ".yaml";
  std::ofstream(path) << text;
  return path;
}

Status LoadDemo(const std::string& text, DemoOptions* o) {
  std::string path = WriteTemp(text);
  RDAR_ASSIGN_OR_RETURN(YAML::Node root, LoadYamlFile(path));
  ConfigSection top(root, path);
  RDAR_ASSIGN_OR_RETURN(ConfigSection demo, top.Section("demo"));
  return LoadAndValidate(demo, o);
}

TEST(Config, ReadsValuesAndKeepsDefaults) {
  DemoOptions o;
  ASSERT_TRUE(LoadDemo("demo:\n  batch: 16\n", &o).ok());
  EXPECT_EQ(o.batch, 16);
  EXPECT_DOUBLE_EQ(o.lr, 1e-3);
}

TEST(Config, UnknownKeyNamesFileAndKey) {
  DemoOptions o;
  Status s = LoadDemo("demo:\n  bacth: 16\n", &o);
  ASSERT_TRUE(s.IsInvalidArgument());
  EXPECT_NE(s.message().find("demo.bacth"), std::string::npos) << s;
  EXPECT_NE(s.message().find("unknown key"), std::string::npos) << s;
  EXPECT_NE(s.message().find(".yaml"), std::string::npos) << s;
}

// A YAML complex key ("? [a, b]") is refused with a message, not an exception (found by fuzz_config:
// the unknown-key check converted every key to a string and aborted the process).
TEST(Config, ComplexKeyIsAnErrorNotACrash) {
  DemoOptions o;
  Status s = LoadDemo("demo:\n  ? [a, b]\n  : 16\n", &o);
  ASSERT_TRUE(s.IsInvalidArgument()) << s;
  EXPECT_NE(s.message().find("section 'demo'"), std::string::npos) << s;
  EXPECT_NE(s.message().find("not a setting name"), std::string::npos) << s;
}

TEST(Config, WrongTypeNamesExpectation) {
  DemoOptions o;
  Status s = LoadDemo("demo:\n  batch: many\n", &o);
  ASSERT_TRUE(s.IsInvalidArgument());
  EXPECT_NE(s.message().find("expected an integer"), std::string::npos) << s;
  EXPECT_NE(s.message().find("'many'"), std::string::npos) << s;
}

TEST(Config, OutOfRangeNamesKeyAndRange) {
  DemoOptions o;
  Status s = LoadDemo("demo:\n  batch: 1000\n", &o);
  ASSERT_TRUE(s.IsOutOfRange());
  EXPECT_NE(s.message().find("demo.batch"), std::string::npos) << s;
  EXPECT_NE(s.message().find("[1, 64]"), std::string::npos) << s;
}

TEST(Config, MissingFileAndSyntaxError) {
  EXPECT_TRUE(LoadYamlFile("/nonexistent/x.yaml").status().IsNotFound());
  auto r = LoadYamlFile(WriteTemp("a: [1, 2\n"));
  ASSERT_FALSE(r.ok());
  EXPECT_TRUE(r.status().IsCorruption());
  EXPECT_NE(r.status().message().find("line"), std::string::npos);
}

}  // namespace
}  // namespace rdar

#include "common/core/bytes.h"

namespace rdar {
namespace {

TEST(Bytes, RoundTripAndBounds) {
  std::vector<uint8_t> b;
  bytes::Put<uint64_t>(&b, 42);
  bytes::PutStr(&b, "hello");
  bytes::Put<float>(&b, 1.5f);
  EXPECT_EQ(b.size(), 8u + 4u + 5u + 4u);
  bytes::Reader<std::vector<uint8_t>> r{b};
  uint64_t v = 0;
  std::string s;
  float f = 0;
  ASSERT_TRUE(r.Get(&v) && r.GetStr(&s) && r.Get(&f));
  EXPECT_EQ(v, 42u);
  EXPECT_EQ(s, "hello");
  EXPECT_EQ(f, 1.5f);
  EXPECT_FALSE(r.Get(&v));  // past the end
  // A length that would wrap pos + n around is refused, and 0 bytes into a null pointer are fine.
  bytes::Reader<std::vector<uint8_t>> w{b, 4};
  char one = 0;
  EXPECT_FALSE(w.Get(&one, SIZE_MAX - 2));
  EXPECT_TRUE(w.Get(nullptr, 0));
  EXPECT_EQ(w.pos, 4u);
}

TEST(Config, Uint64KeysRefuseNegativeValues) {
  std::string path = ::testing::TempDir() + "/cfg_u64.yaml";
  std::ofstream(path) << "a: 18446744073709551615\nb: -3\n";
  ConfigSection s(LoadYamlFile(path).value(), path);
  uint64_t a = 0, b = 7;
  ASSERT_TRUE(s.Read("a", &a).ok());
  EXPECT_EQ(a, 18446744073709551615ull);
  EXPECT_TRUE(s.Read("b", &b).IsInvalidArgument());
  EXPECT_EQ(b, 7u);
}

TEST(Hash, Fnv1aMatchesTheReferenceVectors) {
  // Published FNV-1a 64 test vectors, with the standard offset basis.
  EXPECT_EQ(Fnv1a("", kFnv1aStandardOffset), 0xcbf29ce484222325ull);
  EXPECT_EQ(Fnv1a("a", kFnv1aStandardOffset), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(Fnv1a("foobar", kFnv1aStandardOffset), 0x85944171f73967e8ull);
  // The project's basis (what every stored hash was made with).
  EXPECT_EQ(Fnv1a(""), 1469598103934665603ull);
  EXPECT_EQ(Fnv1a("a"), (1469598103934665603ull ^ 'a') * 1099511628211ull);
  // Continuing a hash is hashing the concatenation.
  EXPECT_EQ(Fnv1a("bar", Fnv1a("foo")), Fnv1a("foobar"));
  // An int64 is its 8 little-endian bytes; a field is its length, then its bytes.
  const unsigned char le[8] = {0x01, 0x02, 0, 0, 0, 0, 0, 0};
  EXPECT_EQ(Fnv1aInt64(0x0201), Fnv1aBytes(le, 8));
  EXPECT_EQ(Fnv1aField("ab"), Fnv1a("ab", Fnv1aInt64(2)));
  EXPECT_NE(Fnv1aField("b", Fnv1aField("a")), Fnv1aField("", Fnv1aField("ab")));
}

}  // namespace
}  // namespace rdar

namespace rdar {
namespace {
TEST(TimeBudget, AddsPerPhaseInFirstUseOrderAndScopesStopOnce) {
  TimeBudget b;
  b.Add("b", 0.5);
  b.Add("a", 0.25);
  b.Add("b", 1.0);
  {
    auto s = b.Time("scoped");
    s.Stop();
    s.Stop();  // a second Stop (and the destructor) adds nothing
  }
  ASSERT_EQ(b.phases().size(), 3u);
  EXPECT_EQ(b.phases()[0].name, "b");
  EXPECT_DOUBLE_EQ(b.phases()[0].seconds, 1.5);
  EXPECT_EQ(b.phases()[0].calls, 2u);
  EXPECT_EQ(b.phases()[1].name, "a");
  EXPECT_EQ(b.phases()[2].calls, 1u);
  EXPECT_GE(b.Seconds("scoped"), 0.0);
  EXPECT_LT(b.Seconds("scoped"), 1.0);
  EXPECT_EQ(b.Seconds("none"), 0.0);
}

// A checksum-valid snapshot file whose parameter count times 4 wraps around to the real size
// (regression input of the fuzz_weight_files corpus) is refused, not allocated.
TEST(WeightsFile, ParameterCountThatWrapsIsRefused) {
  WeightSnapshotData s;
  s.model_name = "m";
  s.params = {1.f, 2.f};
  s.Seal();
  const std::string path = ::testing::TempDir() + "/wrap.rdarw";
  ASSERT_TRUE(WriteSnapshotFile(path, s).ok());
  std::string b;
  {
    std::ifstream f(path, std::ios::binary);
    b.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  // Tail of the file: u64 n, u64 params checksum, n floats, u64 file checksum.
  const size_t n_pos = b.size() - 8 - 2 * sizeof(float) - 8 - 8;
  uint64_t n = 0;
  std::memcpy(&n, b.data() + n_pos, 8);
  ASSERT_EQ(n, 2u);
  n += 1ull << 62;  // n * 4 wraps to 8
  std::memcpy(b.data() + n_pos, &n, 8);
  const uint64_t sum = Checksum64(b.data(), b.size() - 8);
  std::memcpy(b.data() + b.size() - 8, &sum, 8);
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(b.data(), static_cast<std::streamsize>(b.size()));
  }
  auto r = ReadSnapshotFile(path);
  ASSERT_FALSE(r.ok());
  EXPECT_TRUE(r.status().IsCorruption()) << r.status().ToString();
  EXPECT_NE(r.status().message().find("do not fit"), std::string::npos) << r.status().ToString();
}

// A folder where a checkpoint file is expected is an IoError, not an exception (the stream
// buffer throws std::ios_failure when it reads a directory; found by fuzz_learner_checkpoint).
TEST(WeightsFile, FolderIsAnIoError) {
  const std::string dir = ::testing::TempDir() + "/a_folder.rdarw";
  std::filesystem::create_directories(dir);
  auto r = ReadSnapshotFile(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_TRUE(r.status().IsIoError() || r.status().IsCorruption() || r.status().IsNotFound()) << r.status().ToString();
}

}  // namespace
}  // namespace rdar

#include <thread>

#include "common/core/signal.h"

namespace rdar {
namespace {
TEST(WakeSignal, ANotificationBeforeTheWaitIsNotLostAndTimeoutsReturnFalse) {
  WakeSignal s;
  EXPECT_FALSE(s.WaitFor(0.001));  // nothing notified
  s.Notify();                      // e.g. a sample arrived while the loop was polling
  EXPECT_TRUE(s.WaitFor(10.0));    // returns at once
  EXPECT_FALSE(s.WaitFor(0.001));  // consumed
  std::thread t([&s] { s.Notify(); });  // before or during the wait: sticky either way
  EXPECT_TRUE(s.WaitFor(30.0));         // woken by the other thread
  t.join();
}
}  // namespace
}  // namespace rdar

namespace rdar {
namespace {
// Every uint64 version round-trips through its file name (a 20-digit one was written and then not
// listed: lost on restart; found by fuzz_snapshot); names past uint64 or not numbers are skipped.
TEST(WeightsFile, EveryVersionIsListedFromItsFileName) {
  const std::string dir = ::testing::TempDir() + "/list_versions";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (uint64_t v : {uint64_t{0}, uint64_t{7}, uint64_t{9999999999999999999ull}, uint64_t{15284372710365331463ull},
                     std::numeric_limits<uint64_t>::max()}) {
    std::ofstream(dir + "/" + SnapshotFileName("m", v)) << "x";
  }
  for (const char* junk : {"m-v18446744073709551616.rdarw", "m-v123456789012345678901.rdarw", "m-v12a.rdarw", "m-v.rdarw"}) {
    std::ofstream(dir + "/" + junk) << "x";
  }
  const auto files = ListSnapshotFiles(dir);
  ASSERT_EQ(files.size(), 5u);
  EXPECT_EQ(files[0].version, std::numeric_limits<uint64_t>::max());
  EXPECT_EQ(files[1].version, 15284372710365331463ull);
  EXPECT_EQ(files[2].version, 9999999999999999999ull);
  EXPECT_EQ(files[3].version, 7u);
  EXPECT_EQ(files[4].version, 0u);
  EXPECT_EQ(files[0].model, "m");
}


// The CPUs a thread may run on (pthread_getaffinity_np), ascending.
std::vector<int> CpusOf(pthread_t t) {
  cpu_set_t s;
  CPU_ZERO(&s);
  EXPECT_EQ(pthread_getaffinity_np(t, sizeof(s), &s), 0);
  std::vector<int> out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &s)) out.push_back(c);
  return out;
}

TEST(Affinity, EveryThreadPinnedAndThreadsStartedLaterInheritItThenUnpinned) {
  const auto cpus = AllowedCpus();
  ASSERT_TRUE(cpus.ok()) << cpus.status().ToString();
  ASSERT_FALSE(cpus->empty());
  // The n-th allowed CPU wraps around; a negative index is refused.
  EXPECT_EQ(*NthAllowedCpu(0), cpus->front());
  EXPECT_EQ(*NthAllowedCpu(static_cast<int>(cpus->size())), cpus->front());
  EXPECT_EQ(*NthAllowedCpu(static_cast<int>(cpus->size()) - 1), cpus->back());
  EXPECT_TRUE(NthAllowedCpu(-1).status().IsInvalidArgument());
  EXPECT_TRUE(PinThisThreadTo(-1).IsInvalidArgument());
  const int cpu = cpus->back();
  // A thread that exists before the pinning, one started after it.
  std::atomic<bool> stop{false};
  std::thread before([&] { while (!stop) std::this_thread::yield(); });
  const auto pinned = PinAllThreadsTo(cpu);
  ASSERT_TRUE(pinned.ok()) << pinned.status().ToString();
  EXPECT_GE(*pinned, 2);  // this thread and `before`
  std::thread after([&] { while (!stop) std::this_thread::yield(); });
  EXPECT_EQ(CpusOf(pthread_self()), std::vector<int>{cpu});
  EXPECT_EQ(CpusOf(before.native_handle()), std::vector<int>{cpu});
  EXPECT_EQ(CpusOf(after.native_handle()), std::vector<int>{cpu});
  stop = true;
  before.join();
  after.join();
  ASSERT_TRUE(UnpinThisThread(*cpus).ok());
  EXPECT_EQ(CpusOf(pthread_self()), *cpus);
  EXPECT_TRUE(UnpinThisThread({}).IsInvalidArgument());
}

}  // namespace
}  // namespace rdar

#include <cstdlib>

#include "common/core/malloc_info.h"

namespace rdar {
namespace {

// The test binaries are not linked to tcmalloc (only the SUMO-stepping binaries are, through
// rdar_sumo_malloc; the sim_worker's log is checked in sim_worker_process_test).
TEST(MallocInfo, ATestBinaryRunsOnGlibcMallocAndSaysSo) {
  if (const char* p = std::getenv("LD_PRELOAD"); p && *p) GTEST_SKIP() << "LD_PRELOAD=" << p;
  const MallocInfo m = CurrentMalloc();
  EXPECT_FALSE(m.tcmalloc);
  EXPECT_EQ(m.name, "glibc malloc");
  EXPECT_EQ(m.library, "");
}

}  // namespace
}  // namespace rdar
