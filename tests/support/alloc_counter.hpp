#pragma once
/// @file alloc_counter.hpp
/// Counting heap allocations, for tests and benchmarks that prove a real-time path
/// allocates nothing. Link the `gap_alloc_counter` object library: it replaces the global
/// operator new/delete and interposes malloc/calloc/realloc/free (through glibc's
/// __libc_* entry points), so it must be linked into the executable, once; a replacement
/// operator new cannot live in a header.
///
/// Counting is per thread: only calls made by the thread that holds an AllocationCounter are
/// counted, so LCM's receive thread or a renderer thread do not disturb the measurement.
///
///     gap::testing::AllocationCounter count;
///     core.tick(state, &cmd);
///     CHECK(count.news() == 0);
///     CHECK(count.mallocs() == 0);

#include <cstdint>

namespace gap::testing {

/// Counts this thread's allocations from construction to destruction (not nestable).
class AllocationCounter {
 public:
  AllocationCounter() noexcept;
  ~AllocationCounter();
  AllocationCounter(const AllocationCounter&) = delete;
  AllocationCounter& operator=(const AllocationCounter&) = delete;

  /// operator new / new[] calls (they allocate through __libc_malloc, so they are not
  /// also counted as mallocs).
  uint64_t news() const noexcept;
  /// malloc, calloc and realloc calls (C code such as LCM's or MuJoCo's).
  uint64_t mallocs() const noexcept;
  /// news() + mallocs().
  uint64_t total() const noexcept { return news() + mallocs(); }
  /// Zero both counts (counting stays on).
  void reset() noexcept;
};

}  // namespace gap::testing
