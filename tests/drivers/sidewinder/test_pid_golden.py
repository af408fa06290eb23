"""PID report codec against golden bytes derived by hand from reference/sidewinder-ff2.md.

Layouts used in the derivations (all from the reference / the descriptor's item list):
  Set Condition (out 0x03, 9 B): [1] EBI  [2] bits 0-3 parameter block offset (axis),
    bits 4-7 type-specific block offsets (0)  [3] CP offset s8  [4] +coef s8  [5] -coef s8
    [6] +sat u8  [7] -sat u8  [8] dead band u8.  s8 is -128..127 for -10000..10000, u8
    0..255 for 0..10000.
  Set Effect (out 0x01, 16 B): [1] EBI [2] type 1..12 [3-4] duration ms LE (FFFF infinite)
    [5-6] trigger repeat ms [7-8] sample period ms [9] gain u8 [10] trigger button
    [11] bit0 X, bit1 Y, bit2 direction enable [12] direction 0..255 for 0..36000 cdeg
    [13] direction 2 [14-15] start delay ms.
  Effect Operation (out 0x0A, 4 B): [1] EBI [2] 1 start / 2 solo / 3 stop [3] loop count.
  Create New Effect (feature 0x01, 4 B): [1] type [2-3] bits 0-9 byte count, 10-15 pad.
Scaling rule (the module's): each side of zero scaled separately, halves away from zero:
  positive x -> x*127/10000, negative x -> x*128/10000; unsigned x -> x*255/10000.
"""

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from telehaptic.drivers.hid import ReportDescriptor
from telehaptic.drivers.sidewinder import (
    Condition,
    ConstantForce,
    DeviceCommand,
    EffectOperation,
    EffectParameters,
    EffectType,
    Envelope,
    ParameterRangeError,
    Periodic,
    PidReports,
    bundled_descriptor,
)
from telehaptic.drivers.sidewinder.pid import BlockLoadStatus, physical_to_logical


@pytest.fixture(scope="module")
def pid():
    return PidReports(ReportDescriptor.parse(bundled_descriptor()))


def test_condition_carries_diconditions_fields():
    names = [f.name for f in dataclasses.fields(Condition)]
    assert names == ["offset", "positive_coefficient", "negative_coefficient",
                     "positive_saturation", "negative_saturation", "dead_band"]


SET_CONDITION_GOLDEN = [
    # offset 2500 -> 31.75 -> 0x20; +coef 10000 -> 0x7f; -coef 5000 -> 63.5 -> 64 = 0x40;
    # saturations 10000 -> 0xff; dead band 200 -> 5.1 -> 0x05.  EBI 1, axis X (PBO 0).
    (1, 0, Condition(2500, 10000, 5000, 10000, 10000, 200), "03 01 00 20 7f 40 ff ff 05"),
    # offset -10000 -> -128 = 0x80; +coef -10000 -> 0x80; -coef 0 -> 0; +sat 0 -> 0;
    # -sat 5000 -> 127.5 -> 128 = 0x80; dead band 10000 -> 0xff.  EBI 40 = 0x28, axis Y.
    (40, 1, Condition(-10000, -10000, 0, 0, 5000, 10000), "03 28 01 80 80 00 00 80 ff"),
    # Condition(): all zero, saturations 10000 -> 0xff.  EBI 2, axis Y.
    (2, 1, Condition(), "03 02 01 00 00 00 ff ff 00"),
    # offset -2500 -> -32 = 0xe0; +coef 1 -> 0.0127 -> 0; -coef -5000 -> -64 = 0xc0;
    # +sat 20 -> 0.51 -> 1; -sat 19 -> 0.48 -> 0; dead band 9980 -> 254.49 -> 0xfe.  EBI 7, X.
    (7, 0, Condition(-2500, 1, -5000, 20, 19, 9980), "03 07 00 e0 00 c0 01 00 fe"),
]


@pytest.mark.parametrize(("block", "axis", "condition", "golden"), SET_CONDITION_GOLDEN)
def test_set_condition_golden(pid, block, axis, condition, golden):
    assert pid.set_condition(block, axis, condition) == bytes.fromhex(golden)


def test_set_effect_golden_spring(pid):
    # EBI 1, type spring = 8, duration infinite FFFF, repeat 0, sample period 0,
    # gain 10000 -> 0xff, no trigger button -> 0, X+Y enabled -> 0x03, no direction, delay 0.
    golden = bytes.fromhex("01 01 08 ff ff 00 00 00 00 ff 00 03 00 00 00 00")
    assert pid.set_effect(1, EffectParameters(EffectType.SPRING)) == golden


