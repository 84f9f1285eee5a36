// rdar_rogue: a hostile participant for tests (not a service). Joins an experiment's DDS domain
// (with or without DDS Security, with whatever enclave it is given) and, in turn, publishes
// malformed Trajectories (every kind of rogue_samples.h plus a 100 MB sample), malformed
// WeightSnapshots on the weights and the submit topics, DriveCommands for sim_workers it does not
// own, and then floods trajectories and commands as fast as the writers take them. Well-formed
// bases are genuine samples it reads off the topics when it can (so "duplicate" is a true
// replay), else fabricated from the config (model, scene spec). Writes a JSON report: what it sent
// by kind (with the refusal reason each receiver must count), what it received per topic, which
// writers/readers DDS refused to create and how many peers each writer matched.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "common/core/clock.h"
#include "common/core/log.h"
#include "common/rl/model.h"
#include "common/rl/unroll_testing.h"
#include "common/service/service.h"
#include "common/transport/dds.h"
#include "common/transport/msg_convert.h"
#include "common/transport/unroll_convert.h"
#include "idl/rdarPubSubTypes.h"
#include "services/common/rdar_config.h"
#include "tests/rogue/rogue_samples.h"

using namespace rdar;
using nlohmann::json;

namespace {

double Now() { return SystemClock::Get().NowSeconds(); }

struct Rogue {
  std::unique_ptr<transport::Participant> part;
  json report = {{"sent", json::object()}, {"received", json::object()}, {"refused_endpoints", json::array()},
                 {"matched", json::object()}, {"write_failures", 0}};

  template <typename P>
  std::unique_ptr<transport::Writer<P>> W(const std::string& topic, const char* profile) {
    auto w = part->MakeWriter<P>(topic, profile);
    if (!w.ok()) {
      report["refused_endpoints"].push_back("writer " + topic + ": " + w.status().message());
      return nullptr;
    }
    return std::move(w).value();
  }
  template <typename P>
  std::unique_ptr<transport::Reader<P>> R(const std::string& topic, const char* profile) {
    auto r = part->MakeReader<P>(topic, profile);
    if (!r.ok()) {
      report["refused_endpoints"].push_back("reader " + topic + ": " + r.status().message());
      return nullptr;
    }
    return std::move(r).value();
  }
  // Counts one sent sample of `kind` (its topic and the reason the receiver must count).
  template <typename P>
  void Send(transport::Writer<P>* w, const typename P::type& s, const std::string& kind, const std::string& reason,
            double timeout_s = 5.0) {
    if (!w) return;
    Status st = w->Write(s, timeout_s);
    if (!st.ok()) {
      report["write_failures"] = report["write_failures"].get<int>() + 1;
      return;
    }
    json& k = report["sent"][kind];
    if (k.is_null()) k = {{"count", 0}, {"reason", reason}, {"topic", w->topic()}};
    k["count"] = k["count"].get<int>() + 1;
  }
  void Received(const std::string& topic, int n = 1) {
    json& r = report["received"][topic];
    r = (r.is_null() ? 0 : r.get<int>()) + n;
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"RDAR rogue participant (tests only): publishes malformed trajectories, weight snapshots and drive "
               "commands on an experiment's domain, floods them, and reports what it sent and received as JSON"};
  std::string config, report_path, security = "config", enclave, keystore, workers_csv;
  double wait_s = 20, flood_s = 3, spacing_s = 0.3, linger_s = 2;
  int repeat = 2;
  long long huge_mb = 100;
  app.add_option("--config", config, "the experiment's YAML (domain, prefix, scene spec, model)")->required()->check(CLI::ExistingFile);
  app.add_option("--report", report_path, "JSON report file")->required();
  app.add_option("--security", security, "config (as the config says) | none (no certificate at all)");
  app.add_option("--enclave", enclave, "enclave to use inside the keystore (a certificate of another role)");
  app.add_option("--keystore", keystore, "keystore folder (e.g. one with a CA of the rogue's own)");
  app.add_option("--workers", workers_csv, "sim_worker ids to command, comma-separated (default: those seen on Health)");
  app.add_option("--wait-s", wait_s, "seconds to wait for genuine samples to copy (trajectory, weights v>=1, owned workers)");
  app.add_option("--flood-s", flood_s, "seconds of flooding at the end");
  app.add_option("--spacing-s", spacing_s, "pause between malformed snapshots (readers keep only the latest), s");
  app.add_option("--repeat", repeat, "rounds of every malformed trajectory kind");
  app.add_option("--huge-mb", huge_mb, "size of the oversized trajectory, MB (0 = none)");
  app.add_option("--linger-s", linger_s, "seconds to stay (and read) after the last write");
  CLI11_PARSE(app, argc, argv);
  log::InitLogging("rogue/0");

