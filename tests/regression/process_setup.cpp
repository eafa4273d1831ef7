// The regression tests run IPOPT closed loops, as the nmpc program does: tune the heap the same way.
#include "nmpc/core/process_tuning.hpp"

namespace {
const bool kTuned = (nmpc::keep_heap_mapped(), true);
}  // namespace
