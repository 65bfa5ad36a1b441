// Live strain of the rotator-cuff elements: from a glenohumeral pose and each element's own activation, the
// compliant-tendon static equilibrium (fibre speed 0) of each element, and the tendon/cuff aggregates (maximum).
#pragma once

#include <array>
#include <limits>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model.hpp"
#include "cuffwatch/strain/vocabulary.hpp"

namespace cuffwatch::strain {

// Strain per element, percent: ε = (l_T − l_TS)/l_TS · 100 at the static equilibrium; a slack tendon (fibre at its
// minimum length, or tendon shorter than its slack length) is 0, as in the authors' maps. NaN for an element
// the evaluator was not built for; a tendon with none of its elements evaluated is NaN too.
struct StrainResult {
  static constexpr double none = std::numeric_limits<double>::quiet_NaN();
  std::array<double, element_count> element{none, none, none, none, none, none, none, none};
  std::array<double, tendon_count> tendon{none, none, none, none};   // maximum over its evaluated elements
  double cuff = none;                                                // maximum over every evaluated element
  int unconverged = 0;   // equilibria that did not converge (OpenSim would throw); their value is the solver's last
};

// Immutable: built once from a model (which must outlive it) and shared between threads; each thread evaluates
// through its own Workspace. The shoulder girdle stays at the model's default coordinates; AR is not clamped to
// the coordinate's range (the authors' maps go to AR 98°).
class LiveStrain {
 public:
  // ModelError when the model lacks one of `elements`' muscles, the GlenoHumeral coordinates, or a muscle is not
  // a Millard2012EquilibriumMuscle.
  explicit LiveStrain(const model::Model& m, std::span<const Element> elements = all_elements);
  // The constructor's checks alone (the same ModelError), without building the equilibria's start tables (tens of
  // milliseconds): for a request that only needs to know the model can serve these elements.
  static void check_model(const model::Model& m, std::span<const Element> elements = all_elements);

  struct Workspace {
    explicit Workspace(const LiveStrain& s);
    model::Data data;                                  // poses of the bodies the elements' paths use (others stale)
    Eigen::VectorXd q;                                 // all coordinates: girdle at default, GH set per pose
    std::array<double, element_count> path_length{};   // per element slot (set_pose), metres
  };

  const model::Model& model() const { return model_; }
  std::span<const Element> elements() const { return elements_; }
  double minimum_activation(std::size_t slot) const { return muscles_[slot].minimum_activation; }

  // theta_rad = (PE, SE, AR) in radians (common::to_theta_rad); activations indexed by Element (a value below an
  // element's minimum activation is evaluated at that minimum). Allocation-free.
  void evaluate(Workspace& ws, const Eigen::Vector3d& theta_rad, std::span<const double, element_count> activations,
                StrainResult& out) const;

  // The two halves of evaluate, for the map builder (many activations at one pose): the pose's path lengths into
  // ws.path_length, then one element slot's strain (percent) at an activation; *unconverged incremented on failure.
  void set_pose(Workspace& ws, const Eigen::Vector3d& theta_rad) const;
  double slot_strain(const Workspace& ws, std::size_t slot, double activation, int* unconverged) const;

 private:
  const model::Model& model_;
  std::vector<Element> elements_;
  std::vector<int> muscle_index_;
  std::vector<model::MillardMuscle> muscles_;
  std::vector<model::EquilibriumStarts> starts_;   // per slot: where each equilibrium starts (a function of the muscle)
  int pe_ = -1, se_ = -1, ar_ = -1;
  std::vector<int> pose_joints_;   // the joints set_pose recomputes (model::joints_to_update)
};

}  // namespace cuffwatch::strain
