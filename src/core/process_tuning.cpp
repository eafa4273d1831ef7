#include "nmpc/core/process_tuning.hpp"

#include <cstdlib>  // defines __GLIBC__ (through <features.h>) on glibc, for the test below

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace nmpc {

bool keep_heap_mapped() {
#if defined(__GLIBC__)
  // glibc caps the mmap threshold at 32 MiB on 64-bit (HEAP_MAX_SIZE / 2): a larger value is
  // refused. Blocks above it are mmapped and unmapped per solve; IPOPT's are far smaller.
  const bool trim = mallopt(M_TRIM_THRESHOLD, 256 << 20) == 1;
  const bool pad = mallopt(M_TOP_PAD, 16 << 20) == 1;
  const bool mmap = mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1;
  return trim && pad && mmap;
#else
  return false;
#endif
}

}  // namespace nmpc
