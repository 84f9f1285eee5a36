// Which malloc this process runs on: glibc's, or tcmalloc (linked into the SUMO-stepping binaries
// through rdar_sumo_malloc, or preloaded). Benchmarks print it beside their figures, and the
// sim_worker logs it at start, so that a speed is never compared across allocators unknowingly.
// Thread-safe (reads the dynamic linker's tables only).
#pragma once

#include <string>

namespace rdar {

struct MallocInfo {
  std::string name;     // "tcmalloc 2.10" or "glibc malloc"
  std::string library;  // the shared object that provides it ("" for glibc's own)
  bool tcmalloc = false;
};

MallocInfo CurrentMalloc();

}  // namespace rdar
