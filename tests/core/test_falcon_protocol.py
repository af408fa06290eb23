"""The nVent frame codec against golden bytes derived by hand from the reference, and the
stream parser under fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telehaptic.core import (
    FalconFrameParser,
    decode_falcon_device_frame,
    decode_falcon_host_frame,
    encode_falcon_device_frame,
    encode_falcon_host_frame,
)

# Host -> Falcon. motor 1 = 1 = 0x0001 -> nibbles (LS first) 1,0,0,0, each + 0x41 -> "BAAA";
# motor 2 = -1 = 0xFFFF -> "PPPP"; motor 3 = 0x1234 -> 4,3,2,1 -> "EDCB";
# byte 13 = green 0x02 | homing 0x01 = 0x03, + 0x41 = 0x44 "D"; byte 14 = 0x41 "A".
HOST_GOLDEN = b"<BAAAPPPPEDCBDA>"
# Zero torque, red LED (0x08 + 0x41 = 0x49 "I"), homing bit: 0x09 + 0x41 = 0x4A "J".
HOST_ZERO_RED_HOMING = b"<AAAAAAAAAAAAJA>"
# Falcon -> host. encoder 1 = -516 = 0xFDFC -> C,F,D,F -> "MPNP"; encoder 2 = 0 -> "AAAA";
# encoder 3 = 32767 = 0x7FFF -> F,F,F,7 -> "PPPH";
# byte 13 = centre button 0x4 | homed 0x10|0x20|0x40 = 0x74, + 0x41 = 0xB5.
DEVICE_GOLDEN = b"<MPNPAAAAPPPH\xb5A>"
# Not homed, buttons plus (0x1) and minus (0x8) = 0x09 + 0x41 = 0x4A "J"; encoders -1, 1, -32768
# (0x8000 -> 0,0,0,8 -> "AAAI").
DEVICE_BUTTONS = b"<PPPPBAAAAAAIJA>"


def test_host_frame_golden_bytes() -> None:
    assert encode_falcon_host_frame([1, -1, 0x1234], leds=0x02, homing=True) == HOST_GOLDEN
    assert encode_falcon_host_frame([0, 0, 0], leds=0x08, homing=True) == HOST_ZERO_RED_HOMING
    assert decode_falcon_host_frame(HOST_GOLDEN) == {
        "motor_counts": (1, -1, 0x1234), "leds": 0x02, "homing": True,
    }


def test_device_frame_golden_bytes() -> None:
    report = decode_falcon_device_frame(DEVICE_GOLDEN)
    assert report == {
        "encoder_ticks": (-516, 0, 32767), "buttons": 0x4, "homed_axes": 0x7, "all_homed": True,
    }
    assert encode_falcon_device_frame([-516, 0, 32767], 0x4, 0x7) == DEVICE_GOLDEN
    other = decode_falcon_device_frame(DEVICE_BUTTONS)
    assert other["encoder_ticks"] == (-1, 1, -32768)
    assert other["buttons"] == 0x9 and other["homed_axes"] == 0


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (b"xMPNPAAAAPPPH\xb5A>", "start with '<'"),
        (b"<MPNPAAAAPPPH\xb5A)", "end with '>'"),
        (b"<MPNPAAAZPPPH\xb5A>", "nibble"),
        (b"<MPNPAAAAPPPH\x30A>", "status byte"),
        (b"<MPNP>", "16 bytes"),
    ],
)
def test_bad_frames_are_named(frame: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        decode_falcon_device_frame(frame)


def test_encoder_refuses_out_of_range_values() -> None:
    with pytest.raises(ValueError, match="int16"):
        encode_falcon_host_frame([40000, 0, 0])
    with pytest.raises(ValueError, match="leds"):
        encode_falcon_host_frame([0, 0, 0], leds=0x01)


def test_parser_resynchronises_and_keeps_the_tail() -> None:
    parser = FalconFrameParser()
    stream = b"\x00junk<<>" + DEVICE_GOLDEN[:9] + DEVICE_GOLDEN + DEVICE_BUTTONS[:5]
    reports = parser.feed(stream)
    assert [r["encoder_ticks"] for r in reports] == [(-516, 0, 32767)]
    assert parser.pending == 5
    assert parser.bad_frames >= 1
    assert parser.feed(DEVICE_BUTTONS[5:])[0]["buttons"] == 0x9
    assert parser.pending == 0


ticks = st.integers(-32768, 32767)
device_frames = st.builds(
    lambda a, b, c, buttons, homed: encode_falcon_device_frame([a, b, c], buttons, homed),
    ticks, ticks, ticks, st.integers(0, 15), st.integers(0, 7),
)
garbage = st.binary(max_size=40).map(lambda b: b.replace(b"<", b""))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(garbage, device_frames), max_size=8), st.integers(1, 17))
def test_fuzz_every_frame_survives_garbage_and_any_chunking(pieces, chunk: int) -> None:
    stream = b"".join(g + f for g, f in pieces)
    parser = FalconFrameParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(stream[i : i + chunk])
    assert [r["encoder_ticks"] for r in got] == [
        decode_falcon_device_frame(f)["encoder_ticks"] for _, f in pieces
    ]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_arbitrary_bytes_never_crash_and_yield_only_valid_frames(data: bytes) -> None:
    parser = FalconFrameParser()
    for report in parser.feed(data):
        assert report["homed_axes"] <= 7 and report["buttons"] <= 15
    assert parser.pending < 16
