// keep_heap_mapped() must reach glibc: it once compiled to nothing (its glibc test ran before any
// libc header had defined __GLIBC__), and IPOPT's steps paid for it silently.
#include "nmpc/core/process_tuning.hpp"
#include "support/no_alloc_guard.hpp"

#include <gtest/gtest.h>

#include <cstdlib>

namespace nmpc {
namespace {

TEST(ProcessTuning, KeepHeapMappedIsTakenByGlibc) {
#if defined(__GLIBC__)
  if (!test::counts_malloc())
    GTEST_SKIP() << "a sanitizer owns malloc in this build; mallopt does not reach glibc";
  EXPECT_TRUE(keep_heap_mapped());
#else
  EXPECT_FALSE(keep_heap_mapped());
#endif
}

}  // namespace
}  // namespace nmpc