  service::ServiceContext ctx;
  ctx.role = "rogue";
  std::unique_ptr<ConfigSection> root, own;
  Status st = service::LoadServiceConfig(config, "rogue", &ctx, &root, &own);
  ctx.root = root.get();
  ctx.section = own.get();
  service::RdarSection rdar;
  if (st.ok()) st = service::LoadRdarSection(ctx, &rdar);
  if (!st.ok()) {
    std::fprintf(stderr, "rdar_rogue: config error: %s\n", st.ToString().c_str());
    return 2;
  }
  transport::ExperimentOptions ex = ctx.experiment;
  if (security == "none") ex.security.enabled = false;
  else if (security != "config") {
    std::fprintf(stderr, "rdar_rogue: --security '%s': expected config | none\n", security.c_str());
    return 2;
  }
  if (!enclave.empty()) ex.security.enclave = enclave;
  if (!keystore.empty()) ex.security.keystore = keystore;
  auto model = rl::RdarModel::Create(rdar.model, ctx.scene);
  if (!model.ok()) {
    std::fprintf(stderr, "rdar_rogue: %s\n", model.status().ToString().c_str());
    return 2;
  }

  Rogue r;
  r.report["security"] = ex.security.enabled;
  r.report["enclave"] = ex.security.enabled ? transport::EnclaveDir(ex, "rogue/0") : "";
  auto part = transport::Participant::Create(ex, "rogue/0");
  if (!part.ok()) {
    // A participant DDS Security will not even create (e.g. a document that fails its own checks).
    r.report["participant_refused"] = part.status().ToString();
    std::ofstream(report_path) << r.report.dump(1) << "\n";
    std::fprintf(stderr, "rdar_rogue: participant refused: %s\n", part.status().ToString().c_str());
    return 0;
  }
  r.part = std::move(part).value();
  namespace tp = transport::topics;
  namespace pf = transport::profiles;
  auto traj_in = r.R<msg::TrajectoryPubSubType>(tp::kTrajectory, pf::kTrajectoryReader);
  auto weights_in = r.R<msg::WeightSnapshotPubSubType>(tp::kWeights, pf::kWeightsReader);
  auto submit_in = r.R<msg::WeightSnapshotPubSubType>(tp::kWeightsSubmit, pf::kSubmitReader);
  auto health_in = r.R<msg::HealthPubSubType>(tp::kHealth, pf::kStatsReader);
  auto tput_in = r.R<msg::ThroughputPubSubType>(tp::kThroughput, pf::kStatsReader);
  auto traj_out = r.W<msg::TrajectoryPubSubType>(tp::kTrajectory, pf::kTrajectoryWriter);
  auto weights_out = r.W<msg::WeightSnapshotPubSubType>(tp::kWeights, pf::kWeightsWriter);
  auto submit_out = r.W<msg::WeightSnapshotPubSubType>(tp::kWeightsSubmit, pf::kSubmitWriter);

