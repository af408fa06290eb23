"""The emulated Falcon tested from the reference alone: bytes built by hand here, not with the
driver's codec, so that the emulator and the driver cannot share a bug unnoticed."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telehaptic.core import SimFalcon

HELLO = bytes([0x0A, 0x43, 0x0D])
HELLO_REPLY = bytes([0x0A, 0x44, 0x2C, 0x0D])


def host_frame(m1: int, m2: int, m3: int, flags: int) -> bytes:
    """Reference layout: '<', 3 x 4 nibbles LS first + 0x41, flags + 0x41, 0x41, '>'."""
    out = bytearray(b"<")
    for value in (m1, m2, m3):
        word = value & 0xFFFF
        out += bytes(((word >> (4 * k)) & 0xF) + 0x41 for k in range(4))
    out += bytes([flags + 0x41, 0x41]) + b">"
    return bytes(out)


def parse_reply(frame: bytes) -> tuple[tuple[int, int, int], int, int]:
    assert len(frame) == 16 and frame[0] == 0x3C and frame[15] == 0x3E
    ticks = []
    for axis in range(3):
        word = sum((frame[1 + 4 * axis + k] - 0x41) << (4 * k) for k in range(4))
        ticks.append(word - 0x10000 if word & 0x8000 else word)
    status = frame[13] - 0x41
    return (ticks[0], ticks[1], ticks[2]), status & 0x0F, (status >> 4) & 0x7


def load(sim: SimFalcon, image: bytes) -> bytes:
    sim.receive(HELLO)
    assert sim.take_output() == HELLO_REPLY
    sim.receive(b"\x41")
    assert sim.take_output() == b"\x41"
    sim.receive(image)
    return sim.take_output()


def test_hand_built_frame_matches_the_reference_example() -> None:
    # Independent check of our helper against the hand derivation in test_falcon_protocol.py.
    assert host_frame(1, -1, 0x1234, 0x03) == b"<BAAAPPPPEDCBDA>"


def test_warm_emulator_answers_every_frame_homed_at_the_centre() -> None:
    sim = SimFalcon()
    sim.receive(host_frame(0, 0, 0, 0x02))
    ticks, buttons, homed = parse_reply(sim.take_output())
    assert homed == 0x7 and buttons == 0
    assert all(abs(t + 516) <= 1 for t in ticks)
    assert sim.state()["leds"] == 0x02


def test_cold_emulator_is_silent_until_its_firmware_is_loaded() -> None:
    sim = SimFalcon(cold_start=True)
    sim.receive(host_frame(0, 0, 0, 0x08))
    assert sim.take_output() == b""
    image = bytes(i % 251 for i in range(8492))
    assert load(sim, image) == image
    state = sim.state()
    assert state["mode"] == "running"
    assert state["firmware_checksum"] == sum(image) & 0xFFFFFFFF
    sim.receive(host_frame(0, 0, 0, 0x09))
    ticks, _, homed = parse_reply(sim.take_output())
    assert homed == 0 and ticks == (0, 0, 0)  # counts from power-up until homed


def test_flaky_loader_ignores_hellos_and_corrupts_one_echo() -> None:
    sim = SimFalcon(cold_start=True, ignore_hellos=2, corrupt_echo_at=100)
    sim.receive(HELLO)
    sim.receive(HELLO)
    assert sim.take_output() == b""
    sim.receive(HELLO)
    assert sim.take_output() == HELLO_REPLY
    sim.receive(b"\x41")
    sim.take_output()
    image = bytes(8492)
    echo = sim.take_output() if sim.receive(image) is None else b""
    assert len(echo) == 8492 and echo[100] == 0xFF and echo[:100] == image[:100]


def test_motor_counts_become_a_force_at_the_grip() -> None:
    sim = SimFalcon(hand_attached=False)
    # A push on all three motors at the centre, by symmetry, is a force along z.
    for _ in range(5):
        sim.receive(host_frame(-2000, -2000, -2000, 0x02))
        sim.take_output()
    state = sim.state()
    fx, fy, fz = state["motor_force_n"]
    assert abs(fx) < 1e-6 and abs(fy) < 1e-6 and abs(fz) > 0.5
    assert state["motor_counts"] == (-2000, -2000, -2000)


def test_buttons_from_the_hand_script_reach_the_wire() -> None:
    sim = SimFalcon()
    sim.set_hand((0.0, 0.0, 0.11), buttons=0x4)
    sim.receive(host_frame(0, 0, 0, 0))
    _, buttons, _ = parse_reply(sim.take_output())
    assert buttons == 0x4


def test_homing_needs_the_homing_bit_and_the_pull_out() -> None:
    sim = SimFalcon(cold_start=True)
    load(sim, bytes(8492))
    sim.script_homing_motion(1.0)
    for _ in range(1500):  # without the homing bit nothing homes
        sim.receive(host_frame(0, 0, 0, 0x08))
    sim.take_output()
    assert sim.state()["homed_axes"] == 0
    sim.script_homing_motion(1.0)
    for _ in range(1500):
        sim.receive(host_frame(0, 0, 0, 0x09))
    out = sim.take_output()
    ticks, _, homed = parse_reply(out[-16:])
    assert homed == 0x7
    assert all(abs(t + 516) <= 3 for t in ticks)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_a_good_frame_after_any_garbage_is_answered(data: bytes) -> None:
    # Whatever partial frame the garbage leaves, the next good frame's '<' survives the
    # resynchronisation (a frame's byte 15 can only be our '>' if it starts at our '<').
    sim = SimFalcon()
    sim.receive(data)
    before = sim.state()["frames_received"]
    sim.receive(host_frame(123, -456, 789, 0x02))
    replies = sim.take_output()
    assert len(replies) >= 16
    _, _, homed = parse_reply(replies[-16:])
    assert homed == 0x7
    state = sim.state()
    assert state["frames_received"] >= before + 1
    assert state["motor_counts"] == (123, -456, 789)


def test_bad_options_are_named() -> None:
    with pytest.raises(ValueError, match="unknown option 'colder'"):
        SimFalcon(colder=True)
    with pytest.raises(ValueError, match="start_position_m"):
        SimFalcon(start_position_m=(0.0, 0.0, 0.5))
    with pytest.raises(ValueError, match="keyframe 0"):
        SimFalcon().set_hand_script([(0.0, (0.0, 0.0, 0.6), 0)])
