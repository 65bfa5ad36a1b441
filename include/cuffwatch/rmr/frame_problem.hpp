// RMR's problem at one frame, built analytically from the model's dynamics: the acceleration constraint, the
// glenohumeral reaction and its stability cone, affine in x = [activations; reserve controls], with bounds and weights.
#pragma once

#include <span>
#include <string>
#include <string_view>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "cuffwatch/model/dynamics.hpp"
#include "cuffwatch/rmr/rmr_model.hpp"

namespace cuffwatch::rmr {

// The problem (docs/rmr.md), with F the glenohumeral reaction force on the parent (scapula) in ground:
//
//   minimise   Σ weights_i x_i²                                     (w = 1 on activations, μ = 10 on reserves)
//   subject to acc_lower ≤ A_acc x ≤ acc_upper                      (A_acc x = b, b = q̈ − q̈_passive, with a band)
//              lower ≤ x ≤ upper                                    (activation dynamics; reserve limits)
//              ‖cone_C x + cone_d‖ ≤ cone_eᵀ x + cone_f             (‖P F‖ ≤ tan θ_max · n·F, F = A_F x + F0)
struct FrameOptions {
  double muscle_weight = 1.0;       // w_i (seed-002a eq. 2.1)
  double reserve_weight = 10.0;     // μ_j (ibid.)
  bool activation_dynamics = true;  // bounds from the previous frame (eq. 2.5); off: [minimum_activation, 1]
  double tau_act = 0.01, tau_deact = 0.04;   // s (ibid.; the authors' RMRsolver.py defaults)
  // Reserve controls within ±reserve_bound (the authors' Python: [−600, 600]), intersected with the actuator's
  // min_control/max_control; the generalised force is optimal_force · c.
  double reserve_bound = 600.0;
  // The equality band of the authors' Python (utilsRMRsolver.addTolerance): b_j·(1 ∓ band), sides swapped for
  // b_j < 0, and [−band, band] (absolute, rad/s²) when |b_j| < band. 0: an exact equality (the MATLAB code).
  double acceleration_band = 0.001;
  // Plausibility limits: beyond them the frame is refused (FrameStatus), never solved.
  double max_external_force = 2000.0;    // N, per external force
  double max_external_torque = 300.0;    // N·m, per external force
  double max_speed = 100.0;              // rad/s (m/s), per free coordinate
  double max_acceleration = 1.0e4;       // rad/s² (m/s²), per free coordinate
  double range_tolerance = 0.0;          // rad (m) a free coordinate may lie outside its range
};

enum class FrameStatus {
  ok,
  invalid_state,         // a coordinate, speed or acceleration that is not finite or beyond the plausibility limits
  out_of_range,          // a free coordinate outside the model's range (beyond range_tolerance)
  invalid_load,          // an external force or torque that is not finite or beyond the plausibility limits
  invalid_previous,      // previous activations not finite or outside [0, 1], or a time step that is not > 0
  numerical_failure,     // the dynamics failed at this state (singular mass matrix, non-finite result)
};
std::string_view to_string(FrameStatus s);

// One frame's problem; sized once for an RmrModel and overwritten by every build_frame (no allocation then).
struct FrameProblem {
  explicit FrameProblem(const RmrModel& rmr);

  FrameStatus status = FrameStatus::numerical_failure;
  std::string message;          // empty when ok; otherwise what was wrong, naming the input
  bool ok() const { return status == FrameStatus::ok; }

  // Acceleration constraint over the free coordinates (rows in RmrModel::free_coordinates order).
  Eigen::MatrixXd A_acc;                   // nf × nx: q̈ per unit x_i (1/s² per unit activation or control)
  Eigen::VectorXd b;                       // q̈ − q̈_passive
  Eigen::VectorXd acc_lower, acc_upper;    // the band around b (FrameOptions::acceleration_band)
  Eigen::VectorXd qddot_passive;           // q̈ with x = 0: gravity, velocity terms, passive muscle forces, external load

  // Glenohumeral reaction: the force the child (humerus) exerts on the parent (scapula) through the joint —
  // OpenSim's Joint::calcReactionOnParentExpressedInGround, the negative of model::joint_reaction's force —
  // expressed in ground, in N: F = A_F x + F0.
  Eigen::Matrix<double, 3, Eigen::Dynamic> A_F;
  Eigen::Vector3d F0 = Eigen::Vector3d::Zero();

