// Fuzz target: the frozen π^D model file (RDARPID1, LoadDrivingPolicy) the actor, evaluator and
// tools load, including its embedded options YAML. Byte 0: odd = repair the trailing checksum.
#include "common/driving/policy_file.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  const auto b = fuzz::MaybeRepair(data, size, fuzz::Checksum64Fix);
  const std::string path = fuzz::WriteScratch("pi_d.bin", b.data(), b.size());
  (void)driving::LoadDrivingPolicy(path, fuzz::Spec());
  return 0;
}