def test_set_effect_golden_constant_with_direction(pid):
    # EBI 2, type constant = 1, duration 1.5 s = 1500 ms = 0x05dc, repeat 0.25 s = 0x00fa,
    # sample period 0, gain 5000 -> 127.5 -> 0x80, trigger button 3, X+Y+direction -> 0x07,
    # direction 90 deg = 9000 cdeg -> 63.75 -> 0x40, second direction 0, delay 0.1 s = 0x0064.
    parameters = EffectParameters(
        EffectType.CONSTANT, duration_s=1.5, gain=5000, start_delay_s=0.1, trigger_button=3,
        trigger_repeat_interval_s=0.25, direction_deg=90.0,
    )
    golden = bytes.fromhex("01 02 01 dc 05 fa 00 00 00 80 03 07 40 00 64 00")
    assert pid.set_effect(2, parameters) == golden


@pytest.mark.parametrize(
    ("block", "operation", "loops", "golden"),
    [
        (3, EffectOperation.START, 1, "0a 03 01 01"),  # EBI 3, op start = 1, loop 1
        (40, EffectOperation.START_SOLO, 255, "0a 28 02 ff"),  # EBI 40, solo = 2, loop 255
        (3, EffectOperation.STOP, 0, "0a 03 03 00"),  # EBI 3, stop = 3, loop 0
    ],
)
def test_effect_operation_golden(pid, block, operation, loops, golden):
    assert pid.effect_operation(block, operation, loops) == bytes.fromhex(golden)


@pytest.mark.parametrize(
    ("effect_type", "byte_count", "golden"),
    [
        (EffectType.SPRING, 0, "01 08 00 00"),  # type 8, byte count 0
        (EffectType.CONSTANT, 0, "01 01 00 00"),  # type 1
        (EffectType.SINE, 0, "01 04 00 00"),  # type 4
        (EffectType.FRICTION, 0, "01 0b 00 00"),  # type 11
        (EffectType.SPRING, 300, "01 08 2c 01"),  # byte count 300 = 0x12c in bits 16..25
    ],
)
def test_create_new_effect_golden(pid, effect_type, byte_count, golden):
    assert pid.create_new_effect(effect_type, byte_count) == bytes.fromhex(golden)


def test_other_reports_golden(pid):
    # Device Control (0x0c): 1 enable, 2 disable, 3 stop all, 4 reset, 5 pause, 6 continue.
    commands = [DeviceCommand.ENABLE_ACTUATORS, DeviceCommand.DISABLE_ACTUATORS,
                DeviceCommand.STOP_ALL_EFFECTS, DeviceCommand.RESET, DeviceCommand.PAUSE,
                DeviceCommand.CONTINUE]
    assert [pid.device_control(c).hex() for c in commands] == [
        "0c01", "0c02", "0c03", "0c04", "0c05", "0c06"]
    assert pid.device_gain(10000) == bytes.fromhex("0d ff")  # 10000 -> 255
    assert pid.device_gain(5000) == bytes.fromhex("0d 80")  # 127.5 -> 128
    assert pid.block_free(5) == bytes.fromhex("0b 05")
    # Constant force: -10000 -> -255 -> 16-bit 0xff01, little endian 01 ff.
    assert pid.set_constant_force(2, ConstantForce(-10000)) == bytes.fromhex("05 02 01 ff")
    assert pid.set_constant_force(2, ConstantForce(5000)) == bytes.fromhex("05 02 80 00")  # 127.5
    # Envelope: EBI 2, attack level 10000 -> ff, fade level 0, attack 0.5 s = 0x01f4,
    # fade 1.0 s = 0x03e8.
    envelope = Envelope(attack_level=10000, attack_time_s=0.5, fade_level=0, fade_time_s=1.0)
    assert pid.set_envelope(2, envelope) == bytes.fromhex("02 02 ff 00 f4 01 e8 03")
    # Periodic: EBI 4, magnitude 10000 -> ff, offset -5000 -> -64 = c0,
    # phase 180 deg = 18000 cdeg -> 127.5 -> 0x80, period 0.02 s = 20 ms = 0x0014.
    periodic = Periodic(magnitude=10000, offset=-5000, phase_deg=180.0, period_s=0.02)
    assert pid.set_periodic(4, periodic) == bytes.fromhex("04 04 ff c0 80 14 00")


