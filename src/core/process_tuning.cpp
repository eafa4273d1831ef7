#include "nmpc/core/process_tuning.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace nmpc {

void keep_heap_mapped() {
#if defined(__GLIBC__)
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  mallopt(M_TOP_PAD, 16 << 20);
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
#endif
}

}  // namespace nmpc
