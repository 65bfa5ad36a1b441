// The processor check of a build for x86-64-v3 or x86-64-v4 (CMakeLists.txt, CUFFWATCH_X86_LEVEL): compiled into
// every program that links the core (an INTERFACE source of cuffwatch_core), it runs before any other initialiser of
// the program and stops it with a message saying what to do, where the first AVX2, FMA or AVX-512 instruction would
// otherwise end it with SIGILL somewhere in a computation. The check itself is compiled for any x86-64 (target
// "arch=x86-64"), so it runs on the processors it rejects. (cmake/x86_level_probe.cpp makes the same tests.)
#if (defined(CUFFWATCH_REQUIRE_X86_64_V3) || defined(CUFFWATCH_REQUIRE_X86_64_V4)) && (defined(__x86_64__) || defined(_M_X64))
#include <cstdio>
#include <cstdlib>

namespace {

[[gnu::target("arch=x86-64")]] [[gnu::constructor(101)]] void require_x86_level() {
  __builtin_cpu_init();
  const bool v3 = __builtin_cpu_supports("avx") && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                  __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
                  __builtin_cpu_supports("popcnt");   // (every processor with these has F16C, LZCNT and MOVBE too)
#if defined(CUFFWATCH_REQUIRE_X86_64_V4)
  const bool v4 = v3 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512cd") &&
                  __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
  if (v4) return;
  std::fputs(v3 ? "cuffwatch: this build uses x86-64-v4 instructions (AVX-512), which this processor does not have.\n"
                  "Rebuild it for this processor: cmake -DCUFFWATCH_X86_LEVEL=x86-64-v3 (README, \"Processors\").\n"
                : "cuffwatch: this build uses x86-64-v4 instructions (AVX-512, AVX2, FMA), which this processor does not have.\n"
                  "Rebuild it for any x86-64 processor: cmake -DCUFFWATCH_X86_LEVEL=x86-64 (README, \"Processors\").\n",
             stderr);
#else
  if (v3) return;
  std::fputs("cuffwatch: this build uses x86-64-v3 instructions (AVX2, FMA, BMI2), which this processor does not have.\n"
             "Rebuild it for any x86-64 processor: cmake -DCUFFWATCH_X86_LEVEL=x86-64 (README, \"Processors\").\n",
             stderr);
#endif
  std::_Exit(78);   // (EX_CONFIG: the build does not fit this machine)
}

}  // namespace
#endif
