"""The emulator, driven with hand-derived bytes from the reference (no driver client involved).

Replies are split with the driver's golden-tested decoder, but every byte the emulator is sent
is written out by hand here.
"""

from __future__ import annotations

import math
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st
from telehaptic.drivers.arcos import codec
from telehaptic.drivers.arcos.emulator import (
    CommandParser,
    Emulator,
    EmulatorTiming,
    decode_argument,
)

SYNC0 = bytes.fromhex("fa fb 03 00 00 00")
SYNC1 = bytes.fromhex("fa fb 03 01 00 01")
SYNC2 = bytes.fromhex("fa fb 03 02 00 02")
OPEN_1 = bytes.fromhex("fa fb 06 01 3b 01 00 02 3b")  # body 01 3b 01 00: 013b+0100=023b
ENABLE_1 = bytes.fromhex("fa fb 06 04 3b 01 00 05 3b")  # 043b+0100=053b
VEL_300 = bytes.fromhex("fa fb 06 0b 3b 2c 01 37 3c")  # 300=0x012c: 0b3b+2c01=373c
PULSE = bytes.fromhex("fa fb 03 00 00 00")
CLOSE = bytes.fromhex("fa fb 03 02 00 02")
ARM_INFO = bytes.fromhex("fa fb 03 46 00 46")  # body 46 -> 0x0046


