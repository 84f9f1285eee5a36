#include "common/driving/tools/tool_util.h"

#include <cstdio>
#include <cstdlib>

namespace rdar::driving::tools {

void DieIf(const Status& s, const std::string& what) {
  if (s.ok()) return;
  std::fprintf(stderr, "error: %s: %s\n", what.c_str(), s.ToString().c_str());
  std::exit(1);
}

}  // namespace rdar::driving::tools
