// Unit tests for telehaptic/hmac_sha256.hpp: the FIPS 180-4 examples (via the NIST/RFC 6234
// published digests) and all seven RFC 4231 HMAC-SHA256 test cases. The Python side
// (tests/grasp/test_link_hmac.py) compares against hashlib/hmac on random inputs.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "telehaptic/hmac_sha256.hpp"

namespace {

using Bytes = std::vector<std::uint8_t>;

Bytes bytes_of(const std::string& text) { return Bytes(text.begin(), text.end()); }

std::string hex(const std::uint8_t* data, std::size_t size) {
  std::string out;
  char pair[3];
  for (std::size_t i = 0; i < size; ++i) {
    std::snprintf(pair, sizeof pair, "%02x", data[i]);
    out += pair;
  }
  return out;
}

std::string sha256_hex(const Bytes& message) {
  const auto digest = telehaptic::sha256(message.data(), message.size());
  return hex(digest.data(), digest.size());
}

std::string hmac_hex(const Bytes& key, const Bytes& data) {
  const telehaptic::HmacSha256Key prepared(key.data(), key.size());
  const auto tag = prepared.mac(data.data(), data.size());
  return hex(tag.data(), tag.size());
}

}  // namespace

TEST_CASE("SHA-256 one-block, empty and two-block messages (FIPS 180-4 examples)") {
  CHECK(sha256_hex(bytes_of("abc")) ==
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  CHECK(sha256_hex({}) == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  // 56 bytes: the padding no longer fits in the first block, so a second block is needed.
  CHECK(sha256_hex(bytes_of("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq")) ==
        "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST_CASE("SHA-256 of one million 'a' fed in uneven pieces equals the one-shot digest") {
  const Bytes million(1000000, 'a');
  telehaptic::Sha256 streaming;
  std::size_t offset = 0;
  std::size_t piece = 1;
  while (offset < million.size()) {
    const std::size_t take = std::min(piece, million.size() - offset);
    streaming.update(million.data() + offset, take);
    offset += take;
    piece = piece * 3 % 197 + 1;  // 1..197 bytes: crosses block boundaries at every phase
  }
  const auto digest = streaming.finish();
  CHECK(hex(digest.data(), digest.size()) ==
        "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  CHECK(sha256_hex(million) == hex(digest.data(), digest.size()));
}

TEST_CASE("SHA-256 padding boundary lengths 55, 56, 63, 64, 65 differ and are stable") {
  // A hash that ignored the last byte or mis-padded would collide for neighbouring lengths.
  std::vector<std::string> digests;
  for (std::size_t length : {55U, 56U, 63U, 64U, 65U}) {
    digests.push_back(sha256_hex(Bytes(length, 0x61)));
  }
  for (std::size_t i = 0; i < digests.size(); ++i) {
    for (std::size_t j = i + 1; j < digests.size(); ++j) CHECK(digests[i] != digests[j]);
  }
  CHECK(digests[3] == "ffe054fe7ae0cb6dc65c3af9b61d5209f439851db43d0ba5997337df154668eb");
}

TEST_CASE("HMAC-SHA256 RFC 4231 test cases 1-4, 6, 7") {
  CHECK(hmac_hex(Bytes(20, 0x0b), bytes_of("Hi There")) ==
        "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7");
  CHECK(hmac_hex(bytes_of("Jefe"), bytes_of("what do ya want for nothing?")) ==
        "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  CHECK(hmac_hex(Bytes(20, 0xaa), Bytes(50, 0xdd)) ==
        "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe");
  Bytes key4;
  for (std::uint8_t b = 1; b <= 25; ++b) key4.push_back(b);
  CHECK(hmac_hex(key4, Bytes(50, 0xcd)) ==
        "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b");
  // Keys longer than the 64-byte block are hashed first.
  CHECK(hmac_hex(Bytes(131, 0xaa),
                 bytes_of("Test Using Larger Than Block-Size Key - Hash Key First")) ==
        "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
  CHECK(hmac_hex(Bytes(131, 0xaa),
                 bytes_of("This is a test using a larger than block-size key and a larger than "
                          "block-size data. The key needs to be hashed before being used by the "
                          "HMAC algorithm.")) ==
        "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2");
}

TEST_CASE("HMAC-SHA256 RFC 4231 test case 5: truncation to 128 bits") {
  const std::string full = hmac_hex(Bytes(20, 0x0c), bytes_of("Test With Truncation"));
  CHECK(full.substr(0, 32) == "a3b6167473100ee06e0c796c2955552b");
}

TEST_CASE("HMAC of two parts equals HMAC of their concatenation; keys matter") {
  const Bytes key = bytes_of("shared lab key");
  const Bytes first = bytes_of("header bytes ");
  const Bytes second = bytes_of("and the payload");
  Bytes joined = first;
  joined.insert(joined.end(), second.begin(), second.end());
  const telehaptic::HmacSha256Key prepared(key.data(), key.size());
  const auto split = prepared.mac(first.data(), first.size(), second.data(), second.size());
  const auto whole = prepared.mac(joined.data(), joined.size());
  CHECK(hex(split.data(), split.size()) == hex(whole.data(), whole.size()));
  const Bytes other_key = bytes_of("shared lab kez");
  CHECK(hmac_hex(other_key, joined) != hex(whole.data(), whole.size()));
  // The same prepared key gives the same tag again (mac() does not consume its state).
  const auto again = prepared.mac(joined.data(), joined.size());
  CHECK(hex(again.data(), again.size()) == hex(whole.data(), whole.size()));
}

TEST_CASE("constant_time_equal") {
  const std::uint8_t a[4] = {1, 2, 3, 4};
  const std::uint8_t b[4] = {1, 2, 3, 5};
  CHECK(telehaptic::constant_time_equal(a, a, 4));
  CHECK_FALSE(telehaptic::constant_time_equal(a, b, 4));
  CHECK(telehaptic::constant_time_equal(a, b, 3));
}
