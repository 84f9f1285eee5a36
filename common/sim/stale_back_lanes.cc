#include "common/sim/stale_back_lanes.h"

#include <cstddef>

namespace rdar::sim {

int BackLaneStartsPassed(const std::vector<double>& behind_m, double back_then_m, double back_now_m) {
  int passed = 0;
  double start = 0;  // distance of a lane start behind the front lane's start
  for (std::size_t i = 0; start < back_then_m; ++i) {
    if (start >= back_now_m) ++passed;
    if (i >= behind_m.size()) break;
    start += behind_m[i];
  }
  return passed;
}

}  // namespace rdar::sim
