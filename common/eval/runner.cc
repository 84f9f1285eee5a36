#include "common/eval/runner.h"

#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <unordered_map>

#include <fmt/format.h>

namespace rdar::eval {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void FillFromSummary(const sim::EpisodeSummary& s, EpisodeRecord* r) {
  r->steps = s.steps;
  r->collision = s.collision;
  r->off_road = s.off_road;
  r->red_light = s.red_light;
  r->stop_line = s.stop_line;
  r->comfort_mean = s.comfort_mean;
  r->progress_m = s.progress_m;
  r->limit_progress = s.limit_progress;
  r->total_reward = s.total_reward;
}

}  // namespace

std::string EpisodeKey(const std::string& method, int k, const std::string& scenario, uint64_t seed) {
  return fmt::format("{}|{}|{}|{}", method, k, scenario, seed);
}
std::string EpisodeRecord::Key() const { return EpisodeKey(method, k, scenario, seed); }

Result<EpisodeRecord> RunEpisode(sim::Simulator* sim, const driving::DrivingPolicy& policy, RelevanceScorer* scorer,
                                 const sim::EpisodeRequest& request, const RunnerOptions& options,
                                 const StepObserver& observer) {
  if (!sim || !scorer) return Status::InvalidArgument("RunEpisode: simulator and scorer are required");
  if (request.mode != sim::EgoMode::kPolicy) return Status::InvalidArgument("RunEpisode: request.mode must be kPolicy (use RunLogEpisode)");
  const auto t0 = Clock::now();
  EpisodeRecord rec;
  rec.method = scorer->name();
  rec.k = scorer->shows_all() ? kAllAgents : options.k;
  rec.scenario = request.scenario;
  rec.seed = request.seed;
  scorer->BeginEpisode(request.seed);
  std::mt19937_64 rng(options.action_seed ^ (request.seed * 0x9E3779B97F4A7C15ull));
  RDAR_ASSIGN_OR_RETURN(sim::StepResult cur, sim->Reset(request));
  std::vector<SlotScores> scores;
  std::vector<driving::ActionProbs> dist;
  double score_s = 0, present_sum = 0, visible_sum = 0;
  int decisions = 0;
  std::string done_reason = cur.done ? cur.done_reason : "";
  while (!cur.done && decisions < options.max_steps) {
    const auto ts = Clock::now();
    RDAR_RETURN_IF_ERROR(scorer->Score({&cur.scene}, &scores));
    const std::vector<int> visible = SelectVisible(*scorer, scores[0], cur.scene, options.k);
    score_s += Since(ts);
    const scene::Scene filtered = driving::ApplyVisibility(cur.scene, visible);
    RDAR_RETURN_IF_ERROR(policy.Distribution({&filtered}, &dist));
    const sim::Action action = driving::DriveAction(policy, filtered, dist[0], options.choice, &rng);
    present_sum += cur.scene.num_agents();
    visible_sum += static_cast<double>(visible.size());
    ++decisions;
    if (observer) {
      StepRecord sr;
      sr.step = cur.step;
      sr.scene = &cur.scene;
      sr.scores = &scores[0];
      sr.visible = &visible;
      sr.action = action;
      sr.before = &cur;
      observer(sr);
    }
    auto next = sim->Step(action);
    if (!next.ok()) return next.status().WithContext(fmt::format("{} seed {} step {}", request.scenario, request.seed, cur.step));
    cur = std::move(next).value();
    done_reason = cur.done ? cur.done_reason : "max_steps";
  }
  FillFromSummary(sim->Summary(), &rec);
  rec.done_reason = done_reason;
  rec.mean_present = decisions ? present_sum / decisions : 0;
  rec.mean_visible = decisions ? visible_sum / decisions : 0;
  rec.score_s_per_step = decisions ? score_s / decisions : 0;
  rec.wall_s = Since(t0);
  return rec;
}

Result<EpisodeRecord> RunLogEpisode(sim::Simulator* sim, sim::EpisodeRequest request, const StepObserver& observer) {
  if (!sim) return Status::InvalidArgument("RunLogEpisode: no simulator");
  const auto t0 = Clock::now();
  request.mode = sim::EgoMode::kLog;
  EpisodeRecord rec;
  rec.method = kLogMethod;
  rec.k = kAllAgents;
  rec.scenario = request.scenario;
  rec.seed = request.seed;
  RDAR_ASSIGN_OR_RETURN(sim::StepResult cur, sim->Reset(request));
  double present_sum = 0;
  int n = 0;
  while (!cur.done && n < 100000) {
    present_sum += cur.scene.num_agents();
    if (observer) {
      StepRecord sr;
      sr.step = cur.step;
      sr.scene = &cur.scene;
      sr.before = &cur;
      observer(sr);
    }
    auto next = sim->Step(sim::Action{});
    if (!next.ok()) return next.status().WithContext(fmt::format("log {} seed {} step {}", request.scenario, request.seed, cur.step));
    cur = std::move(next).value();
    ++n;
  }
  FillFromSummary(sim->Summary(), &rec);
  rec.done_reason = cur.done ? cur.done_reason : "max_steps";
  rec.mean_present = n ? present_sum / n : 0;
  rec.mean_visible = rec.mean_present;
  rec.wall_s = Since(t0);
  return rec;
}

