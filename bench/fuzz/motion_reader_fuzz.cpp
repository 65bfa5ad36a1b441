// libFuzzer entry point for the motion/storage reader: any bytes given to read_motion_string either read
// or give a ModelError. Any other exception, a crash, a sanitizer report or a table whose shape does not
// match its own columns (checked below) is a finding.
//
// Replay (every CTest run): the corpus bench/fuzz/corpus/motion/ goes through this function in the
// `motion_reader_replay` program, test fuzz.motion_reader.replay (`ctest -R fuzz`).
//
// The real fuzzer (clang, libFuzzer + AddressSanitizer + libstdc++ assertions), from the source root:
//   cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ && cmake --build build-fuzz --target motion_reader_fuzz
//   mkdir -p /tmp/motion-corpus   # new inputs go to the first directory: keep them out of the committed one
//   build-fuzz/bench/motion_reader_fuzz /tmp/motion-corpus bench/fuzz/corpus/motion -dict=bench/fuzz/motion.dict -max_total_time=60
// Add -DCUFFWATCH_FUZZ_SANITIZERS=address,undefined (and -DCMAKE_CXX_FLAGS=-fno-sanitize-recover=undefined) for UBSan.
// A crash leaves crash-<sha1> in the working directory: minimise it with
//   build-fuzz/bench/motion_reader_fuzz -minimize_crash=1 -runs=20000 -exact_artifact_path=min crash-<sha1>
// and add it to bench/fuzz/corpus/motion/ as crash-<what>.mot (the replay then keeps it fixed).
// The source name alternates between a .mot and a .sto name (the first byte decides) so that both unit
// rules (legacy SIMM .mot in degrees) are reached.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "cuffwatch/model/motion.hpp"
#include "cuffwatch/model/osim_reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace cuffwatch::model;
  const std::string text(reinterpret_cast<const char*>(data), size);
  const std::string name = size > 0 && (data[0] & 1) ? "fuzz.sto" : "fuzz.mot";
  MotionTable t;
  try {
    t = read_motion_string(text, name);
  } catch (const ModelError&) {
    return 0;
  }
  // The table is consistent with itself.
  if (t.values.rows() != static_cast<Eigen::Index>(t.time.size()) || t.values.cols() != static_cast<Eigen::Index>(t.columns.size()))
    std::abort();
  return 0;
}
