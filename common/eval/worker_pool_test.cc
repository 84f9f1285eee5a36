// WorkerPool and PoolWorker: a shell script stands in for the worker program (it speaks the line
// protocol, can fail a job, die on one, refuse to start or hang), so the master side is tested on
// real processes and pipes; the worker side is tested in process over pipes.
#include "common/eval/worker_pool.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace rdar::eval {
namespace {

namespace fs = std::filesystem;

// "<n>": answers "R <pid> <n>"; "err <x>": "E bad <x>"; "die <file>": dies by SIGKILL the first
// time (it creates <file>), answers on the next; "hang": sleeps; a worker started with START=fail
// answers "F" at once.
const char* kScript = R"(
if [ "$START" = fail ]; then echo "F no simulator here"; exit 1; fi
while read -r tag payload; do
  case "$payload" in
    die\ *) f=${payload#die }; if [ ! -e "$f" ]; then : > "$f"; kill -9 $$; fi; echo "R survived";;
    err\ *) echo "E bad ${payload#err }";;
    hang) exec sleep 30;;
    *) echo "R $$ $payload";;
  esac
done
)";

PoolOptions ShellPool(int workers, const std::string& start = "ok") {
  PoolOptions o;
  o.program = "/bin/sh";
  o.argv = {"sh", "-c", std::string("START=") + start + "; " + kScript};
  o.workers = workers;
  return o;
}

