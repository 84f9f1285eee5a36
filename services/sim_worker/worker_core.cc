#include "services/sim_worker/worker_core.h"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>
#include <cerrno>
#include <cstring>

#include <fmt/format.h>

#include "common/core/log.h"
#include "common/transport/msg_convert.h"

namespace rdar::sim_worker {
namespace fs = std::filesystem;

Status WorkerOptions::LoadFrom(ConfigSection& s) {
  RDAR_RETURN_IF_ERROR(s.Read("backend", &legacy_backend));
  sumo_given = s.Has("sumo");
  fake_given = s.Has("fake");
  RDAR_RETURN_IF_ERROR(s.Read("scenarios", &scenarios));
  RDAR_RETURN_IF_ERROR(s.Read("owner_timeout_s", &owner_timeout_s));
  RDAR_RETURN_IF_ERROR(s.Read("report_period_s", &report_period_s));
  RDAR_RETURN_IF_ERROR(s.Read("state_cache", &state_cache));
  RDAR_RETURN_IF_ERROR(s.Read("continue_episodes", &continue_episodes));
  RDAR_RETURN_IF_ERROR(s.Read("default_train_towns", &default_train_towns));
  RDAR_RETURN_IF_ERROR(s.Read("default_eval_towns", &default_eval_towns));
  RDAR_RETURN_IF_ERROR(s.Read("default_eval_seeds", &default_eval_seeds));
  long long master = static_cast<long long>(default_master_seed);
  RDAR_RETURN_IF_ERROR(s.Read("default_master_seed", &master));
  if (master < 0) return s.Invalid("default_master_seed", "expected ≥ 0");
  default_master_seed = static_cast<uint64_t>(master);
  auto sub = [&s](const char* key, auto* opts) -> Status {
    auto sec = s.Section(key);
    if (!sec.ok()) return sec.status();
    return opts->LoadFrom(sec.value());
  };
  RDAR_RETURN_IF_ERROR(sub("sumo", &sumo));
  RDAR_RETURN_IF_ERROR(sub("fake", &fake));
  RDAR_RETURN_IF_ERROR(sub("town", &town));
  return Status::Ok();
}

Status WorkerOptions::Validate() const {
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.owner_timeout_s", owner_timeout_s, 0.1, 86400));
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.report_period_s", report_period_s, 0.01, 3600));
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.continue_episodes", continue_episodes, 0, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.default_train_towns", default_train_towns, 1, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.default_eval_towns", default_eval_towns, 1, 1000));
  RDAR_RETURN_IF_ERROR(CheckRange("sim_worker.default_eval_seeds", default_eval_seeds, 1, 1000));
  RDAR_RETURN_IF_ERROR(sumo.Validate());
  RDAR_RETURN_IF_ERROR(fake.Validate());
  if (scenarios.empty()) RDAR_RETURN_IF_ERROR(town.Validate());
  return Status::Ok();
}

Result<std::pair<std::string, uint64_t>> ScenarioCatalog::Resolve(const std::string& set, uint64_t seed) const {
  if (set == "train" || set == "eval") {
    if (!have_sets_) return std::make_pair(set, seed);
    if (set == "train") {
      if (sets_.train.empty()) return Status::NotFound("the scenario sets have no train towns");
      return std::make_pair(sets_.TrainScenario(seed), seed);
    }
    if (sets_.eval.empty()) return Status::NotFound("the scenario sets have no eval scenarios");
    return sets_.eval[seed % sets_.eval.size()];
  }
  if (set.empty()) return Status::InvalidArgument("scenario_set is empty: expected train, eval or a scenario path");
  std::stringstream ss(set);
  for (std::string part; std::getline(ss, part, ',');)
    if (!part.empty() && !fs::exists(part)) return Status::NotFound(fmt::format("scenario '{}' does not exist", part));
  return std::make_pair(set, seed);
}

WorkerCore::WorkerCore(std::string worker_id, std::unique_ptr<sim::Simulator> sim, ScenarioCatalog catalog,
                       double owner_timeout_s)
    : id_(std::move(worker_id)),
      sim_(std::move(sim)),
      catalog_(std::move(catalog)),
      owner_timeout_s_(owner_timeout_s),
      spec_hash_(sim_->spec().Hash()) {
  // An Observation carries no expert action: the simulator need not read what only the expert
  // looks at (agents 60–80 m away, right-of-way traffic beyond the scene; Simulator::SetExpert).
  sim_->SetExpert(false);
}

void WorkerCore::Refuse(const Status& s, msg::Refusal why, msg::Observation* out) {
  ++counters_.refused;
  out->refusal(why);
  out->error(s.ToString());
}

void WorkerCore::Release() {
  owner_.clear();
  have_episode_ = false;
}

bool WorkerCore::ExpireOwner(double now_s) {
  if (owner_.empty() || now_s - owner_last_s_ < owner_timeout_s_) return false;
  log::Warn("owner '{}' silent for {:.1f} s: worker freed, episode {} dropped", owner_, now_s - owner_last_s_, episode_id_);
  ++counters_.expired;
  Release();
  return true;
}

void WorkerCore::Fill(const sim::StepResult& r, msg::Observation* out) {
  auto timed = budget_.Time("fill");
  out->step(static_cast<uint32_t>(r.step));
  transport::SceneToMsg(r.scene, &out->scene());
  out->reward(static_cast<float>(r.reward));
  out->done(r.done);
  out->truncated(r.truncated);
  out->done_reason(r.done_reason);
  msg::DrivingEvents ev;
  ev.collision(r.events.collision);
  ev.off_road(r.events.off_road);
  ev.red_light(r.events.red_light);
  ev.stop_line(r.events.stop_line);
  ev.comfort(static_cast<float>(r.events.comfort));
  ev.progress_m(static_cast<float>(r.events.progress_m));
  out->events(ev);
  counters_.agents_in_view = r.scene.num_agents();
  if (r.done) {
    ++counters_.episodes;
    if (r.done_reason.rfind("sim_error", 0) == 0) ++counters_.sim_errors;
  }
}

namespace {
// Every field of *o back to its default, a field added to the IDL later included (the whole
// message is reset); only the scene's sequences are kept, emptied, for their capacity (no
// allocation per step). A sequence missing from the list below would merely lose its capacity.
void ClearAnswer(msg::Observation* o) {
  msg::SceneTensors kept = std::move(o->scene());
  *o = msg::Observation();
  for (auto* v : {&kept.ego(), &kept.agents(), &kept.road(), &kept.route()}) v->clear();
  for (auto* v : {&kept.agent_mask(), &kept.road_mask(), &kept.route_mask()}) v->clear();
  kept.agent_ids().clear();
  o->scene(std::move(kept));
}
}  // namespace

void WorkerCore::Handle(const msg::DriveCommand& cmd, double now_s, msg::Observation* out) {
  ++counters_.commands;
  if (!last_actor_.empty() && cmd.actor_id() == last_actor_ && cmd.request_seq() == last_seq_ && cmd.worker_id() == id_) {
    // A resend: its first copy was carried out, its answer lost on the way.
    ++counters_.repeated;
    if (cmd.actor_id() == owner_) owner_last_s_ = now_s;
    *out = last_answer_;
    return;
  }
  const std::string owner_before = owner_;
  Carry(cmd, now_s, out);
  // Only the owner's answers are kept (and a release's, by the actor that held the worker): an
  // answer to another actor must not replace the one its owner may ask for again.
  if (!cmd.actor_id().empty() && (cmd.actor_id() == owner_ || cmd.actor_id() == owner_before)) {
    last_actor_ = cmd.actor_id();
    last_seq_ = cmd.request_seq();
    last_answer_ = *out;
  }
}

void WorkerCore::Carry(const msg::DriveCommand& cmd, double now_s, msg::Observation* out) {
  ClearAnswer(out);
  out->worker_id(id_);
  out->actor_id(cmd.actor_id());
  out->request_seq(cmd.request_seq());
  out->episode_id(cmd.episode_id());
  out->spec_hash(spec_hash_);
  if (cmd.worker_id() != id_) {
    Refuse(Status::InvalidArgument(fmt::format("command for worker '{}' received by worker '{}'", cmd.worker_id(), id_)),
           msg::REFUSAL_BAD_COMMAND, out);
    return;
  }
  if (cmd.actor_id().empty()) {
    Refuse(Status::InvalidArgument("command without actor_id"), msg::REFUSAL_BAD_COMMAND, out);
    return;
  }
  ExpireOwner(now_s);
  if (!owner_.empty() && cmd.actor_id() != owner_) {
    Refuse(Status::PermissionDenied("owned by " + owner_), msg::REFUSAL_OWNED, out);
    return;
  }
  switch (cmd.kind()) {
    case msg::CMD_RELEASE:
      if (!owner_.empty()) log::Info("released by '{}'", owner_);
      Release();
      return;
    case msg::CMD_RESET: {
      const bool claim = owner_.empty();
      sim::EpisodeRequest req;
      const bool train = cmd.scenario_set() == "train";
      if (train && continue_episodes_ > 0 && !continue_town_.empty() && continued_ < continue_episodes_) {
        // In the traffic of the town this worker started last (WorkerOptions::continue_episodes).
        ++continued_;
        req.scenario = continue_town_;
        req.seed = cmd.scenario_seed();
        req.continue_traffic = true;
      } else {
        auto where = catalog_.Resolve(cmd.scenario_set(), cmd.scenario_seed());
        if (!where.ok()) {
          if (!claim) owner_last_s_ = now_s;
          continue_town_.clear();
          Refuse(where.status(), msg::REFUSAL_FAILED, out);
          return;
        }
        req.scenario = where->first;
        req.seed = where->second;
        continue_town_ = train && continue_episodes_ > 0 ? req.scenario : "";
        continued_ = 0;
      }
      const auto t0 = std::chrono::steady_clock::now();
      Result<sim::StepResult> r = Status::Internal("no result");
      try {
        r = sim_->Reset(req);
      } catch (const std::exception& e) {
        r = Status::Internal(fmt::format("simulator exception during reset: {}", e.what()));
      }
      counters_.reset_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      budget_.Add("sim_reset", counters_.reset_ms / 1e3);
      ++counters_.resets;
      if (!r.ok()) {
        continue_town_.clear();  // the next train episode starts from its seed
        // A failed reset claims nothing; an owner keeps the worker but has no episode.
        if (!claim) {
          owner_last_s_ = now_s;
          have_episode_ = false;
        }
        Refuse(r.status(), msg::REFUSAL_FAILED, out);
        return;
      }
      if (claim) log::Info("claimed by '{}'", cmd.actor_id());
      owner_ = cmd.actor_id();
      owner_last_s_ = now_s;
      episode_id_ = cmd.episode_id();
      have_episode_ = true;
      log::Debug("episode {} of '{}' (seed {}) started in {:.0f} ms", episode_id_, req.scenario, req.seed, counters_.reset_ms);
      Fill(*r, out);
      return;
    }
    case msg::CMD_STEP: {
      if (owner_.empty()) {
        Refuse(Status::Aborted("worker is free: send CMD_RESET first"), msg::REFUSAL_BAD_COMMAND, out);
        return;
      }
      owner_last_s_ = now_s;
      if (!have_episode_ || !sim_->episode_running()) {
        Refuse(Status::Aborted("no running episode: send CMD_RESET"), msg::REFUSAL_BAD_COMMAND, out);
        return;
      }
      if (cmd.episode_id() != episode_id_) {
        Refuse(Status::InvalidArgument(
                   fmt::format("episode_id {} is not the running episode {}", cmd.episode_id(), episode_id_)),
               msg::REFUSAL_BAD_COMMAND, out);
        return;
      }
      const sim::Action a{static_cast<double>(cmd.accel()), static_cast<double>(cmd.curvature())};
      const auto t0 = std::chrono::steady_clock::now();
      Result<sim::StepResult> r = Status::Internal("no result");
      try {
        r = sim_->Step(a);
      } catch (const std::exception& e) {
        // Simulators turn their own errors into done; this is the last line of defence.
        sim::StepResult dead;
        dead.done = true;
        dead.truncated = true;
        dead.done_reason = fmt::format("sim_error: {}", e.what());
        dead.scene = scene::Scene::Empty(sim_->spec());
        r = dead;
        have_episode_ = false;
      }
      counters_.step_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      budget_.Add("sim_step", counters_.step_ms / 1e3);
      if (!r.ok()) {
        // The simulators refuse bad actions (NaN, out of range) as InvalidArgument.
        Refuse(r.status(), r.status().IsInvalidArgument() ? msg::REFUSAL_BAD_COMMAND : msg::REFUSAL_FAILED, out);
        return;
      }
      ++counters_.env_steps;
      Fill(*r, out);
      if (r->done) have_episode_ = false;
      return;
    }
  }
  Refuse(Status::InvalidArgument(fmt::format("unknown command kind {}", static_cast<int>(cmd.kind()))),
         msg::REFUSAL_BAD_COMMAND, out);
}

}  // namespace rdar::sim_worker

