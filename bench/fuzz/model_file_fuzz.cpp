// libFuzzer entry point for the product's model files: any bytes given to load_model_string (as a
// `.cwmodel.json`, so content that is neither XML nor JSON goes to the JSON reader) either load or give a
// ModelError. Any other exception, a crash or a sanitizer report is a finding.
//
// A model the reader accepts must be safe to compute with (that is what its index checks are for): it is run
// through forward kinematics, path lengths and moment arms at its default coordinates and at every
// coordinate's range ends, and written back out (which must give the same text again).
//
// Replay (every CTest run): the corpus bench/fuzz/corpus/model_file/ goes through this function in the
// `model_file_replay` program, test fuzz.model_file.replay (`ctest -R fuzz`).
//
// The real fuzzer (clang, libFuzzer + AddressSanitizer + libstdc++ assertions), from the source root:
//   cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ && cmake --build build-fuzz --target model_file_fuzz
//   mkdir -p /tmp/model-file-corpus   # new inputs go to the first directory: keep them out of the committed one
//   build-fuzz/bench/model_file_fuzz /tmp/model-file-corpus bench/fuzz/corpus/model_file -dict=bench/fuzz/model_file.dict -max_total_time=60
// A crash leaves crash-<sha1> in the working directory: minimise it (-minimize_crash=1) and add it to
// bench/fuzz/corpus/model_file/ as crash-<what>.cwmodel.json (the replay then keeps it fixed).
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/model_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace cuffwatch::model;
  const std::string text(reinterpret_cast<const char*>(data), size);
  ModelFile file;
  try {
    file = load_model_string(text, "fuzz.cwmodel.json");
  } catch (const ModelError&) {
    return 0;   // refused with a reason: fine
  }
  const Model& model = file.model;
  Data d(model);
  Eigen::VectorXd dl(static_cast<Eigen::Index>(model.coordinates.size()));
  auto compute_at = [&](const Eigen::VectorXd& q) {
    forward_kinematics(model, d, q);
    for (const auto& m : model.muscles) {
      try {
        volatile double length = path_length_derivative(model, d, m.path, q, dl);
        (void)length;
      } catch (const cuffwatch::common::Error&) {
        // what the path code refuses with a typed error (WrapTorus): fine
      }
    }
  };
  Eigen::VectorXd q = model.default_coordinates();
  compute_at(q);
  for (std::size_t c = 0; c < model.coordinates.size(); ++c) {
    const auto i = static_cast<Eigen::Index>(c);
    const double keep = q[i];
    q[i] = model.coordinates[c].range_min;
    compute_at(q);
    q[i] = model.coordinates[c].range_max;
    compute_at(q);
    q[i] = keep;
  }
  // A product file that loads writes back to a file that loads to the same text (nothing lost on the way).
  if (file.header) {
    const std::string once = write_model_json(model, *file.header);
    if (write_model_json(read_model_json(once, "fuzz-again.cwmodel.json").model, *file.header) != once)
      throw std::logic_error("a model file does not write back to the same text");
  }
  return 0;
}
