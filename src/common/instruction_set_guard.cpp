// The processor check of a build for x86-64-v3 or x86-64-v4 (CMakeLists.txt, CUFFWATCH_X86_LEVEL): compiled into
// every program that links the core (an INTERFACE source of cuffwatch_core), it runs before any other initialiser of
// the program and stops it with a message saying what to do, where the first AVX2, FMA or AVX-512 instruction would
// otherwise end it with SIGILL somewhere in a computation. The check itself is compiled for any x86-64 (target
// "arch=x86-64"), so it runs on the processors it rejects; so are the tests (x86_level.hpp, shared with the probe).
#if (defined(CUFFWATCH_REQUIRE_X86_64_V3) || defined(CUFFWATCH_REQUIRE_X86_64_V4)) && (defined(__x86_64__) || defined(_M_X64))
#include <cstdio>
#include <cstdlib>

#include "x86_level.hpp"

namespace {

[[gnu::target("arch=x86-64")]] [[gnu::constructor(101)]] void require_x86_level() {
  const bool v3 = cuffwatch::x86_level::has_v3();
#if defined(CUFFWATCH_REQUIRE_X86_64_V4)
  if (cuffwatch::x86_level::has_v4()) return;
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