class RawLink:
    """A pyserial port on the emulator's pty, with the golden-tested decoder for replies."""

    def __init__(self, path: str, baud: int = 9600) -> None:
        self.port = serial.Serial(path, baud, timeout=0)
        self.decoder = codec.PacketDecoder()
        self.backlog: list[codec.RawPacket] = []

    def send(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def packets_until(self, predicate, timeout_s: float = 3.0) -> codec.RawPacket:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            while self.backlog:
                packet = self.backlog.pop(0)
                if predicate(packet):
                    return packet
            self.backlog += self.decoder.feed(self.port.read(4096))
            time.sleep(0.005)
        raise AssertionError("expected packet did not arrive")

    def quiet_for(self, seconds: float) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if self.decoder.feed(self.port.read(4096)):
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        self.port.close()


@pytest.fixture
def emulator():
    emu = Emulator(timing=EmulatorTiming(sip_period_s=0.05, watchdog_s=0.6), pace_output=False)
    yield emu
    emu.close()


def open_robot(link: RawLink) -> None:
    for request, echo_id in ((SYNC0, 0), (SYNC1, 1), (SYNC2, 2)):
        link.send(request)
        link.packets_until(lambda p, e=echo_id: p.packet_id == e)
    link.send(OPEN_1)
    link.packets_until(lambda p: codec.is_sip_id(p.packet_id))


def test_sync_echoes_and_names_the_robot(emulator):
    link = RawLink(emulator.serve_pty())
    try:
        link.send(b"\x00garbage\xfa\x17" + SYNC0)  # leading garbage is ignored, like firmware
        echo = link.packets_until(lambda p: True)
        assert (echo.packet_id, echo.data) == (0, b"")
        link.send(SYNC1)
        assert link.packets_until(lambda p: True).packet_id == 1
        link.send(SYNC2)
        reply = link.packets_until(lambda p: True)
        assert reply.packet_id == 2
        assert reply.data.split(b"\x00")[:3] == [b"Emulated", b"Pioneer", b"p3at-sh"]
        assert link.quiet_for(0.2), "no SIPs before OPEN"
        link.send(OPEN_1)
        sip = codec.parse_sip(link.packets_until(lambda p: codec.is_sip_id(p.packet_id)))
        assert sip.battery_decivolts == 130
        assert not sip.flags & 0x01  # motors not enabled yet
    finally:
        link.close()


def test_bad_checksum_command_is_ignored(emulator):
    link = RawLink(emulator.serve_pty())
    try:
        link.send(bytes.fromhex("fa fb 03 00 00 01"))  # SYNC0 with a wrong checksum
        assert link.quiet_for(0.3)
        assert emulator.counters.bad_checksums == 1
        link.send(SYNC0)
        assert link.packets_until(lambda p: True).packet_id == 0
    finally:
        link.close()


def test_velocity_command_moves_the_robot_and_close_stops_it(emulator):
    link = RawLink(emulator.serve_pty())
    try:
        open_robot(link)
        link.send(ENABLE_1 + VEL_300)
        sip = None
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            link.send(PULSE)
            sip = codec.parse_sip(link.packets_until(lambda p: codec.is_sip_id(p.packet_id)))
            if sip.left_velocity_units == 300:
                break
        assert sip is not None and sip.moving
        assert sip.left_velocity_units == sip.right_velocity_units == 300
        x, y, theta = emulator.true_pose()
        assert x > 0.05 and abs(y) < 1e-6 and theta == 0.0
        link.send(CLOSE)
        deadline = time.monotonic() + 3.0
        while emulator.is_moving() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not emulator.is_moving() and not emulator.is_open
    finally:
        link.close()


def test_watchdog_halts_after_silence_and_resumes_on_commands(emulator):
    link = RawLink(emulator.serve_pty())
    try:
        open_robot(link)
        link.send(ENABLE_1 + VEL_300)
        deadline = time.monotonic() + 5.0
        while not emulator.watchdog_tripped and time.monotonic() < deadline:
            time.sleep(0.02)  # silence: no command at all
        assert emulator.watchdog_tripped and emulator.counters.watchdog_trips == 1
        while emulator.is_moving() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not emulator.is_moving()
        link.send(PULSE)  # commands are back: the firmware resumes the last motion
        while not emulator.is_moving() and time.monotonic() < deadline:
            link.send(PULSE)
            time.sleep(0.05)
        assert emulator.is_moving() and not emulator.watchdog_tripped
    finally:
        link.send(CLOSE)
        link.close()


def test_arm_info_without_an_arm_says_no_arm():
    emu = Emulator(arm=False, pace_output=False, timing=EmulatorTiming(sip_period_s=0.05))
    link = RawLink(emu.serve_pty())
    try:
        open_robot(link)
        link.send(ARM_INFO)
        info = link.packets_until(lambda p: p.packet_id == 0xA1)
        assert info.data == b"No arm\x00"
    finally:
        link.close()
        emu.close()


def test_wrong_line_rate_is_garbage_to_the_robot():
    emu = Emulator(serial_baud=38400, pace_output=False)
    path = emu.serve_pty()
    link = RawLink(path, baud=9600)
    try:
        link.send(SYNC0)
        assert link.quiet_for(0.3)
        assert emu.counters.line_errors >= 1
        link.port.baudrate = 38400
        link.send(SYNC0)
        assert link.packets_until(lambda p: True).packet_id == 0
    finally:
        link.close()
        emu.close()


def test_tcp_serves_the_same_protocol():
    import socket

    emu = Emulator(pace_output=False)
    url = emu.serve_tcp()
    host, port = url.removeprefix("tcp://").split(":")
    sock = socket.create_connection((host, int(port)), timeout=3.0)
    try:
        sock.sendall(SYNC0)
        decoder = codec.PacketDecoder()
        packets: list[codec.RawPacket] = []
        while not packets:
            packets = decoder.feed(sock.recv(4096))
        assert packets[0].packet_id == 0
    finally:
        sock.close()
        emu.close()


def test_emulator_argument_decoding_from_the_reference():
    assert decode_argument(bytes.fromhex("3b 2c 01")) == 300
    assert decode_argument(bytes.fromhex("1b 2c 01")) == -300
    assert decode_argument(bytes.fromhex("2b 02 61 62 00")) == "ab"
    assert decode_argument(b"") is None


def test_vel2_negative_word_is_rebuilt_into_wheel_bytes():
    emu = Emulator(pace_output=False, timing=EmulatorTiming(sip_period_s=0.05))
    link = RawLink(emu.serve_pty())
    try:
        open_robot(link)
        # VEL2 left -2, right 3 (x Vel2Divisor 20 = -40, +60 mm/s): word 0xfe03 = -509,
        # sent as 0x1b + 509 (0x01fd); body 20 1b fd 01: 201b+fd01=1d1c
        link.send(ENABLE_1 + bytes.fromhex("fa fb 06 20 1b fd 01 1d 1c"))
        wheels = None
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and wheels != (-40, 60):
            link.send(PULSE)
            sip = codec.parse_sip(link.packets_until(lambda p: codec.is_sip_id(p.packet_id)))
            wheels = (sip.left_velocity_units, sip.right_velocity_units)
        assert wheels == (-40, 60)
        link.send(CLOSE)
    finally:
        link.close()
        emu.close()


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(min_value=1, max_value=40))
def test_emulator_parser_fuzz_keeps_real_commands(garbage, chunk):
    parser = CommandParser()
    stream = garbage + VEL_300 + garbage + ENABLE_1
    found = []
    for i in range(0, len(stream), chunk):
        found += parser.push(stream[i : i + chunk])
    assert (11, bytes.fromhex("3b 2c 01")) in found
    assert (4, bytes.fromhex("3b 01 00")) in found


def test_odometry_heading_in_sip_matches_truth_after_turning(emulator):
    link = RawLink(emulator.serve_pty())
    try:
        open_robot(link)
        # ENABLE 1, RVEL 45 deg/s: body 15 3b 2d 00: 153b+2d00=423b
        link.send(ENABLE_1 + bytes.fromhex("fa fb 06 15 3b 2d 00 42 3b"))
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            link.send(PULSE)
            time.sleep(0.05)
        link.send(bytes.fromhex("fa fb 03 1d 00 1d"))  # STOP
        while emulator.is_moving():
            link.send(PULSE)
            time.sleep(0.05)
        link.backlog.clear()
        time.sleep(0.15)
        link.decoder.feed(link.port.read(65536))
        sip = codec.parse_sip(link.packets_until(lambda p: codec.is_sip_id(p.packet_id)))
        theta_sip = (sip.theta_units * 2 * math.pi / 4096 + math.pi) % (2 * math.pi) - math.pi
        assert emulator.true_pose()[2] > 0.3
        assert abs(theta_sip - emulator.true_pose()[2]) < 0.01
    finally:
        link.close()
