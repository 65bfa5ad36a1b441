// OpenSim motion and storage files (.mot/.sto): headers of version 1 and 3 and the legacy SIMM header,
// degrees or radians, short coordinate names or absolute state paths; and writing .sto as OpenSim does.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/model.hpp"

namespace cuffwatch::model {

struct MotionTable {
  std::string name;
  std::vector<std::string> columns;   // labels after "time"
  std::vector<double> time;
  Eigen::MatrixXd values;             // rows = frames, cols = columns
  bool in_degrees = false;            // from the header; OpenSim's rule: absent means radians (no conversion)
};

// A value that is not finite (nan, inf) is an error naming its line, unless `allow_non_finite_values`: then it is
// kept as read, for callers that judge frame by frame (RMR gives such a frame a status). Times must be finite always.
MotionTable read_motion_file(const std::string& path, bool allow_non_finite_values = false);
MotionTable read_motion_string(const std::string& text, const std::string& source_name, bool allow_non_finite_values = false);

// Generalised coordinates per frame (radians/metres): columns matched by coordinate name or by the state
// path "/jointset/<joint>/<coordinate>/value"; rotational columns converted when the file is in degrees.
// Coordinates the file lacks keep their default value; `missing` (if given) lists them.
Eigen::MatrixXd coordinates_from_motion(const Model& model, const MotionTable& motion, std::vector<std::string>* missing = nullptr);

// Writes a version-1 .sto file (header, "endheader", tab-separated, 16 significant digits). `notes`: extra header
// lines after the name (e.g. a legend of coded columns); each must be one line without '='.
void write_sto(const std::string& path, const std::string& name, const std::vector<std::string>& columns,
               const std::vector<double>& time, const Eigen::MatrixXd& values, bool in_degrees = false,
               const std::vector<std::string>& notes = {});

}  // namespace cuffwatch::model
