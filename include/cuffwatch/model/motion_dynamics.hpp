// Inverse dynamics over a whole motion file, run as OpenSim's AnalyzeTool runs its InverseDynamics analysis:
// coordinates preprocessed (pad, low-pass, splines), then the generalised forces of every coordinate per frame.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/coordinate_filter.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/model/motion.hpp"

namespace cuffwatch::model {

struct InverseDynamicsRun {
  // The frames run are those at or before start and end on the analysis grid (Storage::findIndex, both included);
  // the defaults take the motion's first and last time.
  double start_time = -std::numeric_limits<double>::infinity();
  double end_time = std::numeric_limits<double>::infinity();
  CoordinatePreprocessing preprocessing;   // lowpass_cutoff_hz < 0: no filtering (OpenSim's default)
};

struct GeneralizedForceTable {
  std::vector<std::string> columns;   // one per model coordinate, named as OpenSim names them
  std::vector<double> time;
  Eigen::MatrixXd values;             // N·m for rotational, N for translational coordinates
};

// A motion prepared as OpenSim's analyses prepare it: coordinates preprocessed on the analysis grid and the frames
// [first, last] that the run's start and end select. `analysis` names the caller in errors ("inverse dynamics").
// Coordinates the motion lacks keep their default value and are listed in `missing`.
struct PreparedMotion {
  CoordinateTrajectories states;
  std::size_t first = 0, last = 0;
};
PreparedMotion prepare_motion(const Model& model, const MotionTable& motion, const CoordinatePreprocessing& preprocessing, double start_time,
                              double end_time, const std::string& analysis, std::vector<std::string>* missing);

// OpenSim's column label of a coordinate's generalised force: "<name>_moment" (rotational), "<name>_force"
// (translational), the bare name (coupled).
std::string generalized_force_label(const Coordinate& coordinate);

// Gravity is the only model force (the InverseDynamics analysis with use_model_force_set = false drops the muscles
// and arm26 has no other forces); no external loads. Coordinates the motion lacks keep their default value and are
// listed in `missing`. Errors from the preprocessing (ModelError) name the coordinate and frame.
GeneralizedForceTable inverse_dynamics_over_motion(const Model& model, const MotionTable& motion, const InverseDynamicsRun& run,
                                                   std::vector<std::string>* missing = nullptr);

}  // namespace cuffwatch::model
