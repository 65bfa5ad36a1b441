// Counts heap allocations in a benchmark program, so a benchmark can report allocations per iteration (the control
// loop must not allocate). Include it in exactly one .cpp of the program: it interposes glibc's malloc family.
#pragma once

#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <cstddef>

inline std::atomic<long> g_allocations{0};

// The timed loop, running `body` once per iteration, with the allocations it made per iteration as the counter
// `allocations_per_iteration` (set-up before the loop is not counted).
template <class Body>
void timed(benchmark::State& state, Body&& body) {
  const long before = g_allocations.load();
  for (auto _ : state) body();
  state.counters["allocations_per_iteration"] =
      static_cast<double>(g_allocations.load() - before) / static_cast<double>(std::max<benchmark::IterationCount>(1, state.iterations()));
}

// glibc's own entry points, to which the counting versions forward.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t size) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}
void* memalign(std::size_t alignment, std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, n);
}
void* aligned_alloc(std::size_t alignment, std::size_t n) { return memalign(alignment, n); }
int posix_memalign(void** out, std::size_t alignment, std::size_t n) {
  *out = memalign(alignment, n);
  return *out ? 0 : 12;   // ENOMEM
}
void free(void* p) { __libc_free(p); }
}
