// The Novint Falcon nVent firmware frame: 16 bytes each way, one frame in flight.
//
//   byte 0       '<' (0x3C)
//   bytes 1-4    motor 1 command (host->Falcon) / encoder 1 (Falcon->host)
//   bytes 5-8    motor 2 / encoder 2
//   bytes 9-12   motor 3 / encoder 3
//                each a signed 16-bit value as four nibbles, least significant first, + 0x41
//   byte 13      host: LED bits | homing bit, + 0x41;  Falcon: value - 0x41 holds
//                bits 0-3 grip buttons, bits 4-6 axis 1/2/3 homed
//   byte 14      0x41 (host) / unused (Falcon)
//   byte 15      '>' (0x3E)
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace telehaptic::falcon {

constexpr std::size_t kFrameBytes = 16;
constexpr std::uint8_t kFrameStart = 0x3C;  // '<'
constexpr std::uint8_t kFrameEnd = 0x3E;    // '>'
constexpr std::uint8_t kNibbleOffset = 0x41;

// Host -> Falcon byte 13.
constexpr std::uint8_t kHomingMode = 0x01;
constexpr std::uint8_t kLedGreen = 0x02;
constexpr std::uint8_t kLedBlue = 0x04;
constexpr std::uint8_t kLedRed = 0x08;

// Falcon -> host byte 13 (after - 0x41).
constexpr std::uint8_t kButtonPlus = 0x1;     // far right
constexpr std::uint8_t kButtonForward = 0x2;
constexpr std::uint8_t kButtonCentre = 0x4;
constexpr std::uint8_t kButtonMinus = 0x8;    // far left
constexpr std::uint8_t kHomedAll = 0x70;      // axis 1/2/3 homed bits 0x10, 0x20, 0x40

// Firmware loader (before the nVent image runs).
constexpr std::array<std::uint8_t, 3> kLoaderHello = {0x0A, 0x43, 0x0D};
constexpr std::array<std::uint8_t, 4> kLoaderHelloReply = {0x0A, 0x44, 0x2C, 0x0D};
constexpr std::uint8_t kLoaderStart = 0x41;
constexpr std::size_t kFirmwareBytes = 8492;
constexpr std::size_t kFirmwareBlockBytes = 62;

using Frame = std::array<std::uint8_t, kFrameBytes>;

struct HostCommand {
  std::array<std::int16_t, 3> motor_counts = {0, 0, 0};
  std::uint8_t leds = 0;  // kLedGreen | kLedBlue | kLedRed
  bool homing = false;
};

struct DeviceReport {
  std::array<std::int16_t, 3> encoder_ticks = {0, 0, 0};
  std::uint8_t buttons = 0;      // low nibble
  std::uint8_t homed_axes = 0;   // bits 0-2: axis 1/2/3 homed
  bool all_homed() const noexcept { return homed_axes == 0x7; }
};

Frame encode_host(const HostCommand& command) noexcept;
Frame encode_device(const DeviceReport& report) noexcept;  // what a Falcon sends (tests, tools)

enum class FrameError {
  kNone,
  kBadStart,        // byte 0 is not '<'
  kBadEnd,          // byte 15 is not '>'
  kBadNibble,       // a nibble byte outside 0x41..0x50
  kBadStatus,       // byte 13 outside 0x41..0xC0
};
const char* frame_error_name(FrameError error) noexcept;

// Decode a complete device frame; on error `out` is untouched.
FrameError decode_device(const Frame& frame, DeviceReport& out) noexcept;
FrameError decode_host(const Frame& frame, HostCommand& out) noexcept;

// Byte-stream reassembly with resynchronisation: feed whatever the port returned; complete,
// valid frames come out; garbage is skipped byte by byte until a '<' that starts a valid frame.
// Keeps the partial tail for the next feed. Fixed storage, never allocates.
class FrameParser {
 public:
  // Consumes all of `data`; for each complete valid frame calls `on_frame(const DeviceReport&)`.
  template <typename OnFrame>
  void feed(const std::uint8_t* data, std::size_t size, OnFrame&& on_frame) noexcept {
    for (std::size_t i = 0; i < size; ++i) {
      DeviceReport report;
      if (push(data[i], report)) on_frame(report);
    }
  }
  // One byte; true when it completed a valid frame (written to `out`).
  bool push(std::uint8_t byte, DeviceReport& out) noexcept;

  std::uint64_t frames() const noexcept { return frames_; }
  std::uint64_t bytes_discarded() const noexcept { return discarded_; }
  std::uint64_t bad_frames() const noexcept { return bad_frames_; }
  FrameError last_error() const noexcept { return last_error_; }
  std::size_t pending() const noexcept { return fill_; }
  void reset() noexcept { fill_ = 0; }

 private:
  void resync_from(std::size_t offset) noexcept;
  Frame buffer_{};
  std::size_t fill_ = 0;
  std::uint64_t frames_ = 0;
  std::uint64_t discarded_ = 0;
  std::uint64_t bad_frames_ = 0;
  FrameError last_error_ = FrameError::kNone;
};

}  // namespace telehaptic::falcon
