#include "nmpc/core/hash.hpp"

#include <cstdio>

namespace nmpc {

void Hash128::add(std::string_view bytes) {
  for (unsigned char c : bytes) {
    a_ = (a_ ^ c) * 1099511628211ull;
    b_ = (b_ ^ c) * 0x100000001b3ull;
    b_ ^= b_ >> 29;
  }
  a_ = (a_ ^ 0xff) * 1099511628211ull;
  b_ = (b_ ^ 0xfe) * 0x100000001b3ull;
}

std::string Hash128::hex() const {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%016llx%016llx", static_cast<unsigned long long>(a_),
                static_cast<unsigned long long>(b_));
  return buf;
}

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

}  // namespace nmpc
