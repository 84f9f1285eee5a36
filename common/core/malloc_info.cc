#include "common/core/malloc_info.h"

#include <dlfcn.h>

#include <fmt/format.h>

namespace rdar {

MallocInfo CurrentMalloc() {
  MallocInfo info;
  // tcmalloc exports tc_malloc and tc_version; the process's malloc is the first definition in
  // the lookup order, so when tc_malloc resolves, so did malloc (tcmalloc defines both).
  void* tc_malloc = dlsym(RTLD_DEFAULT, "tc_malloc");
  void* malloc_sym = dlsym(RTLD_DEFAULT, "malloc");
  Dl_info tc_where{}, malloc_where{};
  if (tc_malloc && malloc_sym && dladdr(tc_malloc, &tc_where) && dladdr(malloc_sym, &malloc_where) &&
      tc_where.dli_fbase == malloc_where.dli_fbase) {
    info.tcmalloc = true;
    info.library = tc_where.dli_fname ? tc_where.dli_fname : "";
    using Version = const char* (*)(int*, int*, const char**);
    int major = 0, minor = 0;
    const char* patch = "";
    if (auto v = reinterpret_cast<Version>(dlsym(RTLD_DEFAULT, "tc_version"))) {
      v(&major, &minor, &patch);
      info.name = fmt::format("tcmalloc {}.{}{}", major, minor, patch ? patch : "");
    } else {
      info.name = "tcmalloc";
    }
    return info;
  }
  info.name = "glibc malloc";
  return info;
}

}  // namespace rdar
