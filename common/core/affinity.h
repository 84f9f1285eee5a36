// CPU affinity for processes that pin their work to one core (sim_worker --cpu, the benchmarks'
// placements): which CPU "the n-th CPU this process may use" is, and pinning one thread or every
// thread of the process to it. Linux only. The functions are thread-safe (they keep no state), but
// pinning every thread races with threads being created meanwhile: call it where the process's
// threads exist (threads created later inherit the affinity of the thread that creates them).
#pragma once

#include <vector>

#include "common/core/status.h"

namespace rdar {

// The CPUs this process may run on now (sched_getaffinity), ascending.
Result<std::vector<int>> AllowedCpus();

// The n-th of AllowedCpus(), counted modulo their number (n ≥ 0).
Result<int> NthAllowedCpu(int n);

// Pins the calling thread to `cpu` (an id from AllowedCpus()).
Status PinThisThreadTo(int cpu);

// Pins every thread of this process (those listed in /proc/self/task now) to `cpu`, the calling
// one included. Returns how many threads were pinned.
Result<int> PinAllThreadsTo(int cpu);

// Lets the calling thread run on every CPU in `cpus` again (undoes PinThisThreadTo).
Status UnpinThisThread(const std::vector<int>& cpus);

}  // namespace rdar
