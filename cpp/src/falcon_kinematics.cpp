#include "telehaptic/falcon_kinematics.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

namespace telehaptic {
namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDegToRad = kPi / 180.0;
}  // namespace

struct FalconKinematics::ArmTerms {
  double pu = 0, pv = 0, pw = 0;
  double cos3 = 0, sin3 = 0;  // passive parallelogram angle theta3
  double lever = 0;           // L = b sin(theta3) + d + e
  double k = 0;               // K(P)
  double a_coef = 0, b_coef = 0;  // g = K - A cos(theta) - B sin(theta)
};

FalconKinematics::FalconKinematics(const FalconGeometry& geometry, const FalconMotorLimits& limits)
    : geometry_(geometry), limits_(limits) {
  for (int i = 0; i < 3; ++i) {
    const double c = std::cos(geometry_.phi_rad[static_cast<std::size_t>(i)]);
    const double s = std::sin(geometry_.phi_rad[static_cast<std::size_t>(i)]);
    rotation_[static_cast<std::size_t>(i)] << c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0;
  }
}

double FalconKinematics::ticks_to_theta_rad(double ticks) const noexcept {
  return (ticks * geometry_.degrees_per_tick + geometry_.theta_offset_deg) * kDegToRad;
}

double FalconKinematics::theta_rad_to_ticks(double theta_rad) const noexcept {
  return (theta_rad / kDegToRad - geometry_.theta_offset_deg) / geometry_.degrees_per_tick;
}

Eigen::Vector3d FalconKinematics::encoders_to_theta_rad(
    const std::array<std::int16_t, 3>& ticks) const noexcept {
  return {ticks_to_theta_rad(ticks[0]), ticks_to_theta_rad(ticks[1]),
          ticks_to_theta_rad(ticks[2])};
}

bool FalconKinematics::arm_terms(int arm, const Eigen::Vector3d& position_m,
                                 ArmTerms& out) const noexcept {
  const FalconGeometry& g = geometry_;
  const Eigen::Vector3d p =
      rotation_[static_cast<std::size_t>(arm)] * position_m + Eigen::Vector3d(-g.r, -g.s, 0.0);
  out.pu = p.x();
  out.pv = p.y();
  out.pw = p.z();
  out.cos3 = (out.pv + g.f) / g.b;
  if (!(std::abs(out.cos3) < 1.0)) return false;
  out.sin3 = std::sqrt(1.0 - out.cos3 * out.cos3);
  out.lever = g.b * out.sin3 + g.d + g.e;
  out.k = out.pu * out.pu + out.pw * out.pw + 2.0 * g.c * out.pu + g.a * g.a + g.c * g.c -
          out.lever * out.lever;
  out.a_coef = 2.0 * g.a * (out.pu + g.c);
  out.b_coef = 2.0 * g.a * out.pw;
  return true;
}

InverseResult FalconKinematics::inverse(const Eigen::Vector3d& position_m) const noexcept {
  InverseResult result;
  result.reachable = true;
  for (int arm = 0; arm < 3; ++arm) {
    ArmTerms t;
    if (!arm_terms(arm, position_m, t)) {
      result.reachable = false;
      continue;
    }
    // A cos(theta) + B sin(theta) = K  =>  theta = atan2(B, A) - acos(K / |(A, B)|); the minus
    // branch is the elbow-out assembly of the real device (it gives ~16 deg at the centre).
    const double rho = std::hypot(t.a_coef, t.b_coef);
    const double ratio = rho > 0.0 ? t.k / rho : std::numeric_limits<double>::infinity();
    if (!(std::abs(ratio) <= 1.0)) {
      result.reachable = false;
      continue;
    }
    result.theta_rad[arm] = std::atan2(t.b_coef, t.a_coef) - std::acos(ratio);
  }
  return result;
}

