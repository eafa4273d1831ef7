#include "nmpc/core/cpu_features.hpp"

#include <cstdlib>

namespace nmpc {

namespace {

bool detect_avx2_fma() {
  const char* off = std::getenv("NMPC_DISABLE_AVX2");
  if (off != nullptr && off[0] != '\0' && !(off[0] == '0' && off[1] == '\0')) return false;
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
  __builtin_cpu_init();  // the first call may come during static initialization
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return false;
#endif
}

}  // namespace

bool cpu_has_avx2_fma() {
  static const bool has = detect_avx2_fma();
  return has;
}

}  // namespace nmpc
