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


def realtime_rate_hz(hand: barretthand.BarrettHand, seconds: float) -> tuple[float, int]:
    """Sustained cycles per second of velocity control with position + strain feedback."""
    targets = [0.6, 0.6, 0.6, 1.0]
    with hand.realtime() as loop:
        loop.step_toward(targets)
        cycles = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            loop.step_toward(targets)
            cycles += 1
        elapsed = time.perf_counter() - start
        cycle_bytes = 1 + loop.layout.control_size + loop.layout.feedback_size
    return cycles / elapsed, cycle_bytes


def measure(model: str, pace: bool, bauds: list[int], seconds: float, commands: int):
    process, path = start_emulator(model, pace)
    results = {}
    try:
        with barretthand.connect(path, baud_switch_wait_s=0.1) as hand:
            hand.initialize()
            for baud in bauds:
                if hand.transport.baudrate != baud:
                    hand.change_baud(baud)
                rtt, sent, received = supervisory_rtt_s(hand, commands)
                rate, cycle_bytes = realtime_rate_hz(hand, seconds)
                hand.open_fingers("G")
                results[baud] = (rtt, sent, received, rate, cycle_bytes)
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
    print("BarrettHand over a pty (emulator in its own process)")
    print(f"{'model':8} {'baud':>6} | {'FGET P rtt':>11} {'line bound':>10} {'ratio':>6} "
          f"{'unpaced':>8} | {'RT rate':>9} {'bound':>9} {'ratio':>6} {'unpaced':>9} "
          f"{'bytes/cycle':>11}")
    for model in ("bh8-262", "bh8-280"):
        paced = measure(model, True, bauds, args.seconds, args.commands)
        floor = measure(model, False, [bauds[0]], args.seconds / 2, args.commands)[bauds[0]]
        for baud in bauds:
            rtt, sent, received, rate, cycle_bytes = paced[baud]
            echo = len("FGET P")
            rtt_bound = (sent + received - echo) * BITS_PER_BYTE / baud
            rate_bound = baud / (cycle_bytes * BITS_PER_BYTE)
            print(f"{model:8} {baud:>6} | {rtt * 1e3:>8.2f} ms {rtt_bound * 1e3:>7.2f} ms "
                  f"{rtt / rtt_bound:>6.2f} {floor[0] * 1e3:>5.2f} ms | {rate:>6.1f} Hz "
                  f"{rate_bound:>6.1f} Hz {rate / rate_bound:>6.2f} {floor[3]:>6.0f} Hz "
                  f"{cycle_bytes:>11}")
    print("ratio: measured / line bound (rtt: >= 1 is slower; rate: <= 1 is slower). "
          "unpaced: same exchange with the emulator not charging byte time (software floor).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