namespace rdar::sim_worker {

Result<std::string> EnsureDefaultScenarioSets(const WorkerOptions& options, const std::string& run_dir) {
  std::error_code ec;
  const fs::path root = fs::absolute(run_dir, ec);
  if (ec) return Status::IoError(fmt::format("run_dir '{}': {}", run_dir, ec.message()));
  fs::create_directories(root, ec);
  if (ec) return Status::IoError(fmt::format("cannot create run_dir '{}': {}", root.string(), ec.message()));
  const fs::path final_dir = root / "scenarios";
  const fs::path sets_path = final_dir / "sets.yaml";
  const std::string lock_path = (root / "scenarios.lock").string();
  const int fd = ::open(lock_path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (fd < 0) return Status::IoError(fmt::format("cannot open lock file '{}': {}", lock_path, std::strerror(errno)));
  struct Unlock {
    int fd;
    ~Unlock() { ::close(fd); }  // closing releases the flock
  } unlock{fd};
  if (::flock(fd, LOCK_EX) != 0) return Status::IoError(fmt::format("flock '{}': {}", lock_path, std::strerror(errno)));
  if (fs::exists(sets_path)) return sets_path.string();
  if (fs::exists(final_dir)) {
    // A folder without sets.yaml is not ours to guess about.
    return Status::InvalidArgument(fmt::format(
        "'{}' exists but has no sets.yaml: remove it or set sim_worker.scenarios", final_dir.string()));
  }
  const fs::path tmp = root / fmt::format("scenarios.tmp-{}", ::getpid());
  fs::remove_all(tmp, ec);
  log::Info("no sim_worker.scenarios given: generating the default set ({} train, {} eval towns) into {}",
            options.default_train_towns, options.default_eval_towns, final_dir.string());
  sim::ScenarioSets sets;
  const uint64_t base = options.default_master_seed << 20;
  for (int set = 0; set < 2; ++set) {
    const int n = set == 0 ? options.default_train_towns : options.default_eval_towns;
    for (int i = 0; i < n; ++i) {
      const uint64_t ts = base + (set == 0 ? 0 : (1u << 19)) + static_cast<uint64_t>(i);
      const std::string rel = fmt::format("{}/town_{:06d}", set == 0 ? "train" : "eval", ts & 0xfffff);
      auto info = sim::GenerateTown(options.town, ts, (tmp / rel).string());
      if (!info.ok()) {
        fs::remove_all(tmp, ec);
        return info.status().WithContext(fmt::format("generating default town {}", ts));
      }
      const std::string dir = (final_dir / rel).string();
      if (set == 0) sets.train.push_back(dir);
      else
        for (int k = 0; k < options.default_eval_seeds; ++k) sets.eval.emplace_back(dir, ts * 1000 + k);
    }
  }
  RDAR_RETURN_IF_ERROR(sim::WriteScenarioSets(sets, (tmp / "sets.yaml").string()));
  fs::rename(tmp, final_dir, ec);
  if (ec) return Status::IoError(fmt::format("rename '{}' → '{}': {}", tmp.string(), final_dir.string(), ec.message()));
  return sets_path.string();
}

}  // namespace rdar::sim_worker
