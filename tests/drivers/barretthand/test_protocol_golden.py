"""The driver's codec against golden bytes derived by hand from the Barrett manuals
(shared/reference/barretthand.md); the derivation is next to each byte string."""

import dataclasses

import pytest
from telehaptic.drivers.barretthand.models import BH8_262, BH8_280
from telehaptic.drivers.barretthand.protocol import (
    ErrorFlag,
    HandCommandError,
    LoopFields,
    ProtocolError,
    RealTimeConfig,
    RealTimeLayout,
    decode_error,
    format_command,
    parse_motors,
    parse_supervisory_reply,
)

# --- command grammar -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("verb", "args", "motors", "wire"),
    [
        # No prefix = all four motors; CR ends every command.
        ("HI", (), None, b"HI\r"),
        # All four selected explicitly -> still no prefix.
        ("C", (), (1, 2, 3, 4), b"C\r"),
        # "12" prefix = fingers 1 and 2 (manual: combinations such as 12C).
        ("C", (), "12", b"12C\r"),
        # G = fingers 1-3.
        ("O", (), (1, 2, 3), b"GO\r"),
        # S (or 4) = spread.
        ("M", (1575,), "4", b"SM 1575\r"),
        # Fingers and spread but not all fingers: digits.
        ("IC", (500,), "24", b"24IC 500\r"),
        ("FGET", ("P",), None, b"FGET P\r"),
        ("FSET", ("MCV", 120, "MOV", 80), "G", b"GFSET MCV 120 MOV 80\r"),
        # Global commands take no prefix.
        ("PSET", ("BAUD", 384), None, b"PSET BAUD 384\r"),
        ("LOOP", (), "124", b"124LOOP\r"),
    ],
)
def test_command_lines(verb, args, motors, wire):
    assert format_command(verb, args, motors) == wire


def test_prefix_on_global_command_is_refused():
    with pytest.raises(ValueError, match="PGET takes no motor prefix"):
        format_command("PGET", ["TEMP"], motors="G")


def test_bad_commands_are_named():
    with pytest.raises(ValueError, match="unknown BarrettHand command 'JUMP'"):
        format_command("JUMP")
    with pytest.raises(ValueError, match="'X' is not a motor"):
        parse_motors("1X")
    with pytest.raises(ValueError, match="without CR"):
        format_command("FGET", ["P\rHI"])


def test_motor_selection_spellings():
    assert parse_motors("GS") == (1, 2, 3, 4)
    assert parse_motors("S") == parse_motors("4") == (4,)
    assert parse_motors(None) == (1, 2, 3, 4)


# --- supervisory replies ---------------------------------------------------------------------


def test_fget_reply():
    # echo "FGET P", LF CR, the result in motor order 1 2 3 S, LF CR, prompt "=> ".
    raw = b"FGET P\n\r17500 17500 17500 3150\n\r=> "
    reply = parse_supervisory_reply("FGET P", raw)
    assert reply.lines == ("17500 17500 17500 3150",)
    assert reply.error_code == 0


def test_reply_without_result():
    # echo, LF CR, prompt: a command with nothing to say.
    reply = parse_supervisory_reply("GC", b"GC\n\r=> ")
    assert reply.lines == ()
    reply.raise_for_error()


def test_err_reply_decodes_named_flags():
    # "ERR 128" = invalid value; 36 = 32 unknown command + 4 not initialised.
    reply = parse_supervisory_reply("1M 99999", b"1M 99999\n\rERR 128\n\r=> ")
    assert reply.flags == ErrorFlag.INVALID_VALUE
    reply = parse_supervisory_reply("X", b"X\n\rERR 36\n\r=> ")
    assert reply.flags == ErrorFlag.UNKNOWN_COMMAND | ErrorFlag.MOTOR_NOT_INITIALIZED
    expected = r"ERR 36 \(MOTOR_NOT_INITIALIZED\|UNKNOWN_COMMAND\)"
    with pytest.raises(HandCommandError, match=expected):
        reply.raise_for_error()


@pytest.mark.parametrize(
    ("code", "flag"),
    [(1, "NO_MOTOR_BOARD"), (2, "NO_MOTOR"), (4, "MOTOR_NOT_INITIALIZED"),
     (16, "COULD_NOT_REACH_POSITION"), (32, "UNKNOWN_COMMAND"), (64, "UNKNOWN_PARAMETER"),
     (128, "INVALID_VALUE"), (256, "WROTE_READ_ONLY_PARAMETER"), (1024, "TOO_MANY_ARGUMENTS"),
     (2048, "INVALID_REALTIME_HEADER"), (4096, "MOTOR_PREFIX_NOT_ALLOWED"),
     (8192, "OVER_TEMPERATURE"), (16384, "ABORTED")],
)
def test_every_error_bit_has_its_name(code, flag):
    flags, unknown = decode_error(code)
    assert flags.name == flag and unknown == 0


