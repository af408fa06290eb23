// SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), written here so that the package builds with
// only a compiler (no OpenSSL). Used by the master/slave link (link.hpp) to authenticate packets.
//
// Everything is allocation-free, exception-free and noexcept: it runs inside the 1 kHz loop.
// HmacSha256Key precomputes the inner and outer padded-key states once (RFC 2104: H(K^opad,
// H(K^ipad, m))), so a per-packet MAC costs two compressions of the message plus two of the
// outer block, never the key schedule again.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace telehaptic {

constexpr std::size_t kSha256DigestBytes = 32;
constexpr std::size_t kSha256BlockBytes = 64;

using Sha256Digest = std::array<std::uint8_t, kSha256DigestBytes>;

// Streaming SHA-256. update() may be called any number of times; finish() pads (FIPS 180-4
// 5.1.1), writes the digest and leaves the object to be reset() before reuse.
class Sha256 {
 public:
  Sha256() noexcept { reset(); }
  void reset() noexcept;
  void update(const std::uint8_t* data, std::size_t size) noexcept;
  Sha256Digest finish() noexcept;

 private:
  friend class HmacSha256Key;
  void compress(const std::uint8_t* block) noexcept;

  std::array<std::uint32_t, 8> state_{};
  std::array<std::uint8_t, kSha256BlockBytes> buffer_{};
  std::size_t buffered_ = 0;
  std::uint64_t total_bytes_ = 0;
};

Sha256Digest sha256(const std::uint8_t* data, std::size_t size) noexcept;

// A shared HMAC key, prepared once. Keys longer than the 64-byte block are hashed first, as
// RFC 2104 requires; any length (including zero) is accepted.
class HmacSha256Key {
 public:
  HmacSha256Key() noexcept;  // the empty key
  HmacSha256Key(const std::uint8_t* key, std::size_t size) noexcept;

  // The full 32-byte tag of data.
  Sha256Digest mac(const std::uint8_t* data, std::size_t size) const noexcept;
  // The tag of two concatenated parts (header + payload without copying them together).
  Sha256Digest mac(const std::uint8_t* first, std::size_t first_size, const std::uint8_t* second,
                   std::size_t second_size) const noexcept;

 private:
  Sha256 inner_;  // state after absorbing K ^ ipad
  Sha256 outer_;  // state after absorbing K ^ opad
};

// Compares the first `size` bytes in time independent of where they differ (no early exit), so
// that a forger cannot learn a tag byte by byte from response timing.
bool constant_time_equal(const std::uint8_t* a, const std::uint8_t* b, std::size_t size) noexcept;

}  // namespace telehaptic
