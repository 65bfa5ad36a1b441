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

MotionTable read_motion_file(const std::string& path);
MotionTable read_motion_string(const std::string& text, const std::string& source_name);

// Generalised coordinates per frame (radians/metres): columns matched by coordinate name or by the state
// path "/jointset/<joint>/<coordinate>/value"; rotational columns converted when the file is in degrees.
// Coordinates the file lacks keep their default value; `missing` (if given) lists them.
Eigen::MatrixXd coordinates_from_motion(const Model& model, const MotionTable& motion, std::vector<std::string>* missing = nullptr);

// Writes a version-1 .sto file (header, "endheader", tab-separated, 16 significant digits).
void write_sto(const std::string& path, const std::string& name, const std::vector<std::string>& columns,
               const std::vector<double>& time, const Eigen::MatrixXd& values, bool in_degrees = false);

}  // namespace cuffwatch::model