  // Stability cone, in ground: axis n from the humeral-head centre to the glenoid centre at this frame, P the two
  // unit rows spanning its normal plane. cone_C = P·A_F, cone_d = P·F0, cone_e = tan θ_max·A_Fᵀn, cone_f = tan θ_max·n·F0.
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();
  Eigen::Matrix<double, 2, 3> normal_plane = Eigen::Matrix<double, 2, 3>::Zero();
  double theta_max = 0, tan_theta_max = 0;
  Eigen::Matrix<double, 2, Eigen::Dynamic> cone_C;
  Eigen::Vector2d cone_d = Eigen::Vector2d::Zero();
  Eigen::VectorXd cone_e;
  double cone_f = 0;

  Eigen::VectorXd lower, upper;            // bounds on x
  Eigen::VectorXd weights;                 // cost Σ weights_i x_i² (a solver's H = 2·diag(weights))

  // The muscles at this frame (rigid tendon): tension = activation·active_force + passive_force.
  Eigen::VectorXd active_force, passive_force;   // N per unit activation; N
  Eigen::VectorXd muscle_length, lengthening_speed;   // m, m/s (path length and its rate, tangent points fixed)

  // F at x, and its angle (rad) from the cone's axis.
  Eigen::Vector3d reaction(const Eigen::Ref<const Eigen::VectorXd>& x) const { return A_F * x + F0; }
  double cone_angle(const Eigen::Ref<const Eigen::VectorXd>& x) const;
};

// Per-thread workspace of build_frame, allocated once.
struct RmrData {
  explicit RmrData(const RmrModel& rmr);
  model::Data model_data;
  Eigen::VectorXd q, qdot, qddot, r, h;            // full coordinate vectors (model order)
  Eigen::MatrixXd mass, mass_free;                 // M, and its free block
  Eigen::LLT<Eigen::MatrixXd> llt;
  Eigen::MatrixXd tau_per_x;                       // nf × nx: generalised force on the free coordinates per unit x
  Eigen::VectorXd tau_passive;                     // nf: Σ r·P − h on the free coordinates
  Eigen::Matrix<double, 3, Eigen::Dynamic> arm_pull;   // per muscle: the force on the joint's outboard bodies per unit tension
  Eigen::Matrix<double, 3, Eigen::Dynamic> reaction_rate;   // nf: ∂(force on the child)/∂q̈_free
};

// The authors' addTolerance (utilsRMRsolver.py): [b(1 − band), b(1 + band)] per row, sides swapped for b < 0, and
// [−band, band] (absolute) where |b| < band; band 0 gives lo = hi = b. Writes lo and hi (sized like b).
void acceleration_band(const Eigen::Ref<const Eigen::VectorXd>& b, double band, Eigen::Ref<Eigen::VectorXd> lo,
                       Eigen::Ref<Eigen::VectorXd> hi);

// Builds the frame at free coordinates q, speeds qdot, accelerations qddot (nf each, RmrModel::free_coordinates
// order; radians), external forces (e.g. the robot's brace; may be empty), the previous frame's activations (nm,
// or empty for a first frame: bounds [minimum_activation, 1]) and the time step dt (s; used only with previous
// activations). Writes `out`, including out.status: a frame with bad data gets a status and a message and its
// numbers are left as they were; a frame whose dynamics fail (numerical_failure) has its matrices zeroed — never NaN. RmrError for a caller's mistake: vectors of the wrong size, an external
// force on a body that does not exist, `out` or `data` sized for another model, options out of their domain.
// Returns out.status.
FrameStatus build_frame(const RmrModel& rmr, RmrData& data, const Eigen::Ref<const Eigen::VectorXd>& q,
                        const Eigen::Ref<const Eigen::VectorXd>& qdot, const Eigen::Ref<const Eigen::VectorXd>& qddot,
                        std::span<const model::ExternalForce> external, const Eigen::Ref<const Eigen::VectorXd>& previous_activations,
                        double dt, const FrameOptions& options, FrameProblem& out);

}  // namespace cuffwatch::rmr