Eigen::Matrix3d FalconKinematics::inverse_jacobian(const Eigen::Vector3d& position_m) const noexcept {
  Eigen::Matrix3d dtheta_dx = Eigen::Matrix3d::Zero();
  const InverseResult ik = inverse(position_m);
  const FalconGeometry& g = geometry_;
  for (int arm = 0; arm < 3; ++arm) {
    ArmTerms t;
    if (!arm_terms(arm, position_m, t)) continue;
    const double theta = ik.theta_rad[arm];
    const double ct = std::cos(theta);
    const double st = std::sin(theta);
    // dg/dP in the arm frame, then dP/dX = R(phi).
    const Eigen::RowVector3d dg_dp(2.0 * t.pu + 2.0 * g.c - 2.0 * g.a * ct,
                                   2.0 * t.lever * t.cos3 / t.sin3,
                                   2.0 * t.pw - 2.0 * g.a * st);
    const Eigen::RowVector3d dg_dx = dg_dp * rotation_[static_cast<std::size_t>(arm)];
    const double dg_dtheta = t.a_coef * st - t.b_coef * ct;
    dtheta_dx.row(arm) = -dg_dx / dg_dtheta;
  }
  return dtheta_dx;
}

Eigen::Matrix3d FalconKinematics::jacobian(const Eigen::Vector3d& position_m) const noexcept {
  return inverse_jacobian(position_m).inverse();
}

ForwardResult FalconKinematics::forward(const Eigen::Vector3d& theta_rad,
                                        const Eigen::Vector3d& guess_m, int max_iterations,
                                        double tolerance_rad) const noexcept {
  ForwardResult result;
  Eigen::Vector3d x = guess_m.allFinite() ? guess_m : workspace_centre_m();
  for (int iteration = 0; iteration <= max_iterations; ++iteration) {
    const InverseResult ik = inverse(x);
    if (!ik.reachable) {
      // Pull back toward the centre and keep trying: a bad guess, not necessarily a bad theta.
      x = 0.5 * (x + workspace_centre_m());
      result.iterations = iteration;
      continue;
    }
    const Eigen::Vector3d error = ik.theta_rad - theta_rad;
    result.residual_rad = error.cwiseAbs().maxCoeff();
    result.iterations = iteration;
    if (result.residual_rad <= tolerance_rad) {
      result.converged = true;
      break;
    }
    if (iteration == max_iterations) break;
    const Eigen::Matrix3d dtheta_dx = inverse_jacobian(x);
    Eigen::Vector3d step = dtheta_dx.partialPivLu().solve(error);
    if (!step.allFinite()) break;
    // Damp steps longer than 2 cm: Newton far from the solution can leave the workspace.
    const double length = step.norm();
    if (length > 0.02) step *= 0.02 / length;
    x -= step;
  }
  result.position_m = x;
  return result;
}

MotorCommand FalconKinematics::motor_commands(const Eigen::Vector3d& position_m,
                                              const Eigen::Vector3d& force_n) const noexcept {
  MotorCommand out;
  Eigen::Vector3d force = force_n.allFinite() ? force_n : Eigen::Vector3d::Zero();
  const double magnitude = force.norm();
  if (magnitude > limits_.max_force_n) {
    force *= limits_.max_force_n / magnitude;
    out.force_limited = true;
  }
  out.force_applied_n = force;
  // Virtual work: tau . dtheta = F . dX with dX = J dtheta, so tau = J^T F.
  out.torque_nm = jacobian(position_m).transpose() * force;
  if (!out.torque_nm.allFinite()) {  // singular pose: push nothing rather than something wild
    out.torque_nm.setZero();
    out.force_applied_n.setZero();
  }
  for (int i = 0; i < 3; ++i) {
    const double counts = std::round(limits_.counts_per_newton_metre * out.torque_nm[i]);
    const double clamped = std::clamp(counts, -32768.0, 32767.0);
    if (clamped != counts) out.counts_clamped = true;
    out.counts[static_cast<std::size_t>(i)] = static_cast<std::int16_t>(clamped);
  }
  return out;
}

Eigen::Vector3d FalconKinematics::counts_to_torque_nm(
    const std::array<std::int16_t, 3>& counts) const noexcept {
  return Eigen::Vector3d(counts[0], counts[1], counts[2]) / limits_.counts_per_newton_metre;
}

}  // namespace telehaptic
