// Little helpers for the project's binary file formats (weight snapshots, π^D model files):
// append fixed-size values and length-prefixed strings to a byte buffer, and read them back with
// bounds checks. Works on std::string and std::vector<uint8_t>. Plain values; no shared state.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>

namespace rdar::bytes {

// Put<uint64_t>(&buf, x) fixes the width; Put(&buf, x) uses x's own type.
template <typename T, typename Buf>
void Put(Buf* b, T v) {
  const auto* p = reinterpret_cast<const typename Buf::value_type*>(&v);
  b->insert(b->end(), p, p + sizeof(T));
}

// u32 length, then the bytes.
template <typename Buf>
void PutStr(Buf* b, const std::string& s) {
  Put<uint32_t>(b, static_cast<uint32_t>(s.size()));
  b->insert(b->end(), s.begin(), s.end());
}

// Reads what Put/PutStr wrote; every Get returns false (and reads nothing) past the end.
template <typename Buf>
struct Reader {
  const Buf& b;
  size_t pos = 0;
  bool Get(void* out, size_t n) {
    if (pos > b.size() || n > b.size() - pos) return false;  // no pos + n: a huge n would wrap around
    if (n == 0) return true;  // memcpy with a null destination (an empty vector's data()) is UB even for 0 bytes
    std::memcpy(out, b.data() + pos, n);
    pos += n;
    return true;
  }
  template <typename T>
  bool Get(T* v) { return Get(static_cast<void*>(v), sizeof(T)); }
  // Strings longer than 1 MiB are refused as corrupt.
  bool GetStr(std::string* s) {
    uint32_t n = 0;
    if (!Get(&n) || n > (1u << 20) || n > b.size() - pos) return false;
    s->assign(reinterpret_cast<const char*>(b.data() + pos), n);
    pos += n;
    return true;
  }
};

}  // namespace rdar::bytes
