// Counting replacements of the C allocator and of the global operator new for the whole
// nmpc_unit_tests executable (declared in tests/support/no_alloc_guard.hpp). They forward to
// glibc's own allocator (__libc_malloc & co.), so behaviour is unchanged apart from the count.
// Under AddressSanitizer only operator new is replaced: ASan owns malloc.
#include "support/no_alloc_guard.hpp"

#include <atomic>
#include <cstdlib>
#include <new>

namespace {
std::atomic<std::int64_t> g_count{0};
std::atomic<std::int64_t> g_bytes{0};
inline void record(std::size_t n) {
  g_count.fetch_add(1, std::memory_order_relaxed);
  g_bytes.fetch_add(static_cast<std::int64_t>(n), std::memory_order_relaxed);
}
}  // namespace

#if defined(__SANITIZE_ADDRESS__)
#define NMPC_COUNT_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define NMPC_COUNT_MALLOC 0
#endif
#endif
#if !defined(NMPC_COUNT_MALLOC)
#if defined(__GLIBC__)
#define NMPC_COUNT_MALLOC 1
#else
#define NMPC_COUNT_MALLOC 0
#endif
#endif

namespace nmpc::test {
std::int64_t allocation_count() { return g_count.load(std::memory_order_relaxed); }
std::int64_t allocated_bytes() { return g_bytes.load(std::memory_order_relaxed); }
bool counts_malloc() { return NMPC_COUNT_MALLOC != 0; }
}  // namespace nmpc::test

#if NMPC_COUNT_MALLOC
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  record(n);
  return __libc_malloc(n);
}
void* calloc(std::size_t count, std::size_t n) {
  record(count * n);
  return __libc_calloc(count, n);
}
void* realloc(void* p, std::size_t n) {
  record(n);
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
void* aligned_alloc(std::size_t alignment, std::size_t n) {
  record(n);
  return __libc_memalign(alignment, n);
}
void* memalign(std::size_t alignment, std::size_t n) {
  record(n);
  return __libc_memalign(alignment, n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) {
  record(n);
  void* p = __libc_memalign(alignment, n);
  if (p == nullptr) return 12;  // ENOMEM
  *out = p;
  return 0;
}
}  // extern "C"

// operator new goes through the counted malloc above.
void* operator new(std::size_t n) {
  void* p = std::malloc(n == 0 ? 1 : n);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
#else
void* operator new(std::size_t n) {
  record(n);
  void* p = std::malloc(n == 0 ? 1 : n);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
#endif

void* operator new[](std::size_t n) { return ::operator new(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return ::operator new(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return ::operator new(n);
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
