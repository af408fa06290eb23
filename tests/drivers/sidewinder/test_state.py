"""Input decoding against hand-built reports (reference: input report 1 is 13 bytes with X, Y
10-bit signed in 16-bit slots, twist 6-bit signed, throttle 7-bit, hat 4-bit with null,
8 buttons in one byte; input report 2 is PID State)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from telehaptic.drivers.hid import ReportDescriptor, ReportError
from telehaptic.drivers.sidewinder import InputDecoder, JoystickState, PidState, bundled_descriptor


@pytest.fixture(scope="module")
def decoder():
    return InputDecoder(ReportDescriptor.parse(bundled_descriptor()))


def test_stick_report_extremes(decoder):
    # ID 1; X = -512 = 10-bit 0x200 -> bytes 00 02; Y = 511 = 0x1ff -> ff 01;
    # twist -32 = 6-bit 0x20; throttle 127 = 0x7f; hat 2 (east); buttons 1 and 8 = 0x81;
    # four padding bytes.
    report = bytes.fromhex("01 00 02 ff 01 20 7f 02 81 00 00 00 00")
    state = decoder.decode(report)
    assert isinstance(state, JoystickState)
    assert (state.x, state.y, state.twist, state.throttle) == (-1.0, 1.0, -1.0, 1.0)
    assert (state.hat, state.hat_deg) == (2, 90.0)
    assert state.buttons == (True, False, False, False, False, False, False, True)
    assert (state.raw_x, state.raw_y) == (-512, 511)


def test_stick_report_centre_and_null_hat(decoder):
    # X = 0, Y = 0, twist 0, throttle 0, hat 8 (outside 0..7: the null state), no buttons.
    state = decoder.decode(bytes.fromhex("01 00 00 00 00 00 00 08 00 00 00 00 00"))
    assert (state.x, state.y, state.twist, state.throttle, state.hat) == (0, 0, 0, 0, None)
    assert not any(state.buttons)


def test_pid_state_report(decoder):
    # ID 2; byte 1: actuators enabled (bit 1) + safety switch (bit 2) + actuator power
    # (bit 4) = 0x16; byte 2: effect playing (bit 0) + EBI 5 in bits 1..7 = 0x0b.
    state = decoder.decode(bytes.fromhex("02 16 0b"))
    assert state == PidState(
        device_paused=False, actuators_enabled=True, safety_switch=True,
        actuator_override_switch=False, actuator_power=True, effect_playing=True,
        effect_block_index=5,
    )


@pytest.mark.parametrize(
    ("report", "message"),
    [
        (b"", "empty input report"),
        (bytes.fromhex("07 00 00"), "unknown input report ID 7"),
        (bytes.fromhex("01 00 00 00"), "input report 1 truncated: 4 bytes, expected 13"),
        (bytes.fromhex("02 16"), "input report 2 truncated"),
    ],
)
def test_bad_input_reports_are_named(decoder, report, message):
    with pytest.raises(ReportError, match=message):
        decoder.decode(report)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=16))
def test_fuzz_input_decoding(decoder, report):
    try:
        state = decoder.decode(report)
    except ReportError:
        return
    if isinstance(state, JoystickState):
        assert -1.0 <= state.x <= 1.0 and -1.0 <= state.y <= 1.0
        assert -1.0 <= state.twist <= 1.0 and 0.0 <= state.throttle <= 1.0
        assert state.hat is None or 0 <= state.hat <= 7
    else:
        assert 0 <= state.effect_block_index <= 127
