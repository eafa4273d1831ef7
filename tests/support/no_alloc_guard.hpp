// A heap-allocation counter for tests that check "solve() allocates nothing after setup()".
//
// The counting replacements of malloc/calloc/realloc/aligned allocation and of the global
// operator new live in tests/unit/qp/alloc_counter.cpp, linked once into nmpc_unit_tests. Eigen
// allocates with std::malloc, the standard library with operator new: both are counted.
//
//     nmpc::test::NoAllocGuard guard;
//     solver.solve(qp, sol);
//     EXPECT_EQ(guard.allocations(), 0);
//
// Common mistakes: gtest's EXPECT_* macros may allocate when they fail or print, so read the
// count into a variable before asserting on it; the counter is process-wide (not thread-local),
// so keep other threads idle while a guard is alive.
#pragma once

#include <cstdint>

namespace nmpc::test {

/// Number of heap allocations (malloc, calloc, realloc, aligned variants, operator new) so far.
std::int64_t allocation_count();
/// Bytes requested by those allocations so far.
std::int64_t allocated_bytes();
/// True when malloc itself is counted (glibc without a sanitizer); otherwise only operator new.
bool counts_malloc();

/// Records the counters at construction; allocations() / bytes() are the increments since then.
class NoAllocGuard {
 public:
  NoAllocGuard() : count0_(allocation_count()), bytes0_(allocated_bytes()) {}
  std::int64_t allocations() const { return allocation_count() - count0_; }
  std::int64_t bytes() const { return allocated_bytes() - bytes0_; }

 private:
  std::int64_t count0_;
  std::int64_t bytes0_;
};

}  // namespace nmpc::test