void LogProgressCache::Put(const std::string& scenario, uint64_t seed, double progress_m) {
  std::lock_guard<std::mutex> l(mu_);
  progress_[{scenario, seed}] = progress_m;
}
bool LogProgressCache::Get(const std::string& scenario, uint64_t seed, double* progress_m) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = progress_.find({scenario, seed});
  if (it == progress_.end()) return false;
  *progress_m = it->second;
  return true;
}
Result<double> LogProgressCache::GetOrRun(sim::Simulator* sim, const sim::EpisodeRequest& request) {
  double p = 0;
  if (Get(request.scenario, request.seed, &p)) return p;
  RDAR_ASSIGN_OR_RETURN(EpisodeRecord r, RunLogEpisode(sim, request));
  if (r.failed()) return Status::Unavailable(fmt::format("log run of {} seed {}: {}", request.scenario, request.seed, r.done_reason));
  Put(request.scenario, request.seed, r.progress_m);
  return r.progress_m;
}
size_t LogProgressCache::size() const {
  std::lock_guard<std::mutex> l(mu_);
  return progress_.size();
}

Json ToJson(const EpisodeRecord& r) {
  // Flags as 0/1 and this key order: the format of every results file written so far.
  Json j;
  j["method"] = r.method;
  j["k"] = r.k;
  j["scenario"] = r.scenario;
  j["seed"] = r.seed;
  j["steps"] = r.steps;
  j["collision"] = r.collision ? 1 : 0;
  j["off_road"] = r.off_road ? 1 : 0;
  j["red_light"] = r.red_light ? 1 : 0;
  j["stop_line"] = r.stop_line ? 1 : 0;
  j["comfort_mean"] = r.comfort_mean;
  j["progress_m"] = r.progress_m;
  j["limit_progress"] = r.limit_progress;
  j["total_reward"] = r.total_reward;
  j["done_reason"] = r.done_reason;
  j["mean_present"] = r.mean_present;
  j["mean_visible"] = r.mean_visible;
  j["score_s_per_step"] = r.score_s_per_step;
  j["wall_s"] = r.wall_s;
  return j;
}

std::string ToJsonLine(const EpisodeRecord& r) { return JsonLine(ToJson(r)); }

Result<EpisodeRecord> FromJson(const Json& j) {
  if (!j.is_object()) return Status::Corruption("not a JSON object");
  EpisodeRecord r;
  std::string field;
  try {
    auto get = [&](const char* f) -> const Json& {
      field = f;
      auto it = j.find(f);
      if (it == j.end()) throw std::runtime_error("missing");
      return *it;
    };
    // A number; null is NaN (what the writer makes of a NaN).
    auto number = [&](const char* f) {
      const auto& v = get(f);
      return v.is_null() ? std::nan("") : v.get<double>();
    };
    r.method = get("method").get<std::string>();
    r.k = JsonInteger<int>(get("k"));
    r.scenario = get("scenario").get<std::string>();
    r.seed = JsonInteger<uint64_t>(get("seed"));
    r.steps = JsonInteger<int>(get("steps"));
    r.collision = JsonInteger<int>(get("collision")) != 0;
    r.off_road = JsonInteger<int>(get("off_road")) != 0;
    r.red_light = JsonInteger<int>(get("red_light")) != 0;
    r.stop_line = JsonInteger<int>(get("stop_line")) != 0;
    r.comfort_mean = number("comfort_mean");
    r.progress_m = number("progress_m");
    // Optional (files written before it existed): -1.
    r.limit_progress = j.contains("limit_progress") ? number("limit_progress") : -1.0;
    r.total_reward = number("total_reward");
    r.done_reason = get("done_reason").get<std::string>();
    r.mean_present = number("mean_present");
    r.mean_visible = number("mean_visible");
    r.score_s_per_step = number("score_s_per_step");
    r.wall_s = number("wall_s");
  } catch (const std::exception& e) {
    return Status::Corruption(fmt::format("field '{}': {}", field, e.what()));
  }
  return r;
}

Result<EpisodeRecord> FromJsonLine(const std::string& line) {
  const Json j = ParseJson(line);
  if (j.is_discarded()) return Status::Corruption("not JSON");
  return FromJson(j);
}

Result<std::vector<EpisodeRecord>> ReadResults(const std::string& path, int* skipped) {
  if (skipped) *skipped = 0;
  std::vector<EpisodeRecord> out;
  std::ifstream f(path);
  if (!f) return out;
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(f, line)) lines.push_back(line);
  std::unordered_map<std::string, size_t> index;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].find_first_not_of(" \t\r") == std::string::npos) continue;
    auto r = FromJsonLine(lines[i]);
    if (!r.ok()) {
      if (i + 1 == lines.size()) {  // torn tail of a killed writer
        if (skipped) ++*skipped;
        continue;
      }
      return r.status().WithContext(fmt::format("{}:{}", path, i + 1));
    }
    auto it = index.find(r->Key());
    if (it != index.end()) out[it->second] = std::move(r).value();
    else {
      index.emplace(r->Key(), out.size());
      out.push_back(std::move(r).value());
    }
  }
  return out;
}

}  // namespace rdar::eval
