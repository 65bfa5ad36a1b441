// Configure-time probe (CMakeLists.txt, CUFFWATCH_X86_LEVEL=auto): exits 0 where the build machine's processor has
// x86-64-v3's instructions (the ones the compiler then uses: AVX, AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE), 1 where not.
int main() {
  __builtin_cpu_init();
  const bool v3 = __builtin_cpu_supports("avx") && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                  __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
                  __builtin_cpu_supports("popcnt");   // (every processor with these has F16C, LZCNT and MOVBE too)
  return v3 ? 0 : 1;
}
