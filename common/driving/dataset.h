// Behaviour-cloning data for π^D: recorded (scene, action label) samples and their on-disk
// format. A file is written by one DatasetWriter (to "<path>.tmp", renamed on Finish, so a crashed
// recorder never leaves a half file under the final name) and read whole by ReadDataset, which
// refuses bad, truncated or damaged files with a Corruption/Mismatch that names the file and the
// record. Plain values; a DatasetWriter is used by one thread.
//
// File layout (little-endian):
//   header : "RDARDRV1", u32 format = 1, u64 SceneSpec::Hash(), u32 max_agents, u32 max_road,
//            u32 road_points, u32 route_points, u32 ego_dim, u32 agent_dim, u32 road_dim
//   record*: u32 payload bytes, payload, u64 Checksum64(payload)
//     payload: u8 source, u32 episode, u32 step, f32 applied.accel, f32 applied.curvature,
//              f32 expert.accel, f32 expert.curvature, f32 × ego_dim,
//              u16 n_agents, n × (u16 slot, i32 id, f32 × agent_dim),
//              u16 n_road,   n × (u16 row, f32 × road_dim),
//              u8 × route_points (mask), f32 × 2·route_points
//   footer : "RDARDEND", u64 record count, u64 Checksum64 of the concatenated record checksums
// Only present agent slots and road rows are stored (empty ones are zero by the scene contract).
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/scene/scene_spec.h"
#include "common/sim/ego_model.h"

namespace rdar::driving {

// Where a sample's state came from.
enum class SampleSource : uint8_t {
  kLog = 0,        // SUMO drove the ego; label = applied (inverse-model) action
  kPerturbed = 1,  // the expert drove with injected noise; label = expert action
  kPolicy = 2,     // π^D drove (DAgger); label = expert action
};
const char* SampleSourceName(SampleSource s);

struct DrivingSample {
  SampleSource source = SampleSource::kLog;
  uint32_t episode = 0;  // index of the episode within its file (train/validation split unit)
  uint32_t step = 0;
  sim::Action applied;   // the action that produced the next state (log: SUMO's motion)
  sim::Action expert;    // the expert controller's action at this state
  scene::Scene scene;
  // The training label: applied for log samples, expert otherwise.
  const sim::Action& label() const { return source == SampleSource::kLog ? applied : expert; }
};

class DatasetWriter {
 public:
  // Creates "<path>.tmp"; IoError if it cannot.
  static Result<std::unique_ptr<DatasetWriter>> Create(const std::string& path, const scene::SceneSpec& spec);
  ~DatasetWriter();
  // InvalidArgument when the scene does not match the spec.
  Status Append(const DrivingSample& s);
  // Writes the footer, flushes and renames to the final path.
  Status Finish();
  uint64_t records() const { return records_; }

 private:
  DatasetWriter(std::string path, const scene::SceneSpec& spec, FILE* f) : path_(std::move(path)), spec_(spec), f_(f) {}
  std::string path_;
  scene::SceneSpec spec_;
  FILE* f_ = nullptr;
  uint64_t records_ = 0;
  std::vector<uint64_t> sums_;
  std::vector<uint8_t> buf_;
};

// Reads a whole file. NotFound, IoError, Corruption (bad magic, truncated, checksum, malformed
// record: the message names the file and record index) or Mismatch (spec differs).
Result<std::vector<DrivingSample>> ReadDataset(const std::string& path, const scene::SceneSpec& spec);

}  // namespace rdar::driving