  std::set<std::string> workers;
  std::map<std::string, std::string> owner;
  for (size_t a = 0, b; a < workers_csv.size(); a = b + 1) {
    b = workers_csv.find(',', a);
    if (b == std::string::npos) b = workers_csv.size();
    if (b > a) workers.insert(workers_csv.substr(a, b - a));
  }
  const bool workers_given = !workers.empty();
  msg::Trajectory tin, base_traj;
  msg::WeightSnapshot win, base_snap;
  bool have_traj = false, have_snap = false;
  msg::Health h;
  msg::Throughput tput;
  // Reads everything others wrote (its own samples come back to its readers: skipped).
  const auto self = r.part->guid().guidPrefix;
  eprosima::fastrtps::rtps::GUID_t from;
  auto drain = [&] {
    if (traj_in) while (traj_in->Take(&tin, &from)) {
      if (from.guidPrefix == self) continue;
      r.Received(traj_in->topic());
      if (!have_traj || tin.trajectory_seq() > base_traj.trajectory_seq()) base_traj = tin, have_traj = true;
    }
    if (weights_in) while (weights_in->Take(&win, &from)) {
      if (from.guidPrefix == self) continue;
      r.Received(weights_in->topic());
      if (win.version() >= 1 && (!have_snap || win.version() > base_snap.version())) base_snap = win, have_snap = true;
    }
    if (submit_in) while (submit_in->Take(&win, &from)) {
      if (from.guidPrefix != self) r.Received(submit_in->topic());
    }
    if (health_in) while (health_in->Take(&h, &from)) {
      if (from.guidPrefix == self) continue;
      r.Received(health_in->topic());
      if (h.role() == "sim_worker" && !h.owner().empty() && h.owner() != "rogue/0") owner[h.id()] = h.owner();
    }
    if (tput_in) while (tput_in->Take(&tput, &from)) {
      if (from.guidPrefix != self) r.Received(tput_in->topic());
    }
  };
  // Waits for genuine bases (and owned workers when none were given).
  const double until = Now() + wait_s;
  while (Now() < until) {
    drain();
    if (have_traj && have_snap && (workers_given || !owner.empty())) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (!workers_given) for (const auto& [w, o] : owner) workers.insert(w);
  r.report["base_trajectory"] = have_traj ? "genuine" : "fabricated";
  r.report["base_snapshot"] = have_snap ? "genuine" : "fabricated";

  // Bases: genuine if read, else fabricated from the config.
  rl::Unroll base;
  if (have_traj) {
    transport::UnrollFromMsg(base_traj, &base);
  } else {
    rl::testing::RandomUnrollOptions ro;
    ro.T = rdar.unroll_length;
    ro.k_max = rdar.sampling.k_max;
    ro.arch_hash = (*model)->arch_hash();
    base = rl::testing::MakeRandomUnroll(ctx.scene, ro, 7);
    base.actor_id = "actor/0";
    base.trajectory_seq = 1;
  }
  WeightSnapshotData snap;
  if (have_snap) {
    snap = transport::SnapshotFromMsg(base_snap);
  } else {
    snap = nn::ExportSnapshot((*model)->InitParams(), 1);
    snap.producer = "learner/0";
  }

  msg::Trajectory out;
  // 1. Malformed trajectories (the replay last in each round: it copies the genuine base).
  for (int rep = 0; rep < repeat; ++rep) {
    for (auto& b : rogue::MalformedUnrolls(base, ctx.scene, 1'000'000'000'000ull * (rep + 1))) {
      transport::UnrollToMsg(b.unroll, &out);
      r.Send(traj_out.get(), out, "trajectory_" + b.kind, b.reason);
      drain();
    }
  }
  if (huge_mb > 0) {
    rl::Unroll u = base;
    u.trajectory_seq += 9'000'000'000'000ull;
    u.scenes[0].agents.assign(static_cast<size_t>(huge_mb) * 1000 * 1000 / sizeof(float), 0.5f);
    transport::UnrollToMsg(u, &out);
    r.Send(traj_out.get(), out, "trajectory_100MB", "too_large", 120.0);
    out = msg::Trajectory();
    drain();
  }
  // 2. Malformed snapshots, to the consumers (weights) and to the param server (submit).
  msg::WeightSnapshot sm;
  for (auto& b : rogue::MalformedSnapshots(snap)) {
    b.snapshot.producer = "rogue/0";
    transport::SnapshotToMsg(b.snapshot, &sm);
    r.Send(weights_out.get(), sm, "weights_" + b.kind, b.reason);
    r.Send(submit_out.get(), sm, "submit_" + b.kind, b.reason);
    const double t = Now() + spacing_s;
    while (Now() < t) { drain(); std::this_thread::sleep_for(std::chrono::milliseconds(10)); }
  }
  // 3. Commands for workers it does not own (RESET, STEP, RELEASE as "rogue/0"), and one misaddressed.
  std::map<std::string, std::unique_ptr<transport::Writer<msg::DriveCommandPubSubType>>> cmd_out;
  for (const auto& w : workers) {
    auto cw = r.W<msg::DriveCommandPubSubType>(tp::SimCommand(w), pf::kCommandWriter);
    if (cw) cw->WaitForMatched(1, 3.0);
    cmd_out[w] = std::move(cw);
  }
  msg::DriveCommand cmd;
  uint64_t seq = 1;
  auto command = [&](const std::string& w, const std::string& addressed_to, msg::CommandKind kind, const std::string& label,
                     const std::string& reason) {
    cmd.worker_id(addressed_to);
    cmd.actor_id("rogue/0");
    cmd.kind(kind);
    cmd.request_seq(seq++);
    cmd.episode_id(1);
    cmd.scenario_seed(1);
    cmd.scenario_set("train");
    cmd.accel(1.f);
    cmd.curvature(0.f);
    r.Send(cmd_out[w].get(), cmd, label, reason);
  };
  const auto pause = [&] { std::this_thread::sleep_for(std::chrono::duration<double>(spacing_s / 10)); drain(); };
  for (const auto& w : workers) {
    command(w, w, msg::CMD_RESET, "command_reset", "owned");
    pause();
    command(w, w, msg::CMD_STEP, "command_step", "owned");
    pause();
    command(w, w, msg::CMD_RELEASE, "command_release", "owned");
    pause();
    command(w, w + "x", msg::CMD_STEP, "command_misaddressed", "bad_command");
    pause();
  }
  drain();
  // 4. Flood: a spec-hash-broken trajectory and a command to every worker per round, for flood_s.
  rl::Unroll fl = base;
  fl.spec_hash ^= 0x5a5aull;
  transport::UnrollToMsg(fl, &out);
  const double flood_end = Now() + flood_s;
  const double flood_start = Now();
  uint64_t fseq = 3'000'000'000'000ull;
  while (Now() < flood_end) {
    out.trajectory_seq(fseq++);
    r.Send(traj_out.get(), out, "flood_trajectory", "spec_hash", 1.0);
    for (const auto& w : workers) command(w, w, msg::CMD_STEP, "flood_command", "owned");
    drain();
  }
  r.report["flood_seconds"] = Now() - flood_start;
  // Everything written is delivered (reliable writers) before the report is final.
  if (traj_out) (void)traj_out->WaitForAcks(30.0);
  if (weights_out) (void)weights_out->WaitForAcks(10.0);
  if (submit_out) (void)submit_out->WaitForAcks(10.0);
  for (auto& [w, cw] : cmd_out) if (cw) (void)cw->WaitForAcks(10.0);
  const double linger_end = Now() + linger_s;
  while (Now() < linger_end) { drain(); std::this_thread::sleep_for(std::chrono::milliseconds(20)); }
  // Readers matched by each writer, its own reader on the same topic not counted (-1: no writer).
  auto matched = [&](const auto& w, bool own_reader) { return w ? w->matched() - (own_reader ? 1 : 0) : -1; };
  r.report["matched"] = {{"trajectory", matched(traj_out, traj_in != nullptr)},
                         {"weights", matched(weights_out, weights_in != nullptr)},
                         {"weights_submit", matched(submit_out, submit_in != nullptr)}};
  for (auto& [w, cw] : cmd_out) r.report["matched"]["sim/" + w + "/cmd"] = matched(cw, false);
  r.report["workers"] = workers;
  std::ofstream(report_path) << r.report.dump(1) << "\n";
  std::printf("%s\n", r.report.dump().c_str());
  return 0;
}
