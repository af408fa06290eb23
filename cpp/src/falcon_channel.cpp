#include "telehaptic/falcon_channel.hpp"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <system_error>

namespace telehaptic {

FdFalconChannel::FdFalconChannel(int fd) {
  fd_ = ::fcntl(fd, F_DUPFD_CLOEXEC, 0);
  if (fd_ < 0) throw std::system_error(errno, std::generic_category(), "FdFalconChannel: dup");
  // Non-blocking: the loop must never sit in write() or read() past its deadline.
  const int flags = ::fcntl(fd_, F_GETFL);
  if (flags >= 0) ::fcntl(fd_, F_SETFL, flags | O_NONBLOCK);
}

FdFalconChannel::~FdFalconChannel() {
  if (fd_ >= 0) ::close(fd_);
}

bool FdFalconChannel::send(const falcon::Frame& frame) noexcept {
  const ssize_t written = ::write(fd_, frame.data(), frame.size());
  return written == static_cast<ssize_t>(frame.size());
}

long FdFalconChannel::receive(std::uint8_t* buffer, std::size_t capacity,
                              std::int64_t timeout_ns) noexcept {
  const ssize_t got = ::read(fd_, buffer, capacity);
  if (got > 0) return static_cast<long>(got);
  if (got == 0) return -1;  // end of file: the device went away
  if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return -1;
  if (timeout_ns <= 0) return 0;
  pollfd pfd{fd_, POLLIN, 0};
  timespec timeout{static_cast<time_t>(timeout_ns / 1'000'000'000),
                   static_cast<long>(timeout_ns % 1'000'000'000)};
  const int ready = ::ppoll(&pfd, 1, &timeout, nullptr);
  if (ready <= 0) return 0;
  if ((pfd.revents & (POLLERR | POLLNVAL)) != 0) return -1;
  const ssize_t again = ::read(fd_, buffer, capacity);
  if (again > 0) return static_cast<long>(again);
  if (again == 0 || (pfd.revents & POLLHUP) != 0) return -1;
  return 0;
}

}  // namespace telehaptic
