// Where SUMO warm-up states (saveState files) are kept between episodes and processes: a name →
// file path map with what the warm start needs from it — does a complete state exist, an
// exclusive claim that serialises the processes computing a missing one, and atomic publication
// (readers never see a partial file). DirectoryStateStore is the real one, a folder shared by
// processes (flock + rename); tests use fakes. Thread-safety: DirectoryStateStore keeps no
// mutable state (its claims are per-call file locks), so any thread may use it.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "common/core/status.h"

namespace rdar::sim {

class StateStore {
 public:
  // Held while it lives; destroying it (or the process dying) releases the claim.
  class Claim {
   public:
    virtual ~Claim() = default;
  };
  virtual ~StateStore() = default;
  // The file state `name` is (or would be) published as; libsumo's loadState reads it there.
  virtual std::string PathOf(const std::string& name) const = 0;
  // Whether state `name` has been published (published files are always complete).
  virtual bool Exists(const std::string& name) const = 0;
  // Waits for, then takes, the exclusive claim `name` among every user of the store (other
  // processes included). IoError when the claim cannot be made.
  virtual Result<std::unique_ptr<Claim>> Acquire(const std::string& name) = 0;
  // Publishes state `name`: `write` writes the whole state to the temporary path it is given,
  // which then replaces PathOf(name) at once. An exception from `write` propagates and leaves no
  // file behind; IoError when the publication fails.
  virtual Status Publish(const std::string& name, const std::function<void(const std::string& tmp_path)>& write) = 0;
  // Drops state `name` (e.g. one this SUMO cannot load).
  virtual void Remove(const std::string& name) = 0;
};

// States as files <dir>/<name>; the claim on `name` is an flock on <dir>/<name>.lock (created on
// first use, kept), publication writes <dir>/<name>.tmp-<pid> and renames it.
class DirectoryStateStore final : public StateStore {
 public:
  explicit DirectoryStateStore(std::string dir) : dir_(std::move(dir)) {}
  const std::string& dir() const { return dir_; }

  std::string PathOf(const std::string& name) const override;
  bool Exists(const std::string& name) const override;
  Result<std::unique_ptr<Claim>> Acquire(const std::string& name) override;
  Status Publish(const std::string& name, const std::function<void(const std::string& tmp_path)>& write) override;
  void Remove(const std::string& name) override;

 private:
  std::string dir_;
};

}  // namespace rdar::sim
