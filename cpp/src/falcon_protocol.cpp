#include "telehaptic/falcon_protocol.hpp"

namespace telehaptic::falcon {
namespace {

void put_word(Frame& frame, std::size_t first, std::int16_t value) noexcept {
  const auto bits = static_cast<std::uint16_t>(value);
  for (std::size_t nibble = 0; nibble < 4; ++nibble) {
    const auto low = static_cast<std::uint8_t>((bits >> (4U * nibble)) & 0xFU);
    frame[first + nibble] = static_cast<std::uint8_t>(low + kNibbleOffset);
  }
}

bool get_word(const Frame& frame, std::size_t first, std::int16_t& out) noexcept {
  std::uint16_t bits = 0;
  for (std::size_t nibble = 0; nibble < 4; ++nibble) {
    const std::uint8_t byte = frame[first + nibble];
    if (byte < kNibbleOffset || byte > kNibbleOffset + 0xF) return false;
    bits = static_cast<std::uint16_t>(bits | ((byte - kNibbleOffset) << (4U * nibble)));
  }
  out = static_cast<std::int16_t>(bits);
  return true;
}

}  // namespace

const char* frame_error_name(FrameError error) noexcept {
  switch (error) {
    case FrameError::kNone: return "none";
    case FrameError::kBadStart: return "frame does not start with '<' (0x3C)";
    case FrameError::kBadEnd: return "frame does not end with '>' (0x3E)";
    case FrameError::kBadNibble: return "encoder nibble byte outside 0x41..0x50";
    case FrameError::kBadStatus: return "status byte 13 outside 0x41..0xC0";
  }
  return "unknown";
}

Frame encode_host(const HostCommand& command) noexcept {
  Frame frame{};
  frame[0] = kFrameStart;
  for (std::size_t motor = 0; motor < 3; ++motor) {
    put_word(frame, 1 + 4 * motor, command.motor_counts[motor]);
  }
  const auto flags = static_cast<std::uint8_t>((command.leds & (kLedGreen | kLedBlue | kLedRed)) |
                                               (command.homing ? kHomingMode : 0U));
  frame[13] = static_cast<std::uint8_t>(flags + kNibbleOffset);
  frame[14] = kNibbleOffset;
  frame[15] = kFrameEnd;
  return frame;
}

Frame encode_device(const DeviceReport& report) noexcept {
  Frame frame{};
  frame[0] = kFrameStart;
  for (std::size_t axis = 0; axis < 3; ++axis) {
    put_word(frame, 1 + 4 * axis, report.encoder_ticks[axis]);
  }
  const auto status = static_cast<std::uint8_t>((report.buttons & 0x0FU) |
                                                ((report.homed_axes & 0x7U) << 4U));
  frame[13] = static_cast<std::uint8_t>(status + kNibbleOffset);
  frame[14] = kNibbleOffset;
  frame[15] = kFrameEnd;
  return frame;
}

FrameError decode_device(const Frame& frame, DeviceReport& out) noexcept {
  if (frame[0] != kFrameStart) return FrameError::kBadStart;
  if (frame[15] != kFrameEnd) return FrameError::kBadEnd;
  DeviceReport report;
  for (std::size_t axis = 0; axis < 3; ++axis) {
    if (!get_word(frame, 1 + 4 * axis, report.encoder_ticks[axis])) return FrameError::kBadNibble;
  }
  // 7 status bits at most: 0x41 + 0x7F = 0xC0.
  if (frame[13] < kNibbleOffset || frame[13] > kNibbleOffset + 0x7F) return FrameError::kBadStatus;
  const auto status = static_cast<std::uint8_t>(frame[13] - kNibbleOffset);
  report.buttons = static_cast<std::uint8_t>(status & 0x0FU);
  report.homed_axes = static_cast<std::uint8_t>((status >> 4U) & 0x7U);
  out = report;
  return FrameError::kNone;
}

FrameError decode_host(const Frame& frame, HostCommand& out) noexcept {
  if (frame[0] != kFrameStart) return FrameError::kBadStart;
  if (frame[15] != kFrameEnd) return FrameError::kBadEnd;
  HostCommand command;
  for (std::size_t motor = 0; motor < 3; ++motor) {
    if (!get_word(frame, 1 + 4 * motor, command.motor_counts[motor])) return FrameError::kBadNibble;
  }
  if (frame[13] < kNibbleOffset || frame[13] > kNibbleOffset + 0x0F) return FrameError::kBadStatus;
  const auto flags = static_cast<std::uint8_t>(frame[13] - kNibbleOffset);
  command.homing = (flags & kHomingMode) != 0;
  command.leds = static_cast<std::uint8_t>(flags & (kLedGreen | kLedBlue | kLedRed));
  out = command;
  return FrameError::kNone;
}

bool FrameParser::push(std::uint8_t byte, DeviceReport& out) noexcept {
  if (fill_ == 0 && byte != kFrameStart) {
    ++discarded_;
    return false;
  }
  buffer_[fill_++] = byte;
  if (fill_ < kFrameBytes) return false;
  DeviceReport report;
  const FrameError error = decode_device(buffer_, report);
  if (error == FrameError::kNone) {
    fill_ = 0;
    ++frames_;
    out = report;
    return true;
  }
  ++bad_frames_;
  last_error_ = error;
  // The '<' we started on was not a frame start: drop it and rescan the rest for the next '<'.
  resync_from(1);
  return false;
}

void FrameParser::resync_from(std::size_t offset) noexcept {
  std::size_t start = offset;
  while (start < fill_ && buffer_[start] != kFrameStart) ++start;
  discarded_ += start;
  std::size_t kept = 0;
  for (std::size_t i = start; i < fill_; ++i) buffer_[kept++] = buffer_[i];
  fill_ = kept;
}

}  // namespace telehaptic::falcon
