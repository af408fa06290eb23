"""Speed of turning new guidance parameters (two axes) into the HID reports written.

    python tools/bench/sidewinder_bench.py [--updates N] [--repeats R]

Every camera frame (~33 ms) the guidance law yields, per axis, an offset, k_pc, k_nc and a
dead band; the joystick client turns them into two Set Condition output reports on the
playing spring wall. Measured, per two-axis update, median over repeats:

  floor     build two 9-byte reports from constants and hand them to a transport that keeps
            them (the least any Python path can do)
  codec     `PidReports.set_condition` twice (DirectInput units -> report bytes)
  generic   the same two reports through the generic `ReportLayout.pack` (dict of slots, the
            general physical->logical scaling): what the fast path saves
  client    `Joystick.set_spring_walls(Condition, Condition)` from raw guidance numbers, with
            validation and locking, into a recording null transport (what guidance pays)
  emulated  the same into the in-process emulator (adds the emulator's decoding)

Figures are printed in microseconds and as ratios to the floor measured in the same run; the
machine is shared, so read the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time

from telehaptic.drivers.hid import ReportDescriptor
from telehaptic.drivers.hid.transport import HidTransport, MockHidTransport
from telehaptic.drivers.sidewinder import (
    Condition,
    Joystick,
    PidReports,
    SidewinderEmulator,
    bundled_descriptor,
)
from telehaptic.drivers.sidewinder.pid import (
    CP_OFFSET,
    DEAD_BAND,
    EFFECT_BLOCK_INDEX,
    NEGATIVE_COEFFICIENT,
    NEGATIVE_SATURATION,
    PARAMETER_BLOCK_OFFSET,
    POSITIVE_COEFFICIENT,
    POSITIVE_SATURATION,
    physical_to_logical,
)


class NullTransport(HidTransport):
    """Keeps the last reports written; answers Block Load success for block 1."""

    url = "null://"

    def __init__(self) -> None:
        self.last: list[bytes] = []

    def write_output(self, report: bytes) -> None:
        self.last.append(report)
        if len(self.last) > 64:
            del self.last[:32]

    def send_feature(self, report: bytes) -> None:
        pass

    def get_feature(self, report_id: int, size: int) -> bytes:
        return bytes([report_id, 1, 1, 0, 0])[:size]  # EBI 1, success

    def read_input(self, timeout_s: float = 0.0) -> bytes | None:
        return None

    def close(self) -> None:
        pass


def guidance_frames(count: int) -> list[tuple[tuple[int, int, int, int], ...]]:
    """Varied per-axis (offset, k_pc, k_nc, dead band) in DirectInput units."""
    frames = []
    for i in range(count):
        frames.append((
            ((i * 37) % 20001 - 10000, 4000 + i % 6000, 9000 - i % 5000, 100 + i % 400),
            ((i * 91) % 20001 - 10000, 8000, 3000 + i % 7000, 250),
        ))
    return frames


def per_update_us(function, frames, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        for frame in frames:
            function(frame)
        times.append((time.perf_counter() - started) / len(frames))
    return statistics.median(times) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=5000, help="two-axis updates per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    frames = guidance_frames(args.updates)
    descriptor = ReportDescriptor.parse(bundled_descriptor())
    reports = PidReports(descriptor)

    sink = NullTransport()

    def floor(frame) -> None:
        sink.write_output(bytes((3, 1, 0, 32, 127, 64, 255, 255, 5)))
        sink.write_output(bytes((3, 1, 1, 32, 127, 64, 255, 255, 5)))

    def codec(frame) -> None:
        for axis, (offset, k_pc, k_nc, dead_band) in enumerate(frame):
            reports.set_condition(1, axis, Condition(offset, k_pc, k_nc, 10000, 10000, dead_band))

    layout = reports.set_condition_layout
    slots = {u: layout.slot(u) for u in (
        EFFECT_BLOCK_INDEX, PARAMETER_BLOCK_OFFSET, CP_OFFSET, POSITIVE_COEFFICIENT,
        NEGATIVE_COEFFICIENT, POSITIVE_SATURATION, NEGATIVE_SATURATION, DEAD_BAND)}

    def generic(frame) -> None:
        for axis, (offset, k_pc, k_nc, dead_band) in enumerate(frame):
            values = {slots[EFFECT_BLOCK_INDEX]: 1, slots[PARAMETER_BLOCK_OFFSET]: axis}
            for usage_, value in ((CP_OFFSET, offset), (POSITIVE_COEFFICIENT, k_pc),
                                  (NEGATIVE_COEFFICIENT, k_nc), (POSITIVE_SATURATION, 10000),
                                  (NEGATIVE_SATURATION, 10000), (DEAD_BAND, dead_band)):
                slot = slots[usage_]
                values[slot] = physical_to_logical(slot.field, value)
            layout.pack(values)

    null_joystick = Joystick(NullTransport(), descriptor)
    null_joystick.set_spring_walls(Condition(), Condition())  # the wall is up and playing

    def client(frame, joystick=null_joystick) -> None:
        (xo, xp, xn, xd), (yo, yp, yn, yd) = frame
        joystick.set_spring_walls(Condition(xo, xp, xn, 10000, 10000, xd),
                                  Condition(yo, yp, yn, 10000, 10000, yd))

    emulator = SidewinderEmulator()
    emulated_joystick = Joystick(MockHidTransport(emulator), descriptor)
    emulated_joystick.transport.record = False
    emulated_joystick.set_spring_walls(Condition(), Condition())

    def emulated(frame) -> None:
        client(frame, emulated_joystick)

    # Check the paths agree before timing them.
    frame = frames[1]
    codec_bytes = [reports.set_condition(1, a, Condition(o, p, n, 10000, 10000, d))
                   for a, (o, p, n, d) in enumerate(frame)]
    client(frame)
    assert null_joystick.transport.last[-2:] == codec_bytes, "client and codec disagree"

    results = {}
    for name, function in (("floor", floor), ("codec", codec), ("generic", generic),
                           ("client", client), ("emulated", emulated)):
        results[name] = per_update_us(function, frames, args.repeats)
    base = results["floor"]
    print(f"SideWinder guidance update: two Set Condition reports per update "
          f"({args.updates} updates x {args.repeats} repeats, median)")
    for name, us in results.items():
        print(f"  {name:9s} {us:8.2f} us per update   {us / base:6.1f} x floor")
    print(f"  budget: one camera frame is 33 ms = {33000 / results['client']:.0f} client updates")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
