// Which far agents a simulator may leave unread for a step: an agent seen `slack` metres beyond
// the distance from which it matters cannot get within that distance before the ego and it
// together have moved that far, so it need not be read again until then. The simulator ticks the
// schedule once per read of the world with a bound of that joint movement (the ego's measured
// displacement plus the most any agent can move in the time: the fastest vehicle type's top
// speed); whatever may jump (a teleport, several simulation steps at once, a new episode) clears
// it. Pure bookkeeping, no simulator calls. Not thread-safe: one simulator thread uses it.
#pragma once

#include <cstddef>
#include <string>
#include <unordered_map>

namespace rdar::sim {

class FarReadSchedule {
 public:
  // Forgets every agent: each is read at its next lookup.
  void Clear();
  // A new read of the world: the ego and any agent may together have come `moved_m` closer
  // (m, ≥ 0) since the previous tick. Agents gone for good are dropped now and then.
  void Tick(double moved_m);
  // Whether agent `id` is still known to be beyond the distance it was noted against.
  bool Skip(const std::string& id) const {
    const auto it = until_.find(id);
    return it != until_.end() && moved_ < it->second;
  }
  // Agent `id` is `slack_m` beyond that distance now (slack ≤ 0: it is read at the next tick).
  void Note(const std::string& id, double slack_m);
  size_t size() const { return until_.size(); }

 private:
  double moved_ = 0;                                // the joint movement bound since Clear (m)
  std::unordered_map<std::string, double> until_;   // id → moved_ from which it must be read again
  size_t ticks_ = 0;
};

}  // namespace rdar::sim
