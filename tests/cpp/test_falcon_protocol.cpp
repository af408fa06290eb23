#include <doctest/doctest.h>

#include <string>

#include "telehaptic/falcon_protocol.hpp"

using namespace telehaptic::falcon;

namespace {
Frame frame_of(const std::string& s) {
  Frame f{};
  for (std::size_t i = 0; i < f.size(); ++i) f[i] = static_cast<std::uint8_t>(s.at(i));
  return f;
}
}  // namespace

TEST_CASE("falcon protocol: host frame golden bytes") {
  // motor 1 = 1 = 0x0001 -> nibbles 1,0,0,0 + 0x41 -> "BAAA"
  // motor 2 = -1 = 0xFFFF -> F,F,F,F -> "PPPP"
  // motor 3 = 0x1234 -> 4,3,2,1 -> "EDCB"
  // byte 13 = green 0x02 | homing 0x01 = 0x03 + 0x41 = 0x44 'D'; byte 14 0x41 'A'
  HostCommand c;
  c.motor_counts = {1, -1, 0x1234};
  c.leds = kLedGreen;
  c.homing = true;
  CHECK(encode_host(c) == frame_of("<BAAAPPPPEDCBDA>"));
  HostCommand back;
  REQUIRE(decode_host(frame_of("<BAAAPPPPEDCBDA>"), back) == FrameError::kNone);
  CHECK(back.motor_counts == c.motor_counts);
  CHECK(back.homing);
  CHECK(back.leds == kLedGreen);
}

TEST_CASE("falcon protocol: device frame golden bytes") {
  // encoder 1 = -516 = 0xFDFC -> C,F,D,F -> "MPNP"; encoder 2 = 0 -> "AAAA";
  // encoder 3 = 32767 = 0x7FFF -> F,F,F,7 -> "PPPH";
  // byte 13 = centre button 0x4 | all homed 0x70 = 0x74 + 0x41 = 0xB5
  const std::string golden = std::string("<MPNPAAAAPPPH") + '\xB5' + "A>";
  DeviceReport r;
  REQUIRE(decode_device(frame_of(golden), r) == FrameError::kNone);
  CHECK(r.encoder_ticks == std::array<std::int16_t, 3>{-516, 0, 32767});
  CHECK(r.buttons == kButtonCentre);
  CHECK(r.homed_axes == 0x7);
  CHECK(r.all_homed());
  CHECK(encode_device(r) == frame_of(golden));
}

TEST_CASE("falcon protocol: bad frames are named") {
  DeviceReport r;
  CHECK(decode_device(frame_of("XAAAAAAAAAAAAAA>"), r) == FrameError::kBadStart);
  CHECK(decode_device(frame_of("<AAAAAAAAAAAAAAX"), r) == FrameError::kBadEnd);
  CHECK(decode_device(frame_of("<AAAZAAAAAAAAAA>"), r) == FrameError::kBadNibble);
  CHECK(decode_device(frame_of("<AAAAAAAAAAAA@A>"), r) == FrameError::kBadStatus);
}

TEST_CASE("falcon protocol: parser resynchronises and keeps the partial tail") {
  const Frame good = encode_device(DeviceReport{{-516, -516, -516}, 0x1, 0x7});
  std::string stream = "garbage<<>>";
  stream += std::string("<AAA");  // a truncated frame
  stream.append(good.begin(), good.end());
  stream.append(good.begin(), good.begin() + 7);  // half of the next frame
  FrameParser parser;
  int seen = 0;
  parser.feed(reinterpret_cast<const std::uint8_t*>(stream.data()), stream.size(),
              [&](const DeviceReport& report) {
                CHECK(report.encoder_ticks[0] == -516);
                CHECK(report.buttons == 1);
                ++seen;
              });
  CHECK(seen == 1);
  CHECK(parser.pending() == 7);
  CHECK(parser.bad_frames() >= 1);
  parser.feed(good.data() + 7, good.size() - 7, [&](const DeviceReport&) { ++seen; });
  CHECK(seen == 2);
  CHECK(parser.pending() == 0);
}
