// FNV-1a 64: a small hash that is the same in every process, build and run (std::hash is not
// guaranteed to be), for cache file names and layout fingerprints (architecture and scene-spec
// hashes). Not for integrity (that is checksum.h) nor security. Pure functions; thread-safe.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace rdar {

// The offset basis every hash of this project has used: the standard's 14695981039346656037 with
// its last digit missing. Kept (a different basis would rename every state-cache file and change
// every architecture and scene-spec hash, which model files record); the algorithm is FNV-1a.
inline constexpr uint64_t kFnv1aOffset = 1469598103934665603ull;
inline constexpr uint64_t kFnv1aStandardOffset = 14695981039346656037ull;
inline constexpr uint64_t kFnv1aPrime = 1099511628211ull;

// Continues hash `h` over `n` bytes. (Not an overload of Fnv1a: a string literal would pick it.)
inline uint64_t Fnv1aBytes(const void* data, std::size_t n, uint64_t h = kFnv1aOffset) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * kFnv1aPrime;
  return h;
}
inline uint64_t Fnv1a(std::string_view s, uint64_t h = kFnv1aOffset) { return Fnv1aBytes(s.data(), s.size(), h); }

// Continues `h` over the 8 bytes of `v`, least significant first (the same on every platform).
inline uint64_t Fnv1aInt64(int64_t v, uint64_t h = kFnv1aOffset) {
  for (int i = 0; i < 8; ++i) h = (h ^ ((static_cast<uint64_t>(v) >> (8 * i)) & 0xff)) * kFnv1aPrime;
  return h;
}
// Continues `h` over the length of `s` (as Fnv1aInt64) and then its bytes: field boundaries count.
inline uint64_t Fnv1aField(std::string_view s, uint64_t h = kFnv1aOffset) {
  return Fnv1a(s, Fnv1aInt64(static_cast<int64_t>(s.size()), h));
}

}  // namespace rdar
