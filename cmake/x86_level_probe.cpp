// Configure-time probe (CMakeLists.txt, CUFFWATCH_X86_LEVEL=auto): prints the highest x86-64 level whose
// instructions the build machine's processor has, x86-64-v4, x86-64-v3 or x86-64 (src/common/x86_level.hpp).
#include <cstdio>

#include "../src/common/x86_level.hpp"

int main() {
  namespace level = cuffwatch::x86_level;
  std::fputs(level::has_v4() ? "x86-64-v4" : level::has_v3() ? "x86-64-v3" : "x86-64", stdout);
  return 0;
}
