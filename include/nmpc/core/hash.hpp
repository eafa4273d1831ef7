// A 128-bit non-cryptographic hash of byte strings (two FNV-1a variants), written as 32 hex
// digits: names cache entries and fingerprints inputs. Inputs that can be crafted must be
// checked byte for byte where a collision would matter (model_jit.cpp does).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace nmpc {

class Hash128 {
 public:
  /// Adds `bytes` followed by a separator, so that ("ab", "c") and ("a", "bc") differ.
  void add(std::string_view bytes);
  std::string hex() const;

 private:
  std::uint64_t a_ = 14695981039346656037ull, b_ = 0x6c62272e07bb0142ull;
};

/// SplitMix64: a well-mixed 64-bit function of a 64-bit input (seeding per-case generators).
std::uint64_t splitmix64(std::uint64_t x);

}  // namespace nmpc
