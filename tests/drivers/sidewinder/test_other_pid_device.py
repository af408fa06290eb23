"""Any HID PID device with a conforming descriptor works: a hand-written PID joystick with a
different layout (other report IDs, 16-bit condition fields in another order, only two effect
types in another order, 10 effect blocks) drives codec, client and emulator unchanged."""

import pytest
from telehaptic.drivers.hid import ReportDescriptor
from telehaptic.drivers.hid.transport import MockHidTransport
from telehaptic.drivers.sidewinder import (
    Condition,
    EffectType,
    Joystick,
    PidReports,
    PoolFullError,
    SidewinderEmulator,
    spring,
)


def item(kind: int, tag: int, value: int, size: int | None = None) -> bytes:
    """A short item; kind 0 main, 1 global, 2 local."""
    if size is None:
        size = 1 if -128 <= value <= 255 else 2 if -32768 <= value <= 65535 else 4
    code = {0: 0, 1: 1, 2: 2, 4: 3}[size]
    data = value.to_bytes(size, "little", signed=value < 0)
    return bytes([(tag << 4) | (kind << 2) | code]) + data


def page(p):
    return item(1, 0x0, p)


def use(u):
    return item(2, 0x0, u)


def logical(lo, hi):
    return item(1, 0x1, lo) + item(1, 0x2, hi)


def physical(lo, hi):
    return item(1, 0x3, lo) + item(1, 0x4, hi)


def size(bits, count):
    return item(1, 0x7, bits) + item(1, 0x9, count)


def rid(n):
    return item(1, 0x8, n)


def collection(kind):
    return item(0, 0xA, kind)


END = bytes([0xC0])
OUT = item(0, 0x9, 0x02)  # Output (Data, Var, Abs)
OUT_ARRAY = item(0, 0x9, 0x00)
FEATURE = item(0, 0xB, 0x02)
FEATURE_ARRAY = item(0, 0xB, 0x00)
PAD = item(0, 0x9, 0x03)


def ebi():
    return use(0x22) + logical(1, 10) + physical(0, 0) + size(8, 1) + OUT


def alternative_descriptor() -> bytes:
    d = page(0x01) + use(0x04) + collection(0x01)
    # Input 0x10: X, Y as 16-bit signed.
    d += rid(0x10) + use(0x30) + use(0x31) + logical(-32768, 32767) + size(16, 2)
    d += item(0, 0x8, 0x02)
    d += page(0x0F)
    # Output 0x21 Set Effect: EBI, type (spring = 1, constant = 2), duration ms, gain, axes.
    d += use(0x21) + collection(0x02) + rid(0x21) + ebi()
    d += use(0x25) + collection(0x02) + use(0x40) + use(0x26) + logical(1, 2) + size(8, 1)
    d += OUT_ARRAY + END
    d += use(0x50) + logical(0, 32767) + item(1, 0x6, 0x1003) + item(1, 0x5, 0x0D)
    d += size(16, 1) + OUT + item(1, 0x6, 0) + item(1, 0x5, 0)
    d += use(0x52) + logical(0, 255) + physical(0, 10000) + size(8, 1) + OUT + physical(0, 0)
    d += use(0x55) + collection(0x02) + page(0x01) + use(0x30) + use(0x31) + logical(0, 1)
    d += size(1, 2) + OUT + END + page(0x0F) + size(6, 1) + PAD + END
    # Output 0x22 Set Condition: EBI, dead band, axis, offset, coefficients, saturations,
    # all 16-bit with logical = physical (no physical range given).
    d += use(0x5F) + collection(0x02) + rid(0x22) + ebi()
    d += use(0x65) + logical(0, 10000) + size(16, 1) + OUT
    d += use(0x23) + logical(0, 1) + size(8, 1) + OUT
    d += use(0x60) + use(0x61) + use(0x62) + logical(-10000, 10000) + size(16, 3) + OUT
    d += use(0x63) + use(0x64) + logical(0, 10000) + size(16, 2) + OUT + END
    # Output 0x23 Effect Operation, 0x24 Block Free, 0x25 Device Control.
    d += use(0x77) + collection(0x02) + rid(0x23) + ebi()
    d += use(0x78) + collection(0x02) + use(0x79) + use(0x7A) + use(0x7B) + logical(1, 3)
    d += size(8, 1) + OUT_ARRAY + END + use(0x7C) + logical(0, 255) + size(8, 1) + OUT + END
    d += use(0x90) + collection(0x02) + rid(0x24) + ebi() + END
    d += use(0x96) + collection(0x02) + rid(0x25)
    for u in range(0x97, 0x9D):
        d += use(u)
    d += logical(1, 6) + size(8, 1) + OUT_ARRAY + END
    # Feature 0x31 Create New Effect, 0x32 Block Load.
    d += use(0xAB) + collection(0x02) + rid(0x31)
    d += use(0x25) + collection(0x02) + use(0x40) + use(0x26) + logical(1, 2) + size(8, 1)
    d += FEATURE_ARRAY + END + END
    d += use(0x89) + collection(0x02) + rid(0x32)
    d += use(0x22) + logical(1, 10) + size(8, 1) + FEATURE
    d += use(0x8B) + collection(0x02) + use(0x8C) + use(0x8D) + use(0x8E) + logical(1, 3)
    d += size(8, 1) + FEATURE_ARRAY + END + END
    return d + END


