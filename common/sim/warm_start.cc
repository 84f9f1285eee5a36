#include "common/sim/warm_start.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>

#include <fmt/format.h>

#include "common/core/hash.h"
#include "common/core/log.h"
#include "common/sim/scenario_files.h"

namespace rdar::sim {
namespace fs = std::filesystem;

std::string StateName(const std::string& scenario, const char* tag, uint64_t seed, int warm_steps, const SimOptions& opt,
                      const SumoOptions& sumo) {
  return StateName(scenario, ScenarioContentHash(scenario), tag, seed, warm_steps, opt, sumo);
}

std::string StateName(const std::string& scenario, uint64_t content_hash, const char* tag, uint64_t seed, int warm_steps,
                      const SimOptions& opt, const SumoOptions& sumo) {
  std::error_code ec;
  const fs::path sc = fs::absolute(scenario, ec);
  // The scenario by content, not by path or mtime (ScenarioContentHash): a copied, checked-out or
  // moved scenario keeps its states, an edited file (a route file a .sumocfg names included) gets
  // new ones. "v4": warm-ups from a fresh load run in a fresh process (WarmupEngine::FreshState);
  // "v3" states were content-keyed but computed in-process, "v2" keyed by path and mtime.
  std::string key = fmt::format("v4|{:016x}|{}|{}|{}|{}|{}", content_hash, seed, opt.step_s, warm_steps,
                                sumo.time_to_teleport_s, sumo.quiet);
  // Episode states from checkpoint chains are other states than full warm-ups of the same seed.
  if (sumo.warmup_checkpoint_s > 0)
    key += fmt::format("|ck{}|{}|{}", std::lround(sumo.warmup_checkpoint_s / opt.step_s), sumo.warmup_chains,
                       static_cast<int>(opt.warmup_s / opt.step_s));
  // States continued from a start from another state: "ls" since those starts load it with
  // --load-state (WarmupEngine::Start); before, load + loadState carried the route files' early
  // vehicles into every checkpoint as extra traffic. (A per-seed warm-up runs in a fresh process
  // from the scenario's begin, unchanged.)
  if (sumo.warmup_checkpoint_s > 0) key += "|ls";
  for (const auto& a : sumo.extra_args) key += "|" + a;
  // Extra demand: every kind's period and density, sidewalks, duration; with checkpoints the
  // demand is the chain's, not the episode seed's ("dchain").
  if (sumo.HasExtraUsers() || sumo.add_sidewalks) {
    key += "|x";
    for (const ExtraUserKind& k : kExtraUserKinds) key += fmt::format("{}:{}:{},", k.name, sumo.*k.period_s, sumo.*k.per_km_h);
    key += fmt::format("sw{}|{}", sumo.add_sidewalks, sumo.extra_demand_duration_s);
    if (sumo.warmup_checkpoint_s > 0) key += "|dchain";
  }
  const uint64_t h = Fnv1a(key);  // stable across processes and builds
  return fmt::format("{}_{}{}_{:016x}.xml", sc.filename().string(), tag, seed, h);
}

Result<std::string> StateFileTime(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return Status::NotFound(fmt::format("SUMO state file '{}' cannot be opened", file));
  // The <snapshot> element follows the XML header and the options comment (a few KB).
  std::string head(1 << 16, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  const size_t snap = head.find("<snapshot");
  const size_t close = snap == std::string::npos ? snap : head.find('>', snap);
  if (close == std::string::npos)
    return Status::Corruption(fmt::format("'{}' is not a SUMO state file: no <snapshot> element in its first {} bytes", file, head.size()));
  const std::string tag = head.substr(snap, close - snap);
  const size_t at = tag.find(" time=\"");
  const size_t end = at == std::string::npos ? at : tag.find('"', at + 7);
  if (end == std::string::npos) return Status::Corruption(fmt::format("SUMO state file '{}': its <snapshot> has no time attribute", file));
  std::string t = tag.substr(at + 7, end - at - 7);
  char* stop = nullptr;
  (void)std::strtod(t.c_str(), &stop);
  if (t.empty() || *stop != '\0')
    return Status::Corruption(fmt::format("SUMO state file '{}': snapshot time '{}' is not a number", file, t));
  return t;
}

int WarmStart::CheckpointEvery() const { return std::max(1, static_cast<int>(std::lround(sumo_.warmup_checkpoint_s / opt_.step_s))); }

Status WarmStart::Save(const std::string& name) {
  return store_->Publish(name, [this](const std::string& tmp) { engine_->SaveState(tmp); });
}

Status WarmStart::SaveFresh(const std::string& name, uint64_t seed, int n) {
  Status fresh;
  try {
    return store_->Publish(name, [&](const std::string& tmp) {
      fresh = engine_->FreshState(seed, n, tmp);
      if (!fresh.ok()) throw std::runtime_error(fresh.ToString());  // so that Publish leaves no file
    });
  } catch (const std::exception&) {
    if (!fresh.ok()) return fresh;  // the program's error, as it said it
    throw;
  }
}

Result<WarmStartResult> WarmStart::Run(const std::string& scenario, uint64_t seed, int warm) {
  result_ = {};
  content_ = ScenarioContentHash(scenario);
  if (sumo_.start_on_checkpoints && sumo_.warmup_checkpoint_s > 0 && store_) {
    // The episode starts on its chain's newest checkpoint at or before its warm-up time:
    // started from that file with the episode's seed, no per-seed steps or state file.
    bool computed = false;
    RDAR_ASSIGN_OR_RETURN(const std::string ck, EnsureCheckpoint(scenario, seed, warm, &computed));
    RDAR_RETURN_IF_ERROR(engine_->Start(seed, ck));
    result_.from_cache = !computed;
  } else {
    RDAR_RETURN_IF_ERROR(StartFromSeedState(scenario, seed, warm));
  }
  return result_;
}

// The per-seed start: the state after this seed's own warm-up (cached per seed), started from with
// the episode's seed.
Status WarmStart::StartFromSeedState(const std::string& scenario, uint64_t seed, int warm) {
  const std::string state = store_ ? Name(scenario, "s", seed, warm) : "";
  // A missing state is computed by one process at a time (the others wait, then load it): every
  // episode of this seed, in any process, starts from the same file. (SUMO's warm-up from a fresh
  // load is not reproducible across a process's history; continuing from a state file is.)
  std::unique_ptr<StateStore::Claim> claim;
  if (store_ && !store_->Exists(state)) {
    RDAR_ASSIGN_OR_RETURN(claim, store_->Acquire(state));
  }
  bool cached = store_ && store_->Exists(state);
  if (cached) {
    const Status started = engine_->Start(seed, store_->PathOf(state));
    if (started.ok()) {
      result_.from_cache = true;
    } else {
      // Not written by a crashed run (files appear only by rename), but e.g. by another SUMO
      // version: replace it with a fresh warm-up (a scenario that does not load fails there).
      log::Warn("sim: cached state '{}' could not be loaded ({}): warming up again", store_->PathOf(state), started.ToString());
      store_->Remove(state);
      cached = false;
    }
  }
  if (!cached) {
    if (store_ && sumo_.warmup_checkpoint_s > 0) {
      RDAR_RETURN_IF_ERROR(WarmFromCheckpoints(scenario, seed, warm));
      RDAR_RETURN_IF_ERROR(Save(state));
    } else if (store_) {
      // The whole warm-up from a fresh load: in a fresh process (FreshState).
      RDAR_RETURN_IF_ERROR(SaveFresh(state, seed, warm));
      result_.warmup_steps += warm;
    } else {
      // No cache: in this process (reproducible only in a fresh one).
      RDAR_RETURN_IF_ERROR(engine_->Start(seed, ""));
      engine_->Steps(warm);
      result_.warmup_steps += warm;
    }
    if (store_) {
      // Start from the file like every later episode will (a continuation after saveState is
      // not bit-identical to a start from it).
      RDAR_RETURN_IF_ERROR(engine_->Start(seed, store_->PathOf(state)));
    }
  }
  return Status::Ok();
}

Result<std::string> WarmStart::EnsureCheckpoint(const std::string& scenario, uint64_t seed, int warm, bool* computed) {
  const int base_steps = BaseSteps();
  const int every = CheckpointEvery();
  const uint64_t chain = WarmupChainOf(seed, sumo_);
  const int target = std::max(0, warm - base_steps) / every;  // newest checkpoint at or before `warm`
  auto name = [&](int c) { return Name(scenario, "c", chain, base_steps + c * every); };
  *computed = false;
  if (store_->Exists(name(target))) return store_->PathOf(name(target));
  // The chain's SUMO --seed is the chain number (RNG states come with every loadState). One
  // process extends a chain at a time; the others wait and then find the files.
  RDAR_ASSIGN_OR_RETURN(auto claim, store_->Acquire(Name(scenario, "lock", chain, base_steps)));
  int have = target;
  while (have >= 0 && !store_->Exists(name(have))) --have;
  if (have == target) return store_->PathOf(name(target));  // another process computed it while we waited
  *computed = true;
  if (have < 0) {
    // From a fresh load: in a fresh process, so the chain does not depend on what this one ran.
    log::Debug("sim: warm-up chain {} of '{}': first checkpoint ({} steps)", chain, scenario, base_steps);
    RDAR_RETURN_IF_ERROR(SaveFresh(name(0), chain, base_steps));
    result_.warmup_steps += base_steps;
    have = 0;
  }
  for (int c = have + 1; c <= target; ++c) {
    // Started from the previous file, like every later user of that file.
    RDAR_RETURN_IF_ERROR(engine_->Start(chain, store_->PathOf(name(c - 1))));
    engine_->Steps(every);
    result_.warmup_steps += every;
    RDAR_RETURN_IF_ERROR(Save(name(c)));
  }
  return store_->PathOf(name(target));
}

Status WarmStart::WarmFromCheckpoints(const std::string& scenario, uint64_t seed, int warm) {
  const int base_steps = BaseSteps();
  const int every = CheckpointEvery();
  const int target = std::max(0, warm - base_steps) / every;
  bool computed = false;
  RDAR_ASSIGN_OR_RETURN(const std::string ck, EnsureCheckpoint(scenario, seed, warm, &computed));
  RDAR_RETURN_IF_ERROR(engine_->Start(WarmupChainOf(seed, sumo_), ck));
  const int rest = std::max(0, warm - base_steps - target * every);
  engine_->Steps(rest);
  result_.warmup_steps += rest;
  return Status::Ok();
}

}  // namespace rdar::sim
