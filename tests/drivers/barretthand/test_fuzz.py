"""Fuzzed parsing: the driver's reply and feedback parsers and the emulator's interpreter."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from telehaptic.drivers.barretthand.emulator import Emulator
from telehaptic.drivers.barretthand.models import BH8_262, BH8_280
from telehaptic.drivers.barretthand.protocol import (
    LoopFields,
    ProtocolError,
    RealTimeConfig,
    RealTimeLayout,
    parse_supervisory_reply,
)

FAST = settings(max_examples=200, deadline=None)


@FAST
@given(st.binary(max_size=64))
def test_reply_parser_raises_only_protocol_errors(raw):
    try:
        reply = parse_supervisory_reply("FGET P", raw)
    except ProtocolError:
        return
    assert (raw.startswith(b"FGET P\n\r") and raw.endswith(b"\n\r=> ")) or raw == b"FGET P\n\r=> "
    assert all("\r" not in line and "\n" not in line for line in reply.lines)


@FAST
@given(st.lists(st.integers(0, 199111), min_size=1, max_size=4),
       st.one_of(st.none(), st.integers(1, 32767)))
def test_well_formed_replies_round_trip(values, error):
    line = " ".join(str(v) for v in values)
    raw = b"FGET P\n\r" + line.encode() + b"\n\r"
    if error is not None:
        raw += f"ERR {error}".encode() + b"\n\r"
    reply = parse_supervisory_reply("FGET P", raw + b"=> ")
    assert reply.lines[0] == line
    assert reply.error_code == (error or 0)


FIELDS = st.builds(
    LoopFields,
    velocity=st.booleans(), proportional_gain=st.booleans(), torque=st.booleans(),
    feedback_velocity=st.booleans(), strain=st.booleans(), absolute_position=st.booleans(),
    delta_position=st.booleans(), breakaway_position=st.booleans(), analog_input=st.booleans(),
)


@FAST
@given(FIELDS, st.booleans(), st.sampled_from([BH8_262, BH8_280]), st.data())
def test_feedback_parser_on_random_blocks(fields, temperature, model, data):
    layout = RealTimeLayout(RealTimeConfig.uniform("GS", fields, temperature), model)
    block = data.draw(st.binary(min_size=0, max_size=layout.feedback_size + 3))
    try:
        feedback = layout.unpack_feedback(block)
    except ProtocolError:
        assert (len(block) != layout.feedback_size or block[:1] != b"*" or fields.strain
                or fields.absolute_position)
        return
    for motor, values in feedback.motors.items():
        if values.strain is not None:
            assert 0 <= values.strain <= model.strain_counts_max
        if values.absolute_position is not None:
            assert 0 <= values.absolute_position <= model.counts_max(motor)


@FAST
@given(st.lists(st.integers(-128, 127), min_size=4, max_size=4),
       st.lists(st.integers(0, 255), min_size=4, max_size=4))
def test_control_blocks_have_the_configured_size(velocities, gains):
    fields = LoopFields(velocity=True, proportional_gain=True)
    layout = RealTimeLayout(RealTimeConfig.uniform("GS", fields), BH8_280)
    block = layout.pack_control("C", velocities, gains)
    assert len(block) == 1 + layout.control_size == 9
    assert [int.from_bytes(block[1 + 2 * i : 2 + 2 * i], "big", signed=True)
            for i in range(4)] == velocities


@pytest.fixture(scope="module")
def fuzzed_emulator():
    return Emulator("rubber", "bh8-262")


@FAST
@given(st.binary(max_size=48))
def test_emulator_survives_garbage_and_resynchronises(fuzzed_emulator, garbage):
    emu = fuzzed_emulator
    emu.handle_bytes(b"HI\r")
    emu.handle_bytes(garbage)
    # However it was left (mid-line, in RealTime, at another baud), ^C then CR gets a prompt
    # and the next command a proper answer.
    emu.handle_bytes(b"\x03")
    assert emu.handle_bytes(b"\r").endswith(b"=> ")
    assert emu.handle_bytes(b"VERS\r") == b"VERS\n\rBH8-262 Firmware Version 4.43\n\r=> "
