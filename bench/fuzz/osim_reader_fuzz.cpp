// libFuzzer entry point for the OpenSim model reader: any bytes given to read_osim_string either load or
// give a ModelError. Any other exception, a crash or a sanitizer report is a finding.
//
// Loaded models are also run through forward kinematics and the muscle path lengths at their default
// coordinates, so that a model the reader accepts but cannot be computed with shows up as well.
//
// Replay (every CTest run): the corpus bench/fuzz/corpus/osim/ goes through this function in the
// `osim_reader_replay` program, test fuzz.osim_reader.replay (`ctest -R fuzz`).
//
// The real fuzzer (clang, libFuzzer + AddressSanitizer + libstdc++ assertions), from the source root:
//   cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ && cmake --build build-fuzz --target osim_reader_fuzz
//   mkdir -p /tmp/osim-corpus   # new inputs go to the first directory: keep them out of the committed one
//   build-fuzz/bench/osim_reader_fuzz /tmp/osim-corpus bench/fuzz/corpus/osim -dict=bench/fuzz/osim.dict -max_total_time=60
// Add -DCUFFWATCH_FUZZ_SANITIZERS=address,undefined (and -DCMAKE_CXX_FLAGS=-fno-sanitize-recover=undefined) for UBSan.
// A crash leaves crash-<sha1> in the working directory: minimise it with
//   build-fuzz/bench/osim_reader_fuzz -minimize_crash=1 -runs=20000 -exact_artifact_path=min crash-<sha1>
// and add it to bench/fuzz/corpus/osim/ as crash-<what>.osim (the replay then keeps it fixed).
#include <cstddef>
#include <cstdint>
#include <string>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/osim_reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace cuffwatch::model;
  const std::string xml(reinterpret_cast<const char*>(data), size);
  Model model;
  try {
    model = read_osim_string(xml, "fuzz.osim");
  } catch (const ModelError&) {
    return 0;   // refused with a reason: fine
  }
  // The model must be usable as read.
  Data d(model);
  const Eigen::VectorXd q = model.default_coordinates();
  forward_kinematics(model, d, q);
  for (const auto& m : model.muscles) {
    try {
      volatile double length = path_length(model, d, m.path, q);
      (void)length;
    } catch (const cuffwatch::common::Error&) {
      // path_length refuses what it does not compute yet (e.g. wrapping) with a typed error: fine.
    }
  }
  return 0;
}
