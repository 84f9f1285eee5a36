#include "common/core/checksum.h"

#include <xxhash.h>

namespace rdar {

uint64_t Checksum64(const void* data, std::size_t bytes) { return XXH3_64bits(data, bytes); }

}  // namespace rdar
