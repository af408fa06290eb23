// The master end of the grasp teleoperation link, inside the 1 kHz Falcon loop (issue 8).
//
// A FalconTickHook that owns the master's LinkEndpoint and runs on the loop thread:
//  * after sensing: drain the socket; a fresh slave feedback posts its averaged grasp force
//    (eq. 7) into the loop's grasp mailbox, where the grasp-feedback law reads it this same
//    tick, and applies the slave's k_p (eq. 4) to the eq. 5 mapping. Without fresh feedback the
//    mailbox ages past the law's grasp timeout and the law renders zero force: link loss zeroes
//    the force by construction, and it comes back when packets do.
//  * after rendering: send the command (selected channels, the eq. 5 increments scaled and raw,
//    the gains, homed / dead-man / link-ok flags).
// Nothing here allocates, locks or throws; the endpoint is built before the loop starts.
#pragma once

#include <atomic>
#include <cstdint>

#include "telehaptic/falcon_loop.hpp"
#include "telehaptic/link.hpp"
#include "telehaptic/seqlock.hpp"

namespace telehaptic {

struct GraspMasterLinkConfig {
  link::LinkEndpointConfig endpoint{};
  // The slave's k_p is applied to F1-F3; the spread gain is this factor times it.
  double spread_gain_ratio = 1.0;
  // Gains outside this range from the slave are clamped (a corrupt or hostile peer cannot
  // make the fingers race).
  double k_p_min = 0.0;
  double k_p_max = 1.0e3;
  // Bit of the debounced Falcon buttons that is the dead-man switch; 0 = none configured
  // (then the dead-man flag is always set).
  std::uint8_t dead_man_button = 0;
};

// What Python reads of the master link, published by the loop thread each tick.
struct GraspMasterLinkState {
  bool link_ok = false;
  bool has_feedback = false;
  std::uint64_t feedback_accepted = 0;
  std::uint64_t commands_sent = 0;
  std::uint64_t send_failures = 0;
  double applied_k_p = 0.0;
  link::SlaveFeedback feedback{};
};

class GraspMasterLink final : public FalconTickHook {
 public:
  explicit GraspMasterLink(const GraspMasterLinkConfig& config);

  void on_sensed(const FalconTickState& state, FalconLoop& loop) noexcept override;
  void on_rendered(const FalconTickState& state, FalconLoop& loop) noexcept override;

  // Any thread.
  GraspMasterLinkState state() const noexcept { return published_.load(); }
  link::LinkStats stats() const noexcept { return endpoint_.stats(); }
  void reset_stats() noexcept { endpoint_.reset_stats(); }
  std::uint16_t local_port() const noexcept { return endpoint_.local_port(); }
  // Not real-time: only while the loop is stopped.
  void set_peer(const std::string& host, std::uint16_t port) { endpoint_.set_peer(host, port); }

 private:
  const GraspMasterLinkConfig config_;
  link::LinkEndpoint endpoint_;
  // Loop-thread state.
  GraspMasterLinkState state_{};
  Seqlock<GraspMasterLinkState> published_;
};

}  // namespace telehaptic
