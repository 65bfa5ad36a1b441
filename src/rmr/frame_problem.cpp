#include "cuffwatch/rmr/frame_problem.hpp"

#include <cmath>
#include <cstdio>

#include "cuffwatch/model/kinematics.hpp"
#include "cuffwatch/model/static_optimization.hpp"
#include "cuffwatch/rmr/activation_bounds.hpp"

namespace cuffwatch::rmr {

namespace {

using Eigen::Index;

constexpr std::size_t kMessageCapacity = 320;

// A status with its message, written without allocating (the message's capacity is reserved).
FrameStatus refuse(FrameProblem& out, FrameStatus s, const char* text) {
  out.status = s;
  out.message.assign(text);
  return s;
}

void check_size(const char* what, Index got, Index want) {
  if (got != want)
    throw RmrError(std::string("build_frame: ") + what + " has " + std::to_string(got) + " entries; expected " + std::to_string(want));
}

}  // namespace

void acceleration_band(const Eigen::Ref<const Eigen::VectorXd>& b, double band, Eigen::Ref<Eigen::VectorXd> lo,
                       Eigen::Ref<Eigen::VectorXd> hi) {
  for (Index j = 0; j < b.size(); ++j) {
    if (band > 0 && std::abs(b[j]) < band) {
      lo[j] = -band, hi[j] = band;
    } else {
      const double l = b[j] * (1.0 - band), u = b[j] * (1.0 + band);
      lo[j] = std::min(l, u), hi[j] = std::max(l, u);
    }
  }
}

std::string_view to_string(FrameStatus s) {
  switch (s) {
    case FrameStatus::ok: return "ok";
    case FrameStatus::invalid_state: return "invalid_state";
    case FrameStatus::out_of_range: return "out_of_range";
    case FrameStatus::invalid_load: return "invalid_load";
    case FrameStatus::invalid_previous: return "invalid_previous";
    case FrameStatus::numerical_failure: return "numerical_failure";
  }
  return "unknown";
}

FrameProblem::FrameProblem(const RmrModel& rmr) {
  const Index nf = rmr.num_free(), nx = rmr.num_variables(), nm = rmr.num_muscles();
  message.reserve(kMessageCapacity);
  message = "not built yet";
  A_acc.setZero(nf, nx);
  b.setZero(nf), acc_lower.setZero(nf), acc_upper.setZero(nf), qddot_passive.setZero(nf);
  A_F.setZero(3, nx);
  cone_C.setZero(2, nx);
  cone_e.setZero(nx);
  lower.setZero(nx), upper.setZero(nx), weights.setZero(nx);
  active_force.setZero(nm), passive_force.setZero(nm), muscle_length.setZero(nm), lengthening_speed.setZero(nm);
  theta_max = rmr.theta_max(), tan_theta_max = std::tan(theta_max);
}

double FrameProblem::cone_angle(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  const Eigen::Vector3d f = reaction(x);
  return std::atan2(f.cross(axis).norm(), f.dot(axis));
}

RmrData::RmrData(const RmrModel& rmr) : model_data(rmr.model()), llt(rmr.num_free()) {
  const auto nc = static_cast<Index>(rmr.model().coordinates.size());
  const Index nf = rmr.num_free(), nx = rmr.num_variables();
  q = rmr.default_coordinates();
  qdot.setZero(nc), qddot.setZero(nc), r.setZero(nc), h.setZero(nc);
  mass.setZero(nc, nc), mass_free.setZero(nf, nf);
  tau_per_x.setZero(nf, nx), tau_passive.setZero(nf);
  arm_pull.setZero(3, rmr.num_muscles());
  reaction_rate.setZero(3, nf);
}

FrameStatus build_frame(const RmrModel& rmr, RmrData& d, const Eigen::Ref<const Eigen::VectorXd>& q,
                        const Eigen::Ref<const Eigen::VectorXd>& qdot, const Eigen::Ref<const Eigen::VectorXd>& qddot,
                        std::span<const model::ExternalForce> external, const Eigen::Ref<const Eigen::VectorXd>& previous, double dt,
                        const FrameOptions& o, FrameProblem& out) {
  const model::Model& m = rmr.model();
  const Index nf = rmr.num_free(), nm = rmr.num_muscles(), nx = rmr.num_variables();
  const auto nc = static_cast<Index>(m.coordinates.size());
  const std::vector<int>& free = rmr.free_coordinates();

  // A caller's mistakes: exceptions.
  check_size("q", q.size(), nf);
  check_size("qdot", qdot.size(), nf);
  check_size("qddot", qddot.size(), nf);
  if (previous.size() != 0) check_size("previous_activations", previous.size(), nm);
  if (out.A_acc.rows() != nf || out.A_acc.cols() != nx || out.active_force.size() != nm)
    throw RmrError("build_frame: the FrameProblem was made for another model (its sizes differ)");
  if (d.q.size() != nc || d.tau_per_x.cols() != nx || d.arm_pull.cols() != nm)
    throw RmrError("build_frame: the RmrData was made for another model (its sizes differ)");
  for (const auto& e : external)
    if (e.body <= 0 || e.body >= static_cast<int>(m.bodies.size()))
      throw RmrError("build_frame: an external force names body " + std::to_string(e.body) + "; model '" + m.name + "' has bodies 1.." +
                     std::to_string(m.bodies.size() - 1) + " (0, ground, takes no load)");
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  auto non_negative = [](double v) { return std::isfinite(v) && v >= 0; };
  if (!non_negative(o.muscle_weight) || !non_negative(o.reserve_weight) || !positive(o.tau_act) || !positive(o.tau_deact) ||
      !positive(o.reserve_bound) || !non_negative(o.acceleration_band) || !positive(o.max_external_force) ||
      !positive(o.max_external_torque) || !positive(o.max_speed) || !positive(o.max_acceleration) || !non_negative(o.range_tolerance))
    throw RmrError("build_frame: FrameOptions out of their domain (weights, band and range tolerance must be finite and ≥ 0; "
                   "time constants, reserve bound and plausibility limits finite and > 0)");

  // Bad data of this frame: a status, and nothing computed.
  char msg[kMessageCapacity];
  for (Index k = 0; k < nf; ++k) {
    const model::Coordinate& c = m.coordinates[static_cast<std::size_t>(free[static_cast<std::size_t>(k)])];
    if (!std::isfinite(q[k]) || !std::isfinite(qdot[k]) || !std::isfinite(qddot[k])) {
      std::snprintf(msg, sizeof msg, "coordinate '%s': value %g, speed %g, acceleration %g (all must be finite)", c.name.c_str(), q[k], qdot[k],
                    qddot[k]);
      return refuse(out, FrameStatus::invalid_state, msg);
    }
    if (std::abs(qdot[k]) > o.max_speed || std::abs(qddot[k]) > o.max_acceleration) {
      std::snprintf(msg, sizeof msg, "coordinate '%s': speed %g, acceleration %g beyond the plausibility limits %g, %g", c.name.c_str(), qdot[k],
                    qddot[k], o.max_speed, o.max_acceleration);
      return refuse(out, FrameStatus::invalid_state, msg);
    }
    if (q[k] < c.range_min - o.range_tolerance || q[k] > c.range_max + o.range_tolerance) {
      std::snprintf(msg, sizeof msg, "coordinate '%s' = %g is outside its range [%g, %g]", c.name.c_str(), q[k], c.range_min, c.range_max);
      return refuse(out, FrameStatus::out_of_range, msg);
    }
  }
  for (std::size_t i = 0; i < external.size(); ++i) {
    const auto& e = external[i];
    if (!e.point_in_body.allFinite() || !e.force_in_ground.allFinite() || !e.torque_in_ground.allFinite()) {
      std::snprintf(msg, sizeof msg, "external force %zu (on body '%s'): point, force and torque must be finite", i,
                    m.bodies[static_cast<std::size_t>(e.body)].name.c_str());
      return refuse(out, FrameStatus::invalid_load, msg);
    }
    if (e.force_in_ground.norm() > o.max_external_force || e.torque_in_ground.norm() > o.max_external_torque || e.point_in_body.norm() > 10.0) {
      std::snprintf(msg, sizeof msg, "external force %zu (on body '%s'): |F| = %g N, |M| = %g N·m, point %g m from the body origin — beyond %g N, %g N·m, 10 m",
                    i, m.bodies[static_cast<std::size_t>(e.body)].name.c_str(), e.force_in_ground.norm(), e.torque_in_ground.norm(),
                    e.point_in_body.norm(), o.max_external_force, o.max_external_torque);
      return refuse(out, FrameStatus::invalid_load, msg);
    }
  }
  const bool rate_bounds = o.activation_dynamics && previous.size() == nm;
  if (rate_bounds) {
    if (!std::isfinite(dt) || !(dt > 0)) {
      std::snprintf(msg, sizeof msg, "time step dt = %g s since the previous frame must be finite and > 0", dt);
      return refuse(out, FrameStatus::invalid_previous, msg);
    }
    for (Index i = 0; i < nm; ++i)
      if (!std::isfinite(previous[i]) || previous[i] < 0 || previous[i] > 1) {
        std::snprintf(msg, sizeof msg, "previous activation of muscle '%s' = %g (must be in [0, 1])", rmr.columns()[static_cast<std::size_t>(i)].c_str(),
                      previous[i]);
        return refuse(out, FrameStatus::invalid_previous, msg);
      }
  }

  try {
    model::Data& md = d.model_data;
    for (Index k = 0; k < nf; ++k) {
      const int c = free[static_cast<std::size_t>(k)];
      d.q[c] = q[k], d.qdot[c] = qdot[k];
    }
    d.qddot.setZero();

    // Muscles: the generalised forces and the pull on the joint's outboard bodies per unit tension, along the path
    // as OpenSim applies it (GeometryPath::addInEquivalentForces: each straight segment between nodes on different
    // bodies pulls its two ends towards each other; tangent points fixed in the wrap body), and the rigid-tendon
    // force at the path's length and lengthening speed.
    model::forward_kinematics(m, md, d.q);
    model::update_coordinate_motion(m, md, d.q);
    d.tau_passive.setZero();
    for (Index i = 0; i < nm; ++i) {
      const model::GeometryPath& path = m.muscles[static_cast<std::size_t>(i)].path;
      const double v_applied = model::applied_moment_arms(m, md, path, d.q, d.qdot, d.r);
      const double l = model::path_nodes_length(md.path_nodes);
      Eigen::Vector3d pull = Eigen::Vector3d::Zero();
      const auto& nodes = md.path_nodes;
      for (std::size_t s = 0; s + 1 < nodes.size(); ++s) {
        const model::PathNode &a = nodes[s], &bn = nodes[s + 1];
        if (a.body == bn.body) continue;   // no force between points of one body
        const model::Vec3 seg = bn.ground - a.ground;
        const double len = seg.norm();
        if (len < 1e-15) continue;
        const model::Vec3 u = seg / len;
        if (rmr.outboard(a.body)) pull += u;
        if (rmr.outboard(bn.body)) pull -= u;
      }
      d.arm_pull.col(i) = pull;
      const double v = v_applied;   // OpenSim's lengthening speed, same-body moving-point segments included
      const model::RigidTendonForce f = model::rigid_tendon_force(rmr.muscles()[static_cast<std::size_t>(i)], l, v);
      out.active_force[i] = f.active, out.passive_force[i] = f.passive, out.muscle_length[i] = l, out.lengthening_speed[i] = v;
      for (Index k = 0; k < nf; ++k) {
        const double rk = d.r[free[static_cast<std::size_t>(k)]];
        d.tau_per_x(k, i) = rk * f.active;
        d.tau_passive[k] += rk * f.passive;
      }
    }
    for (Index k = 0; k < nf; ++k) d.tau_per_x(k, nm + k) = rmr.reserves()[static_cast<std::size_t>(k)].optimal_force;

    // h = C + G − ΣJᵀF_ext (q̈ = 0, held coordinates at rest), and the force the parent exerts on the child then.
    model::inverse_dynamics(m, md, d.q, d.qdot, d.qddot, external, d.h);
    const model::Vec3 child_force_at_rest = model::joint_reaction(m, md, rmr.joint(), model::ReactionFrame::ground).force;
    for (Index k = 0; k < nf; ++k) d.tau_passive[k] -= d.h[free[static_cast<std::size_t>(k)]];

    // M, and from its composite inertias the rate at which the child's reaction grows with each free q̈.
    model::mass_matrix(m, md, d.q, d.mass);
    for (Index k = 0; k < nf; ++k) {
      const int body = rmr.reaction_inertia_body(static_cast<int>(k));
      if (body < 0) {
        d.reaction_rate.col(k).setZero();
        continue;
      }
      const model::Vec6 w = md.dynamics.composite[static_cast<std::size_t>(body)] * md.dynamics.axis.col(free[static_cast<std::size_t>(k)]);
      d.reaction_rate.col(k) = w.tail<3>();
    }
    for (Index a = 0; a < nf; ++a)
      for (Index c = 0; c < nf; ++c) d.mass_free(a, c) = d.mass(free[static_cast<std::size_t>(a)], free[static_cast<std::size_t>(c)]);
    d.llt.compute(d.mass_free);
    if (d.llt.info() != Eigen::Success) throw RmrError("the mass matrix is not positive definite over the free coordinates at this pose");

    // q̈ = M_ff⁻¹ (τ_x x + τ_passive): A_acc and q̈_passive.
    out.A_acc = d.tau_per_x;
    d.llt.solveInPlace(out.A_acc);
    out.qddot_passive = d.tau_passive;
    d.llt.solveInPlace(out.qddot_passive);
    out.b = qddot - out.qddot_passive;
    acceleration_band(out.b, o.acceleration_band, out.acc_lower, out.acc_upper);

    // Force on the child: F_c(x) = F_c,rest + K (q̈_passive + A_acc x) − Σ_i pull_i (P_i + A_i a_i); on the parent F = −F_c.
    out.A_F.noalias() = -d.reaction_rate * out.A_acc;
    for (Index i = 0; i < nm; ++i) out.A_F.col(i) += d.arm_pull.col(i) * out.active_force[i];
    out.F0 = -child_force_at_rest;
    out.F0.noalias() -= d.reaction_rate * out.qddot_passive;
    out.F0.noalias() += d.arm_pull * out.passive_force;

    // The cone about the humeral-head → glenoid-centre axis of this pose.
    auto marker = [&](int k) {
      const model::Marker& mk = m.markers[static_cast<std::size_t>(k)];
      return model::Vec3(md.body_pose[static_cast<std::size_t>(mk.body)] * mk.location);
    };
    const model::Vec3 to_center = marker(rmr.marker_glenoid_center()) - marker(rmr.marker_humeral_head());
    out.axis = to_center.normalized();
    // A unit vector across the axis, from the ground axis it is least aligned with.
    Index least;
    out.axis.cwiseAbs().minCoeff(&least);
    const Eigen::Vector3d e1 = out.axis.cross(Eigen::Vector3d::Unit(least)).normalized();
    const Eigen::Vector3d e2 = out.axis.cross(e1);
    out.normal_plane.row(0) = e1.transpose();
    out.normal_plane.row(1) = e2.transpose();
    out.theta_max = rmr.theta_max();
    out.tan_theta_max = std::tan(out.theta_max);
    out.cone_C.noalias() = out.normal_plane * out.A_F;
    out.cone_d.noalias() = out.normal_plane * out.F0;
    out.cone_e.noalias() = out.A_F.transpose() * out.axis;
    out.cone_e *= out.tan_theta_max;
    out.cone_f = out.tan_theta_max * out.axis.dot(out.F0);

    // Bounds and weights.
    for (Index i = 0; i < nm; ++i) {
      const double a_min = rmr.muscles()[static_cast<std::size_t>(i)].minimum_activation;
      if (rate_bounds) {
        const ActivationBounds ab = activation_bounds(previous[i], dt, o.tau_act, o.tau_deact, a_min);
        out.lower[i] = ab.lower, out.upper[i] = ab.upper;
      } else {
        out.lower[i] = a_min, out.upper[i] = 1.0;
      }
      out.weights[i] = o.muscle_weight;
    }
    for (Index k = 0; k < nf; ++k) {
      const Reserve& r = rmr.reserves()[static_cast<std::size_t>(k)];
      out.lower[nm + k] = std::max(-o.reserve_bound, r.min_control);
      out.upper[nm + k] = std::min(o.reserve_bound, r.max_control);
      out.weights[nm + k] = o.reserve_weight;
    }
  } catch (const common::Error& e) {
    std::snprintf(msg, sizeof msg, "the dynamics failed at this state: %s", e.what());
    out.A_acc.setZero(), out.A_F.setZero(), out.cone_C.setZero(), out.cone_e.setZero();
    return refuse(out, FrameStatus::numerical_failure, msg);
  }

  if (!out.A_acc.allFinite() || !out.b.allFinite() || !out.A_F.allFinite() || !out.F0.allFinite() || !out.cone_C.allFinite() ||
      !out.cone_e.allFinite() || !std::isfinite(out.cone_f) || !out.passive_force.allFinite()) {
    out.A_acc.setZero(), out.b.setZero(), out.A_F.setZero(), out.F0.setZero(), out.cone_C.setZero(), out.cone_d.setZero(),
        out.cone_e.setZero(), out.cone_f = 0;
    return refuse(out, FrameStatus::numerical_failure, "the frame's dynamics gave a non-finite number (matrices zeroed)");
  }
  out.status = FrameStatus::ok;
  out.message.clear();
  return out.status;
}

}  // namespace cuffwatch::rmr
