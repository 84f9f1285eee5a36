// Fuzz target: the driving data file (RDARDRV, driving::ReadDataset) that π^D's trainer reads.
#include "common/driving/dataset.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  const std::string path = fuzz::WriteScratch("data.rdrv", data, size);
  (void)driving::ReadDataset(path, fuzz::Spec());
  return 0;
}
