// The x86-64 levels a build can target (CMakeLists.txt, CUFFWATCH_X86_LEVEL), tested on the running processor:
// the configure-time probe (cmake/x86_level_probe.cpp) picks the highest for `auto`, and the guard
// (instruction_set_guard.cpp) refuses a processor without the level a program was built for. Compiled for any
// x86-64 (target "arch=x86-64") so that the tests run on the processors they reject.
#pragma once

namespace cuffwatch::x86_level {

// x86-64-v3: AVX, AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE (every processor with the ones tested has the rest).
[[gnu::target("arch=x86-64")]] inline bool has_v3() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx") && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("popcnt");
}

// x86-64-v4: v3 and AVX-512 F, BW, CD, DQ, VL (libgcc's tests include the operating system's support for the
// AVX-512 registers).
[[gnu::target("arch=x86-64")]] inline bool has_v4() {
  return has_v3() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512cd") &&
         __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
}

}  // namespace cuffwatch::x86_level
