#include "telehaptic/grasp_master_link.hpp"

#include <algorithm>
#include <cmath>

namespace telehaptic {

GraspMasterLink::GraspMasterLink(const GraspMasterLinkConfig& config)
    : config_(config), endpoint_([&config] {
        link::LinkEndpointConfig endpoint = config.endpoint;
        endpoint.role = link::LinkRole::kMaster;
        return endpoint;
      }()) {}

void GraspMasterLink::on_sensed(const FalconTickState& state, FalconLoop& loop) noexcept {
  (void)state;
  const int accepted = endpoint_.poll();
  const std::int64_t now_ns = link::link_clock_ns();
  state_.link_ok = endpoint_.link_ok(now_ns);
  if (accepted > 0) {
    const link::SlaveFeedback& feedback = endpoint_.latest_feedback();
    state_.has_feedback = true;
    state_.feedback = feedback;
    state_.feedback_accepted += static_cast<std::uint64_t>(accepted);
    // Eq. 7 arrives averaged; the grasp law reads it this tick.
    loop.grasp_mailbox().post(feedback.feedback_force_n, monotonic_now_ns());
    if (feedback.k_p > 0.0 && std::isfinite(feedback.k_p)) {
      const double k_p = std::clamp(feedback.k_p, config_.k_p_min, config_.k_p_max);
      if (k_p != state_.applied_k_p) {
        loop.set_k_p(k_p, k_p * config_.spread_gain_ratio);
        state_.applied_k_p = k_p;
      }
    }
  }
}

void GraspMasterLink::on_rendered(const FalconTickState& state, FalconLoop& loop) noexcept {
  (void)loop;
  link::MasterCommand command;
  // FalconTickState::selection uses the same bit order (F1, F2, F3, spread) as the link.
  command.selected = static_cast<std::uint8_t>(state.selection & link::motor::kAll);
  const bool dead_man_held =
      config_.dead_man_button == 0 || (state.buttons & config_.dead_man_button) != 0;
  command.master_flags = static_cast<std::uint8_t>(
      (state.homed ? link::master_flag::kHomed : 0) |
      (dead_man_held ? link::master_flag::kDeadMan : 0) |
      (state_.link_ok ? link::master_flag::kLinkOk : 0));
  for (std::size_t i = 0; i < 4; ++i) {
    command.target_rad[i] = state.increments[i];
    command.raw_increment_m[i] = state.raw_increments_m[i];
  }
  command.k_p = state.k_p;
  command.spread_k_p = state.spread_k_p;
  if (endpoint_.send_command(command) == link::SendResult::kSent) {
    ++state_.commands_sent;
  } else {
    ++state_.send_failures;
  }
  published_.store(state_);
}

}  // namespace telehaptic
