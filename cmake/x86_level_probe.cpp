// Configure-time probe (CMakeLists.txt, CUFFWATCH_X86_LEVEL=auto): prints the highest x86-64 level whose
// instructions the build machine's processor has (the ones the compiler then uses): x86-64-v4 (AVX-512 F, BW, CD,
// DQ, VL on top of v3), x86-64-v3 (AVX, AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE) or x86-64. The same tests as
// src/common/instruction_set_guard.cpp, which refuses a processor without the level a build is for.
#include <cstdio>

int main() {
  __builtin_cpu_init();
  const bool v3 = __builtin_cpu_supports("avx") && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                  __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
                  __builtin_cpu_supports("popcnt");   // (every processor with these has F16C, LZCNT and MOVBE too)
  const bool v4 = v3 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512cd") &&
                  __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
  std::fputs(v4 ? "x86-64-v4" : v3 ? "x86-64-v3" : "x86-64", stdout);
  return 0;
}
