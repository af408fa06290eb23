// How the Falcon loop reaches its device: a file descriptor (the ftdi_sio tty, or a pty served
// by the emulator) or an in-process emulator. One frame in flight; never allocates.
#pragma once

#include <cstddef>
#include <cstdint>

#include "telehaptic/falcon_protocol.hpp"

namespace telehaptic {

class FalconChannel {
 public:
  virtual ~FalconChannel() = default;
  // Sends one host frame; false if the OS would not take it all.
  virtual bool send(const falcon::Frame& frame) noexcept = 0;
  // Returns the bytes available, waiting up to `timeout_ns` for the first one (0: no wait).
  // A negative return means the device is gone (hang-up, I/O error).
  virtual long receive(std::uint8_t* buffer, std::size_t capacity, std::int64_t timeout_ns) noexcept = 0;
};

// A serial tty (or pty slave). The descriptor is duplicated, so the caller may close its own.
class FdFalconChannel final : public FalconChannel {
 public:
  explicit FdFalconChannel(int fd);  // throws std::system_error if dup() fails
  ~FdFalconChannel() override;
  FdFalconChannel(const FdFalconChannel&) = delete;
  FdFalconChannel& operator=(const FdFalconChannel&) = delete;
  bool send(const falcon::Frame& frame) noexcept override;
  long receive(std::uint8_t* buffer, std::size_t capacity, std::int64_t timeout_ns) noexcept override;

 private:
  int fd_ = -1;
};

}  // namespace telehaptic