def test_unnamed_error_bits_are_kept():
    # 8 and 512 are not in the manual's list.
    flags, unknown = decode_error(8 | 512 | 16)
    assert flags == ErrorFlag.COULD_NOT_REACH_POSITION and unknown == 8 | 512


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (b"FGET P\n\r17500 17500", "truncated: no '=> ' prompt"),
        (b"FGET X\n\r1 2 3 4\n\r=> ", "did not echo 'FGET P'"),
        (b"FGET P17500\n\r=> ", "expected LF CR after the echo"),
        (b"FGET P\n\r17\xff00\n\r=> ", "non-ASCII byte 0xff"),
        (b"FGET P\n\rERR x\n\r=> ", "malformed error line"),
    ],
)
def test_bad_replies_say_what_is_wrong(raw, message):
    with pytest.raises(ProtocolError, match=message):
        parse_supervisory_reply("FGET P", raw)


# --- RealTime, configuration 1: the manual's example (section 6.4) -----------------------------

MANUAL_FINGERS = LoopFields(velocity=True, strain=True, absolute_position=False,
                            delta_position=True)
MANUAL_SPREAD = LoopFields(velocity=False, strain=False, absolute_position=False,
                           delta_position=True)
MANUAL_CONFIG = RealTimeConfig((1, 2, 4), {1: MANUAL_FINGERS, 2: MANUAL_FINGERS,
                                           4: MANUAL_SPREAD}, temperature=True)


def test_manual_example_setup_lines():
    assert MANUAL_CONFIG.setup_commands() == [
        # 12FSET with every LC*/LF* flag in the manual's order (fingers: velocity, strain, delta).
        b"12FSET LCV 1 LCVC 1 LCPG 0 LCT 0 LFV 0 LFVC 1 LFS 1 LFAP 0 LFDP 1 LFDPC 1 "
        b"LFBP 0 LFAIN 0\r",
        # The spread only reports delta position ("S" is the same motor as the manual's "4").
        b"SFSET LCV 0 LCVC 1 LCPG 0 LCT 0 LFV 0 LFVC 1 LFS 0 LFAP 0 LFDP 1 LFDPC 1 "
        b"LFBP 0 LFAIN 0\r",
        b"PSET LFT 1\r",
        b"124LOOP\r",
    ]


def test_manual_example_control_block():
    layout = RealTimeLayout(MANUAL_CONFIG, BH8_262)
    # "Each control block will consist of three bytes": C, s8 velocity 1, s8 velocity 2.
    # 16 = 0x10 (1.0 count/ms in 4.4 fixed point); -32 = 0xe0 (two's complement).
    assert layout.control_size == 2
    assert layout.pack_control("C", [16, -32, None]) == b"C\x10\xe0"
    # "c": same data, only "*" wanted; "A"/"a": no data at all.
    assert layout.pack_control("c", [0, 127, None]) == b"c\x00\x7f"
    assert layout.pack_control("A") == b"A"


def test_manual_example_feedback_block_firmware_44():
    layout = RealTimeLayout(MANUAL_CONFIG, BH8_262)
    # *, strain1 u8, delta1 s8, strain2 u8, delta2 s8, delta4 s8, LFT (1 byte on 4.4) = 7 bytes.
    # 0x80 = 128, 0x05 = +5, 0x81 = 129, 0xfb = -5, 0x00, 0x1e = 30 degrees C.
    assert layout.feedback_size == 7
    fb = layout.unpack_feedback(b"*\x80\x05\x81\xfb\x00\x1e")
    assert (fb.motors[1].strain, fb.motors[1].delta_position) == (128, 5)
    assert (fb.motors[2].strain, fb.motors[2].delta_position) == (129, -5)
    assert fb.motors[4].delta_position == 0 and fb.motors[4].strain is None
    assert fb.temperature == 30


def test_manual_example_feedback_block_firmware_43x_has_two_byte_temperature():
    # Firmware 4.3x: "Each feedback block will consist of eight bytes" (LFT is 2 bytes).
    old_firmware = dataclasses.replace(BH8_262, temperature_feedback_bytes=2)
    layout = RealTimeLayout(MANUAL_CONFIG, old_firmware)
    assert layout.feedback_size == 8
    assert layout.unpack_feedback(b"*\x80\x05\x81\xfb\x00\x00\x1e").temperature == 30