def test_feature_replies_decoded(pid):
    # Block Load: EBI 5, status 1 = success, RAM pool available 0x1000.
    load = pid.parse_block_load(bytes.fromhex("02 05 01 00 10"))
    assert (load.block_index, load.status, load.ram_pool_available) == (
        5, BlockLoadStatus.SUCCESS, 4096)
    assert pid.parse_block_load(bytes.fromhex("02 00 02 00 00")).status is BlockLoadStatus.FULL
    assert pid.parse_block_load(bytes.fromhex("02 00 03 00 00")).status is BlockLoadStatus.ERROR
    assert pid.parse_block_load(bytes.fromhex("02 00 00 00 00")).status is None
    # Pool: RAM pool size 0xffff, 40 simultaneous effects, device managed pool, not shared.
    pool = pid.parse_pool(bytes.fromhex("03 ff ff 28 01"))
    assert (pool.ram_pool_size, pool.simultaneous_effects_max) == (65535, 40)
    assert (pool.device_managed_pool, pool.shared_parameter_blocks) == (True, False)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda p: p.set_condition(1, 0, Condition(positive_coefficient=10001)),
         "positive_coefficient = 10001"),
        (lambda p: p.set_condition(1, 0, Condition(dead_band=-1)), "dead_band = -1"),
        (lambda p: p.set_condition(1, 0, Condition(offset=-10001)), "condition offset = -10001"),
        (lambda p: p.set_condition(1, 2, Condition()), "axis must be 0 \\(X\\) or 1 \\(Y\\)"),
        (lambda p: p.set_condition(0, 0, Condition()), "effect block index 0 is outside 1..40"),
        (lambda p: p.set_condition(1.0, 0, Condition()), "block index must be an integer"),
        (lambda p: p.set_condition(1, 1.0, Condition()), "axis must be 0"),
        (lambda p: p.set_condition(41, 0, Condition()), "effect block index 41"),
        (lambda p: p.effect_operation(1, EffectOperation.START, 256), "loop_count 256"),
        (lambda p: p.set_effect(1, EffectParameters(EffectType.SPRING, duration_s=40.0)),
         "duration_s = 40.0 s exceeds the device's 32.767 s"),
        (lambda p: p.set_effect(1, EffectParameters(EffectType.SPRING, gain=10001)), "gain"),
        (lambda p: p.device_gain(-1), "device gain = -1"),
        (lambda p: p.set_constant_force(1, ConstantForce(20000)), "magnitude = 20000"),
    ],
)
def test_out_of_range_parameters_are_named(pid, call, message):
    with pytest.raises(ParameterRangeError, match=message):
        call(pid)


def test_scaling_is_exact_at_zero_and_range_ends(pid):
    offset = pid.set_condition_layout.fields[3]  # CP offset, -128..127 for -10000..10000
    saturation = pid.set_condition_layout.fields[5]
    assert [physical_to_logical(offset, v) for v in (-10000, 0, 10000)] == [-128, 0, 127]
    assert [physical_to_logical(saturation, v) for v in (0, 10000)] == [0, 255]


@settings(max_examples=200, deadline=None)
@given(st.integers(-10000, 10000), st.integers(-10000, 10000), st.integers(0, 10000))
def test_scaling_is_monotonic_and_within_half_a_step(pid, offset, coefficient, saturation):
    report = pid.set_condition(1, 0, Condition(offset, coefficient, 0, saturation, 0, 0))
    logical_offset = int.from_bytes(report[3:4], "little", signed=True)
    ideal = offset * 127 / 10000 if offset >= 0 else offset * 128 / 10000
    assert abs(logical_offset - ideal) <= 0.5
    assert abs(report[6] - saturation * 255 / 10000) <= 0.5
    # Monotonic: one more nominal unit never decreases the logical value.
    if offset < 10000:
        nxt = pid.set_condition(1, 0, Condition(offset + 1, coefficient, 0, saturation, 0, 0))
        assert int.from_bytes(nxt[3:4], "little", signed=True) >= logical_offset
    # The fast path matches the general physical_to_logical.
    assert logical_offset == physical_to_logical(pid.set_condition_layout.fields[3], offset)
    fast_coef = int.from_bytes(report[4:5], "little", signed=True)
    assert fast_coef == physical_to_logical(pid.set_condition_layout.fields[4], coefficient)
