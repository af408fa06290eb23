#include <doctest/doctest.h>

#include <cmath>

#include "telehaptic/force_law.hpp"

using namespace telehaptic;

TEST_CASE("force law: zero, spring-damper and wall") {
  ForceLawInput in;
  in.position_m = {0.01, 0.0, 0.12};
  in.velocity_m_s = {0.1, 0.0, 0.0};
  ForceLawConfig c;
  CHECK(evaluate(c, in).force_n.isZero());
  c.kind = ForceLawKind::kSpringDamper;
  c.anchor_m = {0.0, 0.0, 0.11};
  c.stiffness_n_per_m = 200.0;
  c.damping_n_s_per_m = 5.0;
  const Eigen::Vector3d f = evaluate(c, in).force_n;
  CHECK(f.x() == doctest::Approx(200.0 * -0.01 - 5.0 * 0.1));
  CHECK(f.z() == doctest::Approx(200.0 * -0.01));
  c.kind = ForceLawKind::kPlanarWall;
  c.wall_point_m = {0.0, 0.0, 0.13};
  c.wall_normal = {0.0, 0.0, 2.0};  // normalised by the law
  c.damping_n_s_per_m = 0.0;
  CHECK(evaluate(c, in).force_n.z() == doctest::Approx(200.0 * 0.01));  // 1 cm inside
  in.position_m.z() = 0.14;
  CHECK(evaluate(c, in).force_n.isZero());  // outside: nothing
}

TEST_CASE("force law: grasp feedback is eq. 7 along z and drops out when stale") {
  GraspForceMailbox mailbox;
  mailbox.post_fingers({1.0, 2.0, 6.0}, 1'000'000);
  ForceLawConfig c;
  c.kind = ForceLawKind::kGraspFeedback;
  c.grasp_gain = 0.5;
  ForceLawInput in;
  in.now_ns = 1'000'000 + 10'000'000;  // 10 ms later, within the 50 ms timeout
  in.grasp = mailbox.latest();
  const ForceLawOutput out = evaluate(c, in);
  CHECK(out.force_n.z() == doctest::Approx(0.5 * 3.0));
  CHECK(out.force_n.x() == 0.0);
  CHECK_FALSE(out.grasp_stale);
  in.now_ns = 1'000'000 + 60'000'000;
  const ForceLawOutput stale = evaluate(c, in);
  CHECK(stale.grasp_stale);
  CHECK(stale.force_n.isZero());
  mailbox.post(NAN, 2'000'000);
  in.grasp = mailbox.latest();
  CHECK(evaluate(c, in).grasp_stale);  // garbage is not a sample
}

TEST_CASE("force law: validation names the field") {
  ForceLawConfig c;
  c.stiffness_n_per_m = 5000.0;
  CHECK(std::string(validate(c)).find("stiffness_n_per_m") != std::string::npos);
  c = ForceLawConfig{};
  c.wall_normal = {0.0, 0.0, 0.0};
  CHECK(std::string(validate(c)).find("wall_normal") != std::string::npos);
  c = ForceLawConfig{};
  CHECK(validate(c) == nullptr);
}

TEST_CASE("safety envelope: magnitude clamp and slew limit") {
  SafetyEnvelope envelope(SafetyEnvelopeConfig{4.0, 1000.0});
  Eigen::Vector3d f = envelope.apply({0.0, 0.0, 10.0}, 0.001);
  CHECK(f.z() == doctest::Approx(1.0));  // 1000 N/s * 1 ms
  CHECK(envelope.limited());
  for (int i = 0; i < 10; ++i) f = envelope.apply({0.0, 0.0, 10.0}, 0.001);
  CHECK(f.norm() == doctest::Approx(4.0));
  f = envelope.apply({NAN, 0.0, 0.0}, 0.001);
  CHECK(f.z() == doctest::Approx(3.0));  // ramps down, never jumps
}
