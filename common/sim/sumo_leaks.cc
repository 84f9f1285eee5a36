#include "common/sim/sumo_leaks.h"

#include <dlfcn.h>

#include <string>

// SUMO's own classes, declared with only the members replaced here: same names, same mangled
// symbols as in libsumocpp.so (checked by SumoLeakFixesActive and sumo_simulator_test).
class StringUtils {
 public:
  static std::string transcodeToLocal(const std::string& utf8String);
  static std::string transcodeFromLocal(const std::string& localString);
};
class OptionsCont {
 public:
  void addCallExample(const std::string& example, const std::string& desc);
};

std::string StringUtils::transcodeToLocal(const std::string& utf8String) { return utf8String; }
std::string StringUtils::transcodeFromLocal(const std::string& localString) { return localString; }
void OptionsCont::addCallExample(const std::string&, const std::string&) {}

namespace rdar::sim {

bool SumoLeakFixesActive() {
  // What libsumocpp.so's references resolve to (the first definition in the global scope) must
  // lie in the object that holds this function: the executable, not the library.
  Dl_info self{};
  if (::dladdr(reinterpret_cast<void*>(&SumoLeakFixesActive), &self) == 0) return false;
  for (const char* symbol : {"_ZN11StringUtils16transcodeToLocalERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEE",
                             "_ZN11StringUtils18transcodeFromLocalERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEE",
                             "_ZN11OptionsCont14addCallExampleERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEES7_"}) {
    void* found = ::dlsym(RTLD_DEFAULT, symbol);
    Dl_info where{};
    if (!found || ::dladdr(found, &where) == 0 || where.dli_fbase != self.dli_fbase) return false;
  }
  return true;
}

}  // namespace rdar::sim
