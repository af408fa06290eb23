// SHA-256 per FIPS 180-4 (sections 4.1.2, 4.2.2, 5.1.1, 5.3.3, 6.2) and HMAC per RFC 2104.
#include "telehaptic/hmac_sha256.hpp"

#include <algorithm>
#include <cstring>

namespace telehaptic {
namespace {

// FIPS 180-4 4.2.2: the first 32 bits of the fractional parts of the cube roots of the first
// 64 primes (generated with exact integer roots, checked by the FIPS/RFC test vectors).
constexpr std::array<std::uint32_t, 64> kRoundConstants = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
    0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
    0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
    0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
    0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
    0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
    0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
    0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
    0xc67178f2,
};

// FIPS 180-4 5.3.3: the first 32 bits of the fractional parts of the square roots of the
// first 8 primes.
constexpr std::array<std::uint32_t, 8> kInitialHash = {0x6a09e667, 0xbb67ae85, 0x3c6ef372,
                                                       0xa54ff53a, 0x510e527f, 0x9b05688c,
                                                       0x1f83d9ab, 0x5be0cd19};

constexpr std::uint8_t kInnerPad = 0x36;  // RFC 2104 ipad
constexpr std::uint8_t kOuterPad = 0x5c;  // RFC 2104 opad

inline std::uint32_t rotr(std::uint32_t x, unsigned n) noexcept {
  return (x >> n) | (x << (32U - n));
}
inline std::uint32_t load_be32(const std::uint8_t* p) noexcept {
  return (static_cast<std::uint32_t>(p[0]) << 24) | (static_cast<std::uint32_t>(p[1]) << 16) |
         (static_cast<std::uint32_t>(p[2]) << 8) | static_cast<std::uint32_t>(p[3]);
}
inline void store_be32(std::uint32_t v, std::uint8_t* p) noexcept {
  p[0] = static_cast<std::uint8_t>(v >> 24);
  p[1] = static_cast<std::uint8_t>(v >> 16);
  p[2] = static_cast<std::uint8_t>(v >> 8);
  p[3] = static_cast<std::uint8_t>(v);
}

}  // namespace

void Sha256::reset() noexcept {
  state_ = kInitialHash;
  buffered_ = 0;
  total_bytes_ = 0;
}

namespace {

// One round of FIPS 180-4 6.2.2 step 3 with the working variables renamed instead of shifted:
// the caller rotates the argument order, so only d and h are written.
inline void sha256_round(std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t& d,
                         std::uint32_t e, std::uint32_t f, std::uint32_t g, std::uint32_t& h,
                         std::uint32_t k_plus_w) noexcept {
  const std::uint32_t t1 = h + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) +
                           k_plus_w;
  const std::uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
  d += t1;
  h = t1 + t2;
}

}  // namespace

void Sha256::compress(const std::uint8_t* block) noexcept {
  // The message schedule (6.2.2 step 1) kept as a 16-word ring: W[t] for t >= 16 overwrites
  // W[t - 16], the only word it no longer needs.
  std::array<std::uint32_t, 16> w{};
  for (std::size_t t = 0; t < 16; ++t) w[t] = load_be32(block + 4 * t);
  std::uint32_t a = state_[0], b = state_[1], c = state_[2], d = state_[3];
  std::uint32_t e = state_[4], f = state_[5], g = state_[6], h = state_[7];
  auto schedule = [&w](std::size_t t) noexcept {
    if (t >= 16) {
      const std::uint32_t w15 = w[(t - 15) & 15];
      const std::uint32_t w2 = w[(t - 2) & 15];
      const std::uint32_t s0 = rotr(w15, 7) ^ rotr(w15, 18) ^ (w15 >> 3);
      const std::uint32_t s1 = rotr(w2, 17) ^ rotr(w2, 19) ^ (w2 >> 10);
      w[t & 15] += s0 + w[(t - 7) & 15] + s1;
    }
    return kRoundConstants[t] + w[t & 15];
  };
  for (std::size_t t = 0; t < 64; t += 8) {
    sha256_round(a, b, c, d, e, f, g, h, schedule(t));
    sha256_round(h, a, b, c, d, e, f, g, schedule(t + 1));
    sha256_round(g, h, a, b, c, d, e, f, schedule(t + 2));
    sha256_round(f, g, h, a, b, c, d, e, schedule(t + 3));
    sha256_round(e, f, g, h, a, b, c, d, schedule(t + 4));
    sha256_round(d, e, f, g, h, a, b, c, schedule(t + 5));
    sha256_round(c, d, e, f, g, h, a, b, schedule(t + 6));
    sha256_round(b, c, d, e, f, g, h, a, schedule(t + 7));
  }
  state_[0] += a;
  state_[1] += b;
  state_[2] += c;
  state_[3] += d;
  state_[4] += e;
  state_[5] += f;
  state_[6] += g;
  state_[7] += h;
}

