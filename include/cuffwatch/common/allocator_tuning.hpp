// Process-wide heap settings for cuffwatch's programs (the server, the CLIs, the benchmarks that time what they
// do). glibc serves allocations above 128 KiB by mmap and gives freed heap back to the kernel early; the Gaussian
// fit allocates and frees several such blocks per solve (Ceres' dense Jacobian of 1,620 × 16 doubles and its
// products), thousands of solves per map, so a quarter of a solve went to page faults. Keeping blocks up to
// 4 MiB on the heap and up to 64 MiB of free heap before trimming makes a slice fit 4.4 → 3.2 ms (fit_bench) for
// at most 64 MiB more resident memory. Maps (tens of MB each) are still mmapped and returned when freed.
#pragma once

namespace cuffwatch::common {

inline constexpr int mmap_threshold_bytes = 4 << 20;
inline constexpr int trim_threshold_bytes = 64 << 20;

// Call once at the start of main(), before threads start. A no-op where the C library is not glibc.
void tune_allocator();

}  // namespace cuffwatch::common
