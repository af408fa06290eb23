#!/usr/bin/env python3
"""BarrettHand over a pty: supervisory round trip and sustained RealTime cycle rate.

The emulator runs in its own process (`python -m telehaptic.drivers.barretthand.sim_main
--pty`, the module behind `telehaptic sim barretthand`), charging the line's byte time (10 bits
per byte at the current baud), so the figures are what a real serial line allows plus the
software cost. Each figure is printed next to the line-rate bound for the same
bytes, and next to the same exchange with pacing off (the software floor, measured in this run).

Line-rate bounds:
- supervisory: the command with its CR, plus the reply minus the echo (the hand echoes each
  character while the next arrives, so the echo overlaps the command on a full-duplex line);
- RealTime: control block + feedback block per cycle.

    python tools/bench/barretthand_bench.py [--seconds 2] [--commands 30]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from telehaptic.drivers import barretthand

BITS_PER_BYTE = 10


def start_emulator(model: str, pace: bool) -> tuple[subprocess.Popen, str]:
    # The sim module itself (what `telehaptic sim barretthand` runs), without the whole CLI.
    command = [sys.executable, "-m", "telehaptic.drivers.barretthand.sim_main", "--pty",
               "--model", model, "--object", "tennis_ball", "--strain-noise", "0"]
    if not pace:
        command.append("--no-pace")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    path = process.stdout.readline().strip()
    if not path:
        raise SystemExit(f"emulator did not start (exit code {process.wait()})")
    return process, path


def supervisory_rtt_s(hand: barretthand.BarrettHand, count: int) -> tuple[float, int, int]:
    """Median time of FGET P; returns it with the bytes sent and the reply's size."""
    times = []
    reply_bytes = 0
    for _ in range(count):
        start = time.perf_counter()
        reply = hand.command("FGET P")
        times.append(time.perf_counter() - start)
        reply_bytes = len(b"FGET P\n\r" + reply.lines[0].encode() + b"\n\r=> ")
    return statistics.median(times), len(b"FGET P\r"), reply_bytes


def realtime_rate_hz(hand: barretthand.BarrettHand, config: barretthand.RealTimeConfig,
                     seconds: float) -> tuple[float, int]:
    """Sustained cycles per second of velocity control toward targets (`step_toward`)."""
    targets = [0.6, 0.6, 0.6, 1.0]
    with hand.realtime(config) as loop:
        loop.step_toward(targets)
        cycles = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            loop.step_toward(targets)
            cycles += 1
        elapsed = time.perf_counter() - start
        cycle_bytes = 1 + loop.layout.control_size + loop.layout.feedback_size
    return cycles / elapsed, cycle_bytes


CONFIGS = {
    # absolute positions + strain (the default)
    "default": lambda hand: hand.default_realtime_config(),
    # delta positions + strain
    "compact": lambda hand: hand.compact_realtime_config(),
}


def measure(model: str, pace: bool, bauds: list[int], seconds: float, commands: int):
    process, path = start_emulator(model, pace)
    results = {}
    try:
        with barretthand.connect(path, baud_switch_wait_s=0.1) as hand:
            hand.initialize()
            for baud in bauds:
                if hand.transport.baudrate != baud:
                    hand.change_baud(baud)
                results[baud, "rtt"] = supervisory_rtt_s(hand, commands)
                for name, make_config in CONFIGS.items():
                    results[baud, name] = realtime_rate_hz(hand, make_config(hand), seconds)
                    hand.open_fingers("G")
    finally:
        process.terminate()
        process.wait(timeout=10)
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="RealTime run per case")
    parser.add_argument("--commands", type=int, default=30, help="supervisory commands per case")
    args = parser.parse_args()
    bauds = [9600, 38400]
    paced = {}
    floor = {}
    for model in ("bh8-262", "bh8-280"):
        paced[model] = measure(model, True, bauds, args.seconds, args.commands)
        floor[model] = measure(model, False, [bauds[0]], args.seconds / 2, args.commands)
    print("BarrettHand over a pty, emulator in its own process, charging 10 bits per byte")
    print()
    print("Supervisory round trip, FGET P (median)")
    print(f"{'model':8} {'baud':>6} | {'measured':>9} {'line bound':>10} {'ratio':>6} "
          f"{'unpaced':>8}")
    echo = len("FGET P")
    for model in paced:
        unpaced = floor[model][bauds[0], "rtt"][0]
        for baud in bauds:
            rtt, sent, received = paced[model][baud, "rtt"]
            bound = (sent + received - echo) * BITS_PER_BYTE / baud
            print(f"{model:8} {baud:>6} | {rtt * 1e3:>6.2f} ms {bound * 1e3:>7.2f} ms "
                  f"{rtt / bound:>6.2f} {unpaced * 1e3:>5.2f} ms")
    print()
    print("RealTime velocity control, sustained cycle rate (step_toward, one C block per cycle)")
    print(f"{'model':8} {'baud':>6} {'config':>8} {'bytes':>5} | {'measured':>9} "
          f"{'line bound':>10} {'ratio':>6} {'unpaced':>8}")
    for model in paced:
        for baud in bauds:
            for name in CONFIGS:
                rate, cycle_bytes = paced[model][baud, name]
                unpaced = floor[model][bauds[0], name][0]
                bound = baud / (cycle_bytes * BITS_PER_BYTE)
                print(f"{model:8} {baud:>6} {name:>8} {cycle_bytes:>5} | {rate:>6.1f} Hz "
                      f"{bound:>7.1f} Hz {rate / bound:>6.2f} {unpaced:>5.0f} Hz")
    print()
    print("ratio = measured / line bound (round trip: above 1 is slower; rate: below 1 is "
          "slower). unpaced = the same exchange with the emulator not charging byte time "
          "(the software floor of driver + emulator + pty, same run).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
