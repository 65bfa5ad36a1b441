// Reading OpenSim model documents, 3.x (joints nested in bodies) and 4.x (JointSet, sockets, offset frames),
// into a Model. Anything unsupported that would change a computed number is an error naming the element
// and its line; what only affects display is skipped with a warning.
#pragma once

#include <string>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

// A model file that cannot be read or assembled: the message says where ("FILE:LINE: <Element name>") and why.
class ModelError : public common::Error {
 public:
  explicit ModelError(const std::string& message) : common::Error(common::ErrorKind::invalid_input, "invalid_model", message) {}
};

Model read_osim_file(const std::string& path);
// The whole file as text; ModelError when it cannot be read.
std::string read_text_file(const std::string& path);
// `source_name` names the document in error messages.
Model read_osim_string(const std::string& xml, const std::string& source_name);

}  // namespace cuffwatch::model
