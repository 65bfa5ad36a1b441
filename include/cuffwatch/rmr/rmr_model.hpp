// What RMR needs to know about a musculoskeletal model, worked out once: the free coordinates, the muscles (as
// rigid-tendon Millard muscles), one reserve actuator per free coordinate, the glenohumeral joint and its stability cone.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/model/millard_muscle.hpp"
#include "cuffwatch/model/model.hpp"

namespace cuffwatch::rmr {

// A model RMR cannot use, or a caller's mistake (wrong sizes, a body that does not exist): code "invalid_rmr".
// Bad data of one frame (NaN, out of range, an absurd load) is not an exception but a FrameStatus (frame_problem.hpp).
class RmrError : public common::Error {
 public:
  explicit RmrError(const std::string& message) : common::Error(common::ErrorKind::invalid_input, "invalid_rmr", message) {}
};

struct RmrModelOptions {
  std::string joint = "GlenoHumeral";                 // the joint whose reaction the cone constrains
  std::string glenoid_center_marker = "Glenoid_Center";
  std::string humeral_head_marker = "HumHead_Center";
  std::string glenoid_edge_marker = "Glenoid_Edge";
  // The optimal force (N·m or N per unit control) of a reserve made for a free coordinate the model gives no
  // CoordinateActuator. The scaled model has one per GH coordinate, each with optimal_force 1 (its file), so
  // this is not used there.
  double default_reserve_optimal_force = 1.0;
};

// One reserve: an ideal actuator on one free coordinate, generalised force = optimal_force · c.
struct Reserve {
  std::string name;
  int coordinate = -1;        // model coordinate index
  double optimal_force = 1.0;
  double min_control = -std::numeric_limits<double>::infinity(), max_control = std::numeric_limits<double>::infinity();
  int actuator = -1;          // index into Model::actuators, or -1 when made here (RmrModelOptions)
};

// Immutable after construction; shared by every thread (each with its own RmrData). Keeps a reference to the
// model::Model, which must outlive it.
//
// The free coordinates are the model's unlocked ones (the scaled model: plane_elv, shoulder_elv, axial_rot); every
// locked coordinate is held at its default value with zero speed and acceleration (the girdle, as the file says).
// Enforced kinematic constraints are accepted only when every coordinate outside the cone's joint is locked: then
// they act between locked bodies (the scaled model's AC PointConstraint joins clavicle and scapula) and change
// neither the free accelerations nor the joint's reaction. Decision variables x = [a; c]: the muscles' activations
// in model order, then one reserve per free coordinate in free-coordinate order.
class RmrModel {
 public:
  // RmrError naming what is missing: the joint, a marker, a free coordinate outside the joint while constraints are
  // enforced, a muscle that is not a Millard2012EquilibriumMuscle, a reserve without a positive optimal force.
  explicit RmrModel(const model::Model& model, const RmrModelOptions& options = {});

  const model::Model& model() const { return *model_; }
  const std::vector<int>& free_coordinates() const { return free_; }
  const std::vector<model::MillardMuscle>& muscles() const { return muscles_; }
  const std::vector<Reserve>& reserves() const { return reserves_; }
  const std::vector<std::string>& columns() const { return columns_; }   // muscle names, then reserve names
  int num_muscles() const { return static_cast<int>(muscles_.size()); }
  int num_free() const { return static_cast<int>(free_.size()); }
  int num_variables() const { return num_muscles() + num_free(); }

  int joint() const { return joint_; }                          // the cone's joint (model joint index)
  // Bodies moved by the joint (its child and everything outboard of it): the muscles' pull on these loads the joint.
  bool outboard(int body) const { return outboard_[static_cast<std::size_t>(body)] != 0; }
  int marker_glenoid_center() const { return gc_; }
  int marker_humeral_head() const { return hh_; }
  int marker_glenoid_edge() const { return ge_; }

  // The cone's half-angle: the angle at the humeral-head centre between the glenoid centre and the glenoid edge,
  // at the default pose (the authors' get_glenoid_status). Radians.
  double theta_max() const { return theta_max_; }
  double head_to_glenoid_distance() const { return head_to_glenoid_; }   // |HH − GC|, m, at the default pose
  double glenoid_radius() const { return glenoid_radius_; }              // |GC − GE|, m

  const Eigen::VectorXd& default_coordinates() const { return q_default_; }

  // Per free coordinate k: the body whose composite (subtree) inertia times k's axis is the rate at which the
  // joint's transmitted wrench grows with q̈_k — the cone joint's child for the joint itself and the joints inboard
  // of it, the coordinate's own child for a joint outboard of it, −1 for a coordinate that does not move the joint's
  // subtree.
  int reaction_inertia_body(int k) const { return reaction_body_[static_cast<std::size_t>(k)]; }

 private:
  const model::Model* model_;
  std::vector<int> free_;
  std::vector<model::MillardMuscle> muscles_;
  std::vector<Reserve> reserves_;
  std::vector<std::string> columns_;
  int joint_ = -1, gc_ = -1, hh_ = -1, ge_ = -1;
  std::vector<char> outboard_;
  std::vector<int> reaction_body_;
  double theta_max_ = 0, head_to_glenoid_ = 0, glenoid_radius_ = 0;
  Eigen::VectorXd q_default_;
};

}  // namespace cuffwatch::rmr