void Sha256::update(const std::uint8_t* data, std::size_t size) noexcept {
  if (size == 0) return;
  total_bytes_ += size;
  if (buffered_ > 0) {
    const std::size_t take = std::min(size, kSha256BlockBytes - buffered_);
    std::memcpy(buffer_.data() + buffered_, data, take);
    buffered_ += take;
    data += take;
    size -= take;
    if (buffered_ < kSha256BlockBytes) return;
    compress(buffer_.data());
    buffered_ = 0;
  }
  while (size >= kSha256BlockBytes) {
    compress(data);
    data += kSha256BlockBytes;
    size -= kSha256BlockBytes;
  }
  if (size > 0) {
    std::memcpy(buffer_.data(), data, size);
    buffered_ = size;
  }
}

Sha256Digest Sha256::finish() noexcept {
  // FIPS 180-4 5.1.1: a 1 bit, zeros to 56 mod 64 bytes, then the message length in bits as a
  // 64-bit big-endian integer.
  const std::uint64_t total_bits = total_bytes_ * 8U;
  buffer_[buffered_++] = 0x80;
  if (buffered_ > kSha256BlockBytes - 8) {
    std::memset(buffer_.data() + buffered_, 0, kSha256BlockBytes - buffered_);
    compress(buffer_.data());
    buffered_ = 0;
  }
  std::memset(buffer_.data() + buffered_, 0, kSha256BlockBytes - 8 - buffered_);
  for (std::size_t i = 0; i < 8; ++i) {
    buffer_[kSha256BlockBytes - 1 - i] = static_cast<std::uint8_t>(total_bits >> (8 * i));
  }
  compress(buffer_.data());
  Sha256Digest digest{};
  for (std::size_t i = 0; i < 8; ++i) store_be32(state_[i], digest.data() + 4 * i);
  buffered_ = 0;
  return digest;
}

Sha256Digest sha256(const std::uint8_t* data, std::size_t size) noexcept {
  Sha256 hash;
  hash.update(data, size);
  return hash.finish();
}

HmacSha256Key::HmacSha256Key() noexcept : HmacSha256Key(nullptr, 0) {}

HmacSha256Key::HmacSha256Key(const std::uint8_t* key, std::size_t size) noexcept {
  // RFC 2104 section 2: K longer than B is replaced by H(K); then K is zero-padded to B bytes.
  std::array<std::uint8_t, kSha256BlockBytes> block{};
  if (size > kSha256BlockBytes) {
    const Sha256Digest hashed = sha256(key, size);
    std::memcpy(block.data(), hashed.data(), hashed.size());
  } else if (size > 0) {
    std::memcpy(block.data(), key, size);
  }
  std::array<std::uint8_t, kSha256BlockBytes> padded{};
  for (std::size_t i = 0; i < kSha256BlockBytes; ++i) {
    padded[i] = static_cast<std::uint8_t>(block[i] ^ kInnerPad);
  }
  inner_.update(padded.data(), padded.size());
  for (std::size_t i = 0; i < kSha256BlockBytes; ++i) {
    padded[i] = static_cast<std::uint8_t>(block[i] ^ kOuterPad);
  }
  outer_.update(padded.data(), padded.size());
}

Sha256Digest HmacSha256Key::mac(const std::uint8_t* data, std::size_t size) const noexcept {
  return mac(data, size, nullptr, 0);
}

Sha256Digest HmacSha256Key::mac(const std::uint8_t* first, std::size_t first_size,
                                const std::uint8_t* second, std::size_t second_size) const noexcept {
  Sha256 inner = inner_;  // copies of the precomputed padded-key states: no key schedule here
  inner.update(first, first_size);
  inner.update(second, second_size);
  const Sha256Digest inner_digest = inner.finish();
  Sha256 outer = outer_;
  outer.update(inner_digest.data(), inner_digest.size());
  return outer.finish();
}

bool constant_time_equal(const std::uint8_t* a, const std::uint8_t* b, std::size_t size) noexcept {
  std::uint8_t difference = 0;
  for (std::size_t i = 0; i < size; ++i) difference = static_cast<std::uint8_t>(difference | (a[i] ^ b[i]));
  return difference == 0;
}

}  // namespace telehaptic
