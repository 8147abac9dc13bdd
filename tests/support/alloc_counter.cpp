// Replacement allocation functions that count per thread; see alloc_counter.hpp.
#include "alloc_counter.hpp"

#include <cstddef>
#include <new>

extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void __libc_free(void*);
}

namespace {
thread_local bool t_counting = false;
thread_local uint64_t t_news = 0;
thread_local uint64_t t_mallocs = 0;
}  // namespace

namespace gap::testing {

AllocationCounter::AllocationCounter() noexcept {
  t_news = 0;
  t_mallocs = 0;
  t_counting = true;
}
AllocationCounter::~AllocationCounter() { t_counting = false; }
uint64_t AllocationCounter::news() const noexcept { return t_news; }
uint64_t AllocationCounter::mallocs() const noexcept { return t_mallocs; }
void AllocationCounter::reset() noexcept {
  t_news = 0;
  t_mallocs = 0;
}

}  // namespace gap::testing

extern "C" {
void* malloc(size_t n) {
  if (t_counting) ++t_mallocs;
  return __libc_malloc(n);
}
void* calloc(size_t a, size_t b) {
  if (t_counting) ++t_mallocs;
  return __libc_calloc(a, b);
}
void* realloc(void* p, size_t n) {
  if (t_counting) ++t_mallocs;
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
}

void* operator new(size_t n) {
  if (t_counting) ++t_news;
  void* p = __libc_malloc(n == 0 ? 1 : n);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
void* operator new[](size_t n) { return operator new(n); }
void* operator new(size_t n, const std::nothrow_t&) noexcept {
  if (t_counting) ++t_news;
  return __libc_malloc(n == 0 ? 1 : n);
}
void* operator new[](size_t n, const std::nothrow_t& t) noexcept { return operator new(n, t); }
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, size_t) noexcept { __libc_free(p); }
