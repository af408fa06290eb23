#include <doctest/doctest.h>

#include <Eigen/LU>
#include <cmath>

#include "telehaptic/falcon_kinematics.hpp"

using namespace telehaptic;

namespace {
const FalconKinematics kKinematics;

std::vector<Eigen::Vector3d> workspace_grid() {
  std::vector<Eigen::Vector3d> points;
  for (double x = -0.03; x <= 0.0301; x += 0.015)
    for (double y = -0.03; y <= 0.0301; y += 0.015)
      for (double z = 0.095; z <= 0.1551; z += 0.015) points.emplace_back(x, y, z);
  return points;
}
}  // namespace

TEST_CASE("falcon kinematics: the workspace centre reads about -516 ticks on every axis") {
  const InverseResult ik = kKinematics.inverse({0.0, 0.0, 0.11});
  REQUIRE(ik.reachable);
  for (int i = 0; i < 3; ++i) CHECK(kKinematics.theta_rad_to_ticks(ik.theta_rad[i]) == doctest::Approx(-516).epsilon(0.002));
}

TEST_CASE("falcon kinematics: encoder scale theta_deg = ticks * 0.0364347 + 35") {
  CHECK(kKinematics.ticks_to_theta_rad(0) == doctest::Approx(35.0 * M_PI / 180.0));
  CHECK(kKinematics.ticks_to_theta_rad(1000) == doctest::Approx((36.4347 + 35.0) * M_PI / 180.0));
  CHECK(kKinematics.theta_rad_to_ticks(kKinematics.ticks_to_theta_rad(-777)) == doctest::Approx(-777));
}

TEST_CASE("falcon kinematics: forward inverts inverse across the workspace box") {
  for (const auto& p : workspace_grid()) {
    const InverseResult ik = kKinematics.inverse(p);
    REQUIRE(ik.reachable);
    const ForwardResult fk = kKinematics.forward(ik.theta_rad, FalconKinematics::workspace_centre_m());
    REQUIRE(fk.converged);
    CHECK(fk.iterations <= 10);
    CHECK((fk.position_m - p).norm() < 1e-9);
  }
}

TEST_CASE("falcon kinematics: warm start converges in very few iterations") {
  const Eigen::Vector3d p(0.01, -0.005, 0.12);
  const Eigen::Vector3d near = p + Eigen::Vector3d(1e-4, -1e-4, 1e-4);
  const ForwardResult fk = kKinematics.forward(kKinematics.inverse(p).theta_rad, near);
  CHECK(fk.converged);
  CHECK(fk.iterations <= 3);
}

TEST_CASE("falcon kinematics: unreachable angles are reported, not invented") {
  const ForwardResult fk = kKinematics.forward({3.0, -3.0, 3.0}, FalconKinematics::workspace_centre_m(), 20);
  CHECK_FALSE(fk.converged);
  CHECK_FALSE(kKinematics.inverse({0.0, 0.0, 0.5}).reachable);
}

TEST_CASE("falcon kinematics: analytic dtheta/dX matches central finite differences of IK") {
  const double h = 1e-7;
  for (const auto& p : workspace_grid()) {
    const Eigen::Matrix3d analytic = kKinematics.inverse_jacobian(p);
    for (int axis = 0; axis < 3; ++axis) {
      Eigen::Vector3d dp = Eigen::Vector3d::Zero();
      dp[axis] = h;
      const Eigen::Vector3d numeric =
          (kKinematics.inverse(p + dp).theta_rad - kKinematics.inverse(p - dp).theta_rad) / (2 * h);
      for (int arm = 0; arm < 3; ++arm) {
        CHECK(analytic(arm, axis) == doctest::Approx(numeric[arm]).epsilon(1e-5).scale(1.0));
      }
    }
    // J = dX/dtheta is its inverse, and matches finite differences of forward kinematics.
    const Eigen::Matrix3d j = kKinematics.jacobian(p);
    CHECK((j * analytic - Eigen::Matrix3d::Identity()).norm() < 1e-9);
    const Eigen::Vector3d theta = kKinematics.inverse(p).theta_rad;
    for (int arm = 0; arm < 3; ++arm) {
      Eigen::Vector3d dt = Eigen::Vector3d::Zero();
      dt[arm] = 1e-6;
      const Eigen::Vector3d numeric =
          (kKinematics.forward(theta + dt, p).position_m - kKinematics.forward(theta - dt, p).position_m) / 2e-6;
      CHECK((j.col(arm) - numeric).norm() < 1e-6);
    }
  }
}

TEST_CASE("falcon kinematics: torque = J^T F does the same virtual work as the force") {
  const Eigen::Vector3d p(0.012, 0.008, 0.125);
  const Eigen::Vector3d force(1.0, -2.0, 3.0);
  const MotorCommand command = kKinematics.motor_commands(p, force);
  const Eigen::Vector3d dtheta(1e-6, -2e-6, 1.5e-6);
  const Eigen::Vector3d dx = kKinematics.forward(kKinematics.inverse(p).theta_rad + dtheta, p).position_m - p;
  CHECK(command.torque_nm.dot(dtheta) == doctest::Approx(force.dot(dx)).epsilon(1e-4));
  for (int i = 0; i < 3; ++i) {
    CHECK(command.counts[static_cast<std::size_t>(i)] == static_cast<std::int16_t>(std::lround(-10000.0 * command.torque_nm[i])));
  }
}

TEST_CASE("falcon kinematics: Cartesian force limit and int16 clamp") {
  const Eigen::Vector3d centre = FalconKinematics::workspace_centre_m();
  const MotorCommand limited = kKinematics.motor_commands(centre, {0.0, 0.0, 30.0});
  CHECK(limited.force_limited);
  CHECK(limited.force_applied_n.norm() == doctest::Approx(8.0));
  FalconMotorLimits hot;
  hot.counts_per_newton_metre = -1e6;  // absurd scale: every command saturates
  const FalconKinematics strong(FalconGeometry{}, hot);
  const MotorCommand clamped = strong.motor_commands(centre, {0.0, 0.0, 8.0});
  CHECK(clamped.counts_clamped);
  for (const auto c : clamped.counts) CHECK((c == 32767 || c == -32768));
  const MotorCommand nan = kKinematics.motor_commands(centre, {NAN, 0.0, 0.0});
  CHECK(nan.counts == std::array<std::int16_t, 3>{0, 0, 0});
}
