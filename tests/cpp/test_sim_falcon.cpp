#include <doctest/doctest.h>

#include <vector>

#include "telehaptic/falcon_protocol.hpp"
#include "telehaptic/sim_falcon.hpp"

using namespace telehaptic;

namespace {
std::vector<std::uint8_t> drain(SimFalcon& sim) {
  std::vector<std::uint8_t> out(65536);
  out.resize(sim.take_output(out.data(), out.size()));
  return out;
}
}  // namespace

TEST_CASE("sim falcon: cold start loader dialogue, image echo, then nVent frames") {
  SimFalconConfig config;
  config.cold_start = true;
  SimFalcon sim(config);
  const falcon::Frame probe = falcon::encode_host(falcon::HostCommand{});
  sim.receive(probe.data(), probe.size(), 0);
  CHECK(drain(sim).empty());  // no firmware: no answer
  const std::uint8_t hello[] = {0x0A, 0x43, 0x0D};
  sim.receive(hello, 3, 1000);
  CHECK(drain(sim) == std::vector<std::uint8_t>{0x0A, 0x44, 0x2C, 0x0D});
  const std::uint8_t start = 0x41;
  sim.receive(&start, 1, 2000);
  CHECK(drain(sim) == std::vector<std::uint8_t>{0x41});
  std::vector<std::uint8_t> image(falcon::kFirmwareBytes);
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = static_cast<std::uint8_t>(i * 7);
  sim.receive(image.data(), image.size(), 3000);
  CHECK(drain(sim) == image);
  const SimFalconState state = sim.state();
  CHECK(state.mode == SimFalconMode::kRunning);
  CHECK(state.homed_axes == 0);
  sim.receive(probe.data(), probe.size(), 4000);
  const auto reply = drain(sim);
  REQUIRE(reply.size() == 16);
  falcon::Frame frame{};
  std::copy(reply.begin(), reply.end(), frame.begin());
  falcon::DeviceReport report;
  REQUIRE(falcon::decode_device(frame, report) == falcon::FrameError::kNone);
  CHECK(report.homed_axes == 0);
  CHECK(report.encoder_ticks == std::array<std::int16_t, 3>{0, 0, 0});  // counts from power-up
}

TEST_CASE("sim falcon: warm start answers at once, homed, near -516 ticks") {
  SimFalcon sim;
  falcon::HostCommand c;
  c.leds = falcon::kLedGreen;
  const falcon::Frame f = falcon::encode_host(c);
  sim.receive(f.data(), f.size(), 0);
  const auto reply = drain(sim);
  REQUIRE(reply.size() == 16);
  falcon::Frame frame{};
  std::copy(reply.begin(), reply.end(), frame.begin());
  falcon::DeviceReport report;
  REQUIRE(falcon::decode_device(frame, report) == falcon::FrameError::kNone);
  CHECK(report.all_homed());
  for (const auto t : report.encoder_ticks) CHECK(std::abs(t + 516) <= 1);
  CHECK(sim.state().leds == falcon::kLedGreen);
}

TEST_CASE("sim falcon: garbage between frames is skipped, every good frame answered") {
  SimFalcon sim;
  const falcon::Frame f = falcon::encode_host(falcon::HostCommand{{100, -100, 5}, 0, false});
  std::vector<std::uint8_t> stream = {'x', '<', 'Z', 0xFF};
  stream.insert(stream.end(), f.begin(), f.end());
  stream.push_back('>');
  stream.insert(stream.end(), f.begin(), f.end());
  sim.receive(stream.data(), stream.size(), 0);
  CHECK(drain(sim).size() == 32);
  CHECK(sim.state().frames_received == 2);
  CHECK(sim.state().motor_counts == std::array<std::int16_t, 3>{100, -100, 5});
}

TEST_CASE("sim falcon: homing by pulling the grip out while the homing bit is set") {
  SimFalconConfig config;
  config.cold_start = false;
  SimFalcon sim(config);
  sim.power_cycle();
  // A warm emulator is homed; make a cold one that has its firmware, by loading it.
  SimFalconConfig cold;
  cold.cold_start = true;
  SimFalcon c(cold);
  const std::uint8_t hello[] = {0x0A, 0x43, 0x0D, 0x41};
  c.receive(hello, 4, 0);
  std::vector<std::uint8_t> image(falcon::kFirmwareBytes, 0x55);
  c.receive(image.data(), image.size(), 1);
  drain(c);
  c.script_homing_motion(1.0);
  falcon::HostCommand homing;
  homing.homing = true;
  homing.leds = falcon::kLedRed;
  const falcon::Frame f = falcon::encode_host(homing);
  for (int i = 0; i < 1500; ++i) c.receive(f.data(), f.size(), 2);
  CHECK(c.state().homed_axes == 0x7);
  for (const auto t : c.state().encoder_ticks) CHECK(std::abs(t + 516) <= 3);  // back at the centre
}
