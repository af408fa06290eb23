"""`telehaptic calibrate falcon`: firmware, guided homing, then the rest pose and encoders.

Against hardware: `telehaptic calibrate falcon --firmware ~/nvent.bin` (finds the Falcon).
Against the emulator: `telehaptic calibrate falcon --sim` (a cold emulated Falcon on a pty,
with a simulated operator doing the homing motion, and a stand-in image since the emulator
accepts any 8492 bytes), or `--port /dev/pts/N` for one served by `telehaptic sim falcon`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from telehaptic.drivers.falcon.device import Falcon
from telehaptic.drivers.falcon.errors import FalconError, FirmwareFileError
from telehaptic.drivers.falcon.firmware import FIRMWARE_BYTES
from telehaptic.drivers.falcon.sim import SimFalconPty

from telehaptic.core import FalconKinematics

NOMINAL_CENTRE_M = (0.0, 0.0, 0.11)
NOMINAL_CENTRE_TICKS = -516


@dataclass(frozen=True)
class FalconCalibration:
    port: str
    firmware_loaded_now: bool
    firmware_attempts: int
    homing_s: float
    rest_encoder_ticks: tuple[float, float, float]  # mean over the rest samples
    rest_position_m: tuple[float, float, float]  # workspace centre as this device rests
    offset_from_nominal_m: tuple[float, float, float]
    samples: int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", help="the Falcon's tty (default: find USB 0403:cb48)")
    parser.add_argument(
        "--firmware", type=Path, help=f"your nVent firmware image ({FIRMWARE_BYTES} bytes)"
    )
    parser.add_argument("--sim", action="store_true", help="calibrate a cold emulated Falcon")
    parser.add_argument("--timeout-s", type=float, default=60.0, help="homing timeout (default 60)")
    parser.add_argument(
        "--rest-s", type=float, default=0.5, help="rest sampling time (default 0.5)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--config", metavar="FILE",
        help="write the port and firmware that worked into [grasp.master] of this config "
        "(not with --sim: its pty and stand-in image are gone afterwards)",
    )


def calibrate(
    falcon: Falcon,
    firmware: Path | None,
    *,
    timeout_s: float,
    rest_s: float = 0.5,
    settle_timeout_s: float = 10.0,
    say: Callable[[str], object] = print,
) -> FalconCalibration:
    loaded_now = False
    attempts = 0
    if not falcon.firmware_loaded():
        if firmware is None:
            raise FirmwareFileError(
                "the Falcon has no firmware loaded (it forgets it at power-off): pass "
                f"--firmware PATH to your copy of Novint's nVent image ({FIRMWARE_BYTES} bytes)"
            )
        say(f"loading firmware {firmware} ...")
        report = falcon.load_firmware(firmware)
        loaded_now, attempts = True, report.attempts
        say(f"firmware loaded ({report.bytes_loaded} bytes, attempt {report.attempts})")
    else:
        say("firmware already running")
    homing = falcon.home(timeout_s=timeout_s, on_prompt=say)
    say(f"homed in {homing.elapsed_s:.1f} s: LED green")
    say("leave the grip at rest ...")
    kinematics = FalconKinematics()
    # The rest pose counts once the last `window` frames agree within 2 ticks on every axis.
    window = 100
    recent: list[tuple[int, int, int]] = []
    end = time.monotonic() + max(rest_s, 0.1) + settle_timeout_s
    while True:
        if time.monotonic() > end:
            raise FalconError(
                f"{falcon.port.path}: the grip did not come to rest within "
                f"{settle_timeout_s:.0f} s (let go of it, or hold it still)"
            )
        report = falcon.exchange(leds=0x02, timeout_s=0.05)
        if report is None:
            continue
        recent = [*recent[-(window - 1):], report.encoder_ticks]
        if len(recent) == window and all(
            max(r[i] for r in recent) - min(r[i] for r in recent) <= 2 for i in range(3)
        ):
            break
    samples = len(recent)
    ticks_sum = [float(sum(r[i] for r in recent)) for i in range(3)]
    mean_ticks = tuple(t / samples for t in ticks_sum)
    position = kinematics.forward([round(t) for t in mean_ticks])
    rest = (float(position[0]), float(position[1]), float(position[2]))
    return FalconCalibration(
        port=falcon.port.path,
        firmware_loaded_now=loaded_now,
        firmware_attempts=attempts,
        homing_s=homing.elapsed_s,
        rest_encoder_ticks=mean_ticks,  # type: ignore[arg-type]
        rest_position_m=rest,
        offset_from_nominal_m=tuple(r - n for r, n in zip(rest, NOMINAL_CENTRE_M, strict=True)),  # type: ignore[arg-type]
        samples=samples,
    )


def main(args: argparse.Namespace) -> int:
    say = (lambda text: print(text, file=sys.stderr)) if args.json else print
    emulator = SimFalconPty(cold=True) if args.sim else None
    firmware: Path | None = args.firmware
    stand_in = None
    try:
        if emulator is not None and firmware is None:
            stand_in = tempfile.NamedTemporaryFile(prefix="falcon-stand-in-", suffix=".bin")  # noqa: SIM115
            stand_in.write(bytes(i * 31 % 256 for i in range(FIRMWARE_BYTES)))
            stand_in.flush()
            firmware = Path(stand_in.name)
            say("emulator: using a stand-in firmware image (the emulator accepts any 8492 bytes)")
        port = emulator.path if emulator is not None else args.port
        with Falcon.open(port) as falcon:
            result = calibrate(
                falcon, firmware, timeout_s=args.timeout_s, rest_s=args.rest_s, say=say
            )
    except FalconError as error:
        print(f"telehaptic calibrate falcon: {error}", file=sys.stderr)
        return 1
    finally:
        if stand_in is not None:
            stand_in.close()
        if emulator is not None:
            emulator.close()
    if args.config:
        if emulator is not None:
            say("--sim: nothing written to the config (the emulator's pty and stand-in image "
                "do not outlive this command)")
        else:
            from telehaptic.config import update_config_file

            values = {"falcon_url": result.port}
            if firmware is not None:
                values["firmware_path"] = str(Path(firmware).resolve())
            update_config_file(args.config, "grasp.master", values)
            say(f"{args.config}: [grasp.master] {', '.join(values)} written")
    if args.json:
        print(json.dumps(asdict(result)))
    else:
        x, y, z = result.rest_position_m
        dx, dy, dz = result.offset_from_nominal_m
        t1, t2, t3 = result.rest_encoder_ticks
        print(f"rest encoders: {t1:.1f} {t2:.1f} {t3:.1f} ticks "
              f"(nominal about {NOMINAL_CENTRE_TICKS})")
        print(f"workspace centre: ({x * 1000:.1f}, {y * 1000:.1f}, {z * 1000:.1f}) mm; "
              f"offset from nominal ({dx * 1000:+.1f}, {dy * 1000:+.1f}, {dz * 1000:+.1f}) mm")
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="telehaptic calibrate falcon", description=__doc__)
    add_arguments(_parser)
    sys.exit(main(_parser.parse_args()))
