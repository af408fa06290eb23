"""`telehaptic sim falcon --pty [--cold]`: serve the emulated Falcon on a pty until signalled.

Warm (default): firmware loaded and homed, answering nVent frames at once.
--cold: a Falcon just plugged in (loader mode, no firmware, not homed).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from telehaptic.drivers.falcon.sim import SimFalconPty


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pty", action="store_true", default=True,
        help="serve on a pseudo-terminal and print its path (the only transport; default)",
    )
    parser.add_argument(
        "--cold", action="store_true",
        help="start as a Falcon just plugged in: firmware loader mode, not homed",
    )
    parser.add_argument(
        "--no-operator", action="store_true",
        help="no simulated operator (by default one performs the homing motion when asked)",
    )


def main(args: argparse.Namespace) -> int:
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        del signum, frame
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with SimFalconPty(cold=args.cold, operator=not args.no_operator) as emulator:
            state = (
                "cold (loader mode, not homed)" if args.cold else "warm (firmware loaded, homed)"
            )
            print(emulator.path, flush=True)
            print(f"emulated Novint Falcon on {emulator.path}, {state}; Ctrl-C to stop",
                  file=sys.stderr, flush=True)
            while not stop.wait(0.2):
                pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="telehaptic sim falcon", description=__doc__)
    add_arguments(_parser)
    sys.exit(main(_parser.parse_args()))