@pytest.fixture(scope="module")
def descriptor_bytes():
    return alternative_descriptor()


def test_codec_follows_the_other_layout(descriptor_bytes):
    reports = PidReports(ReportDescriptor.parse(descriptor_bytes))
    # ID 0x22, EBI 3, dead band 200 = c8 00, axis 1, offset 2500 = c4 09,
    # +coef 10000 = 10 27, -coef -10000 = f0 d8, +sat 10000 = 10 27, -sat 5000 = 88 13
    # (logical = physical: no scaling at all).
    report = reports.set_condition(3, 1, Condition(2500, 10000, -10000, 10000, 5000, 200))
    assert report == bytes.fromhex("22 03 c8 00 01 c4 09 10 27 f0 d8 10 27 88 13")
    assert reports.create_new_effect(EffectType.SPRING) == bytes.fromhex("31 01")
    assert reports.create_new_effect(EffectType.CONSTANT) == bytes.fromhex("31 02")
    # Set Effect: ID 21, EBI 2, spring = 1, duration 0.5 s = 500 ms = f4 01 (exponent -3),
    # gain 10000 -> ff, X+Y = 03.
    params = spring(Condition(), Condition(), duration_s=0.5).parameters
    assert reports.set_effect(2, params) == bytes.fromhex("21 02 01 f4 01 ff 03")
    with pytest.raises(ValueError, match="not one of the choices"):
        reports.create_new_effect(EffectType.SINE)  # this device has no sine


def test_client_and_emulator_on_the_other_device(descriptor_bytes):
    emulator = SidewinderEmulator(descriptor_bytes)
    with Joystick(MockHidTransport(emulator)) as joystick:
        joystick.set_spring_walls(Condition(-3000, 9000, 9000, 10000, 10000, 250),
                                  Condition(2000, 9000, 9000, 10000, 10000, 250))
        held = emulator.effects[joystick.wall.block_index].conditions
        assert (held[0].offset, held[0].dead_band, held[1].offset) == (-3000, 250, 2000)
        emulator.step(3.0)
        x, y = emulator.stick_position
        assert abs(x + 0.3) <= 0.025 + 0.005 and abs(y - 0.2) <= 0.025 + 0.005
        assert joystick.read_state().x == pytest.approx(x, abs=1e-3)
        for _ in range(9):  # blocks 1..10 on this device
            joystick.upload(spring(Condition()))
        with pytest.raises(PoolFullError):
            joystick.upload(spring(Condition()))
