// Shared pieces of the libFuzzer harnesses (tests/fuzz): the fixed context every harness decodes
// against (a small scene spec and tiny RDAR / π^D models, the same the seed generator uses), a
// per-process scratch file for the decoders that read paths, and checksum repair so that mutated
// inputs get past the trailing checksums and reach the parsers behind them.
// Thread-safety: none (libFuzzer runs one input at a time per process).
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "common/core/checksum.h"
#include "common/rl/model.h"
#include "common/rl/rl_options.h"
#include "common/scene/scene_spec.h"

namespace rdar::fuzz {

// The scene spec of every harness and seed: small, so that a whole Trajectory is a few KB.
inline scene::SceneSpec Spec() {
  scene::SceneSpec s;
  s.max_agents = 6;
  s.max_road = 3;
  s.road_points = 2;
  s.route_points = 3;
  return s;
}

inline rl::ModelOptions TinyRdarModel() {
  rl::ModelOptions m;
  m.arch = "agent_features";
  m.d_model = 8;
  m.heads = 2;
  m.mlp_hidden = 8;
  m.latent_tokens = 2;
  m.head_hidden = 8;
  return m;
}

constexpr int kUnrollLength = 4;
constexpr int kKMax = 3;

// A scratch folder of this process (removed at exit), for decoders that take a path.
inline const std::string& ScratchDir() {
  static const std::string dir = [] {
    // deploy/fuzz.sh points RDAR_FUZZ_SCRATCH at a tmpfs folder it removes (fsync is free there).
    const char* base = std::getenv("RDAR_FUZZ_SCRATCH");
    std::string tmpl = std::string(base && *base ? base : "/tmp") + "/rdar-fuzz-XXXXXX";
    std::filesystem::create_directories(std::filesystem::path(tmpl).parent_path());
    const char* d = mkdtemp(tmpl.data());
    if (!d) std::abort();
    std::string s = d;
    static std::string keep = s;
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(keep, ec);
    });
    return s;
  }();
  return dir;
}

inline std::string WriteScratch(const std::string& name, const uint8_t* data, size_t size) {
  const std::string path = ScratchDir() + "/" + name;
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return path;
}

// The first input byte chooses whether the trailing 8-byte checksum is recomputed (odd) or left
// as mutated (even); returns the remaining bytes.
template <typename Fix>
std::vector<uint8_t> MaybeRepair(const uint8_t* data, size_t size, Fix fix) {
  if (size == 0) return {};
  std::vector<uint8_t> b(data + 1, data + size);
  if ((data[0] & 1) && b.size() >= 8) {
    const uint64_t sum = fix(b.data(), b.size() - 8);
    std::memcpy(b.data() + b.size() - 8, &sum, 8);
  }
  return b;
}

inline uint64_t Checksum64Fix(const uint8_t* p, size_t n) { return Checksum64(p, n); }

}  // namespace rdar::fuzz