# --- RealTime, configuration 2: the reference's velocity + gain, strain + absolute position ---

REF_FIELDS = LoopFields(velocity=True, proportional_gain=True, strain=True,
                        absolute_position=True)
REF_CONFIG = RealTimeConfig.uniform("123", REF_FIELDS)


def test_reference_config_setup_lines():
    assert REF_CONFIG.setup_commands() == [
        b"GFSET LCV 1 LCVC 1 LCPG 1 LCT 0 LFV 0 LFVC 1 LFS 1 LFAP 1 LFDP 0 LFDPC 1 "
        b"LFBP 0 LFAIN 0\r",
        b"PSET LFT 0\r",
        b"GLOOP\r",
    ]


def test_reference_config_cycle_bh8_262():
    layout = RealTimeLayout(REF_CONFIG, BH8_262)
    # Control: C, then per finger LCV s8 and LCPG u8: 1 + 3 * 2 = 7 bytes.
    # velocities -1 (0xff), 2, 100 (0x64); gains 200 (0xc8), 0, 255.
    assert layout.pack_control("C", [-1, 2, 100], [200, 0, 255]) == (
        b"C\xff\xc8\x02\x00\x64\xff")
    # Feedback: *, per finger LFS u8 then LFAP u16 big-endian: 1 + 3 * 3 = 10 bytes.
    # finger 1: strain 0x7f = 127, position 0x4461 = 17505 -> out of 0..17500: rejected below;
    # use 0x445c = 17500. finger 2: 0x00, 0x0000. finger 3: 0xff = 255, 0x2222 = 8738.
    assert layout.feedback_size == 10
    fb = layout.unpack_feedback(b"*\x7f\x44\x5c\x00\x00\x00\xff\x22\x22")
    assert [(fb.motors[m].strain, fb.motors[m].absolute_position) for m in (1, 2, 3)] == [
        (127, 17500), (0, 0), (255, 8738)]
    with pytest.raises(ProtocolError, match=r"position 17505 is outside 0\.\.17500"):
        layout.unpack_feedback(b"*\x7f\x44\x61\x00\x00\x00\xff\x22\x22")


def test_reference_config_cycle_bh8_280_wide_fields():
    layout = RealTimeLayout(REF_CONFIG, BH8_280)
    # BH8-280 (this project's serial convention): LFS u16, LFAP u32 -> 1 + 3 * 6 = 19 bytes.
    # finger 1: strain 0x07d0 = 2000, position 0x000309c7 = 199111 (fully closed).
    assert layout.feedback_size == 19
    block = (b"*" + b"\x07\xd0\x00\x03\x09\xc7" + b"\x0f\xff\x00\x00\x00\x00"
             + b"\x00\x00\x00\x01\x86\xa0")
    fb = layout.unpack_feedback(block)
    assert [(fb.motors[m].strain, fb.motors[m].absolute_position) for m in (1, 2, 3)] == [
        (2000, 199111), (4095, 0), (0, 100000)]
    with pytest.raises(ProtocolError, match="strain 4096 is above"):
        layout.unpack_feedback(block[:7] + b"\x10\x00" + block[9:])


def test_torque_field_is_signed_16_bit_big_endian():
    config = RealTimeConfig.uniform("1", LoopFields(velocity=False, torque=True, strain=False,
                                                    absolute_position=False))
    layout = RealTimeLayout(config, BH8_262)
    # -300 = 0x10000 - 300 = 0xfed4.
    assert layout.pack_control("C", torques=[-300]) == b"C\xfe\xd4"
    assert layout.feedback_size == 1  # only "*"


def test_control_values_are_range_checked_by_name():
    layout = RealTimeLayout(REF_CONFIG, BH8_262)
    with pytest.raises(ValueError, match=r"motor 2: LCV velocity 128 is outside -128\.\.127"):
        layout.pack_control("C", [0, 128, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="motor 1 has its proportional gain field on"):
        layout.pack_control("C", [0, 0, 0])
    with pytest.raises(ValueError, match="header must be C, c, A or a"):
        layout.pack_control("X")


def test_feedback_must_start_with_star_and_have_the_configured_length():
    layout = RealTimeLayout(REF_CONFIG, BH8_262)
    with pytest.raises(ProtocolError, match="must start with '\\*', got b'#'"):
        layout.unpack_feedback(b"#" + bytes(9))
    with pytest.raises(ProtocolError, match="is 9 bytes, this configuration needs 10"):
        layout.unpack_feedback(b"*" + bytes(8))
