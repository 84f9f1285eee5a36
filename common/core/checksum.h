// 64-bit content checksums (XXH3-64 from libxxhash) for weight snapshots and checkpoint files.
// Pure functions; safe from any thread.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace rdar {

uint64_t Checksum64(const void* data, std::size_t bytes);
template <typename Alloc>
inline uint64_t ChecksumFloats(const std::vector<float, Alloc>& v) { return Checksum64(v.data(), v.size() * sizeof(float)); }

}  // namespace rdar
