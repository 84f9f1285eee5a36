#include "common/sim/far_read_schedule.h"
#include <iterator>

namespace rdar::sim {

void FarReadSchedule::Clear() {
  until_.clear();
  moved_ = 0;
  ticks_ = 0;
}

void FarReadSchedule::Tick(double moved_m) {
  moved_ += moved_m > 0 ? moved_m : 0;
  // Entries of agents that left the simulation are never renewed: expired, they are dropped.
  if (++ticks_ % 64 == 0)
    for (auto it = until_.begin(); it != until_.end();) it = it->second <= moved_ ? until_.erase(it) : std::next(it);
}

void FarReadSchedule::Note(const std::string& id, double slack_m) {
  if (slack_m > 0)
    until_[id] = moved_ + slack_m;
  else
    until_.erase(id);
}

}  // namespace rdar::sim