std::string TmpDir(const std::string& name) {
  const std::string d = fs::temp_directory_path().string() + "/rdar_pool_test_" + std::to_string(::getpid()) + "_" + name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

bool NoChildLeft() { return ::waitpid(-1, nullptr, WNOHANG) == -1 && errno == ECHILD; }

TEST(WorkerPool, EveryJobIsAnsweredOnceAcrossTheWorkers) {
  std::vector<PoolJob> jobs;
  for (int i = 0; i < 12; ++i) jobs.push_back({std::to_string(i)});
  jobs.push_back({"err disk full"});
  WorkerPool pool(ShellPool(3));
  std::map<size_t, PoolEvent> got;
  std::set<std::string> pids;
  std::set<int> slots;
  Status s = pool.Run(jobs, [&](const PoolEvent& e) {
    EXPECT_TRUE(got.emplace(e.job, e).second) << "job " << e.job << " answered twice";
    slots.insert(e.worker);
  }, {});
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_EQ(got.size(), jobs.size());
  EXPECT_EQ(pool.unanswered(), 0u);
  for (int i = 0; i < 12; ++i) {
    const PoolEvent& e = got.at(static_cast<size_t>(i));
    EXPECT_EQ(e.kind, PoolEvent::kDone);
    const size_t sp = e.text.find(' ');
    ASSERT_NE(sp, std::string::npos) << e.text;
    EXPECT_EQ(e.text.substr(sp + 1), std::to_string(i));  // the reply is this job's
    pids.insert(e.text.substr(0, sp));
  }
  EXPECT_EQ(got.at(12).kind, PoolEvent::kFailed);
  EXPECT_EQ(got.at(12).text, "bad disk full");
  EXPECT_EQ(pids.size(), 3u);  // three processes shared the work
  EXPECT_EQ(slots, (std::set<int>{0, 1, 2}));
  EXPECT_TRUE(NoChildLeft());
}

TEST(WorkerPool, AWorkerThatDiesIsReplacedAndItsJobRetriedOrReportedLost) {
  const std::string dir = TmpDir("die");
  // Retried once: the job runs again on a fresh worker and is answered once; the others are not
  // disturbed. Without retries the job is reported lost with how its worker ended.
  std::vector<PoolJob> jobs = {{"0"}, {"die " + dir + "/a", 1}, {"2"}, {"die " + dir + "/b", 0}, {"4"}, {"5"}};
  WorkerPool pool(ShellPool(2));
  std::map<size_t, PoolEvent> got;
  Status s = pool.Run(jobs, [&](const PoolEvent& e) { EXPECT_TRUE(got.emplace(e.job, e).second) << "job " << e.job << " twice"; }, {});
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_EQ(got.size(), jobs.size());
  EXPECT_EQ(got.at(1).kind, PoolEvent::kDone);
  EXPECT_EQ(got.at(1).text, "survived");
  EXPECT_EQ(got.at(3).kind, PoolEvent::kLost);
  EXPECT_EQ(got.at(3).text, "worker died (signal 9)");
  for (size_t j : {0u, 2u, 4u, 5u}) EXPECT_EQ(got.at(j).kind, PoolEvent::kDone) << j;
  EXPECT_TRUE(NoChildLeft());
  fs::remove_all(dir);
}

TEST(WorkerPool, AWorkerThatCannotStartStopsThePool) {
  WorkerPool pool(ShellPool(2, "fail"));
  int answers = 0;
  Status s = pool.Run({{"0"}, {"1"}, {"2"}}, [&](const PoolEvent&) { ++answers; }, {});
  EXPECT_EQ(s.kind(), ErrorKind::kUnavailable);
  EXPECT_NE(s.message().find("cannot start: no simulator here"), std::string::npos) << s;
  EXPECT_EQ(answers, 0);
  EXPECT_TRUE(NoChildLeft());
}

TEST(WorkerPool, ASignalStopsItCleanly) {
  InstallStopSignals();
  ASSERT_FALSE(StopSignalled());
  // One worker answers job 0, a signal arrives, the other is still on a job that never ends.
  std::vector<PoolJob> jobs = {{"hang"}, {"1"}, {"2"}, {"3"}};
  WorkerPool pool(ShellPool(2));
  std::vector<size_t> answered;
  Status s = pool.Run(jobs, [&](const PoolEvent& e) {
    answered.push_back(e.job);
    ::raise(SIGTERM);
  }, [] { return StopSignalled(); });
  EXPECT_TRUE(StopSignalled());
  EXPECT_EQ(s.kind(), ErrorKind::kAborted) << s;
  EXPECT_EQ(answered, std::vector<size_t>{1});  // no job after the signal
  EXPECT_EQ(pool.unanswered(), 3u);
  EXPECT_TRUE(NoChildLeft());  // the hanging worker was terminated and reaped
}

TEST(PoolWorker, AnswersEachJobLineUntilThePipeCloses) {
  int to_worker[2], from_worker[2];
  ASSERT_EQ(::pipe(to_worker), 0);
  ASSERT_EQ(::pipe(from_worker), 0);
  const std::string input = "J 7\nJ fail\nX what\nJ two\n";
  ASSERT_EQ(::write(to_worker[1], input.data(), input.size()), static_cast<ssize_t>(input.size()));
  ::close(to_worker[1]);
  PoolWorker w(to_worker[0], from_worker[1]);
  std::vector<std::string> payloads;
  const int rc = w.Serve([&](const std::string& p) -> Result<std::string> {
    payloads.push_back(p);
    if (p == "fail") return Status::NotFound("no such scenario");
    if (p == "two") return std::string("line one\nline two");
    return "ok " + p;
  });
  w.Fatal(Status::Internal("late"));
  ::close(from_worker[1]);
  ::close(to_worker[0]);
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(payloads, (std::vector<std::string>{"7", "fail", "two"}));
  std::string out;
  char buf[512];
  ssize_t n;
  while ((n = ::read(from_worker[0], buf, sizeof buf)) > 0) out.append(buf, static_cast<size_t>(n));
  ::close(from_worker[0]);
  EXPECT_EQ(out, "R ok 7\nE " + Status::NotFound("no such scenario").ToString() + "\nE unknown command 'X what'\nR line one line two\nF " +
                     Status::Internal("late").ToString() + "\n");
}

}  // namespace
}  // namespace rdar::eval
