// Fuzz target: the episodes file (results JSON lines) that rdar_eval and the evaluator read to
// resume (eval::ReadResults); what parses must write back and parse to the same record.
#include "common/eval/runner.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rdar;
  const std::string path = fuzz::WriteScratch("results.jsonl", data, size);
  int skipped = 0;
  auto r = eval::ReadResults(path, &skipped);
  if (!r.ok()) return 0;
  for (const auto& rec : *r) {
    auto back = eval::FromJsonLine(eval::ToJsonLine(rec));
    if (!back.ok() || back->Key() != rec.Key()) {
      std::fprintf(stderr, "record does not round-trip: %s\n", back.ok() ? back->Key().c_str() : back.status().ToString().c_str());
      std::abort();
    }
  }
  return 0;
}
