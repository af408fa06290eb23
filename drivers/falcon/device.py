"""The Novint Falcon on its tty: firmware, homing, then the C++ 1 kHz loop takes the port.

    falcon = Falcon.open()                       # finds 0403:cb48 on ftdi_sio, or a path
    if not falcon.firmware_loaded():
        falcon.load_firmware("~/nvent_firmware.bin")
    falcon.home(timeout_s=60, on_prompt=print)   # red LED: pull the grip out, push it in
    loop = falcon.start_loop(priority=80)        # the fd goes to C++; Python only watches
    ...
    falcon.close()                               # stops the loop (zero torque) and the port
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from telehaptic.drivers.falcon.discovery import (
    FalconPortInfo,
    check_tty_access,
    find_falcon,
)
from telehaptic.drivers.falcon.errors import FalconError, FalconNotHomedError
from telehaptic.drivers.falcon.firmware import (
    NORMAL_BAUD,
    FirmwareLoadReport,
    load_firmware,
    read_firmware_image,
    switch_to_normal_mode,
)
from telehaptic.drivers.falcon.port import FalconSerialPort

from telehaptic.core import (
    FalconFrameParser,
    FalconKinematics,
    FalconLoop,
    encode_falcon_host_frame,
)

LED_GREEN = 0x02
LED_BLUE = 0x04
LED_RED = 0x08

__all__ = ["LED_BLUE", "LED_GREEN", "LED_RED", "DeviceReport", "Falcon", "HomingReport"]


@dataclass(frozen=True)
class DeviceReport:
    encoder_ticks: tuple[int, int, int]
    buttons: int  # 0x1 plus, 0x2 forward, 0x4 centre, 0x8 minus
    homed_axes: int  # bit i: axis i+1 homed

    @property
    def all_homed(self) -> bool:
        return self.homed_axes == 0x7


@dataclass(frozen=True)
class HomingReport:
    encoder_ticks: tuple[int, int, int]
    position_m: tuple[float, float, float]
    elapsed_s: float
    frames: int


class Falcon:
    def __init__(self, port: FalconSerialPort) -> None:
        self.port = port
        self._parser = FalconFrameParser()
        self._kinematics = FalconKinematics()
        self._loop: Any = None
        self.homed = False
        self.last_report: DeviceReport | None = None

    @classmethod
    def open(
        cls,
        path: str | None = None,
        *,
        serial_number: str | None = None,
        sysfs_root: Path = Path("/sys"),
        dev_root: Path = Path("/dev"),
    ) -> Falcon:
        """Open the Falcon at `path`, or find it (USB 0403:cb48 on ftdi_sio)."""
        info: FalconPortInfo | None = None
        if path is None:
            info = find_falcon(serial_number, sysfs_root, dev_root)
            check_tty_access(info)
            path = info.tty_path
        # A Falcon whose firmware already runs talks at the normal-mode rate.
        return cls(FalconSerialPort(path, NORMAL_BAUD, info))

    # -- frames ------------------------------------------------------------------------------
    def exchange(
        self,
        motor_counts: tuple[int, int, int] = (0, 0, 0),
        *,
        leds: int = 0,
        homing: bool = False,
        timeout_s: float = 0.02,
    ) -> DeviceReport | None:
        """One nVent frame out, its reply back (None if none came within `timeout_s`)."""
        if self._loop is not None and self._loop.running:
            raise FalconError("the C++ loop owns the port; stop it before exchanging frames")
        self.port.write(encode_falcon_host_frame(list(motor_counts), leds, homing))
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            chunk = self.port.read(64, max(remaining, 0.0))
            reports = self._parser.feed(chunk) if chunk else []
            if reports:
                r = reports[-1]
                report = DeviceReport(tuple(r["encoder_ticks"]), r["buttons"], r["homed_axes"])
                self.last_report = report
                return report
            if remaining <= 0:
                return None

    def firmware_loaded(self, tries: int = 3) -> bool:
        """True if the nVent firmware answers frames (a loader stays silent)."""
        switch_to_normal_mode(self.port)  # latency 1 ms, 1456312 baud, purge
        return any(self.exchange(timeout_s=0.05) is not None for _ in range(tries))

    def load_firmware(self, image_path: str | Path, *, attempts: int = 10) -> FirmwareLoadReport:
        """Load the user's firmware file, then switch the port to normal mode."""
        image = read_firmware_image(Path(image_path).expanduser())
        report = load_firmware(self.port, image, attempts=attempts)
        switch_to_normal_mode(self.port)
        self._parser = FalconFrameParser()
        self.homed = False
        return report

    # -- homing ------------------------------------------------------------------------------
    def home(
        self,
        *,
        timeout_s: float = 60.0,
        on_prompt: Callable[[str], None] | None = None,
    ) -> HomingReport:
        """Homing bit on, red LED, zero torque, until all three axes report homed; then green.

        Homing resets the encoder frame, so nothing is pushed until it is done.
        """
        start = time.monotonic()
        frames = 0
        prompted = False
        silent_since = start
        report: DeviceReport | None = None
        while True:
            now = time.monotonic()
            if now - start > timeout_s:
                homed_axes = report.homed_axes if report else 0
                raise FalconNotHomedError(
                    f"Falcon not homed after {timeout_s:.0f} s "
                    f"(homed axes mask {homed_axes:#05b}): "
                    "pull the grip all the way out toward you, then push it straight in",
                    homed_axes=homed_axes,
                )
            got = self.exchange(leds=LED_RED, homing=True, timeout_s=0.05)
            if got is None:
                if now - silent_since > 1.0:
                    raise FalconError(
                        f"{self.port.path}: the Falcon does not answer nVent frames; "
                        "load the firmware first"
                    )
                continue
            silent_since = now
            report = got
            frames += 1
            if report.all_homed:
                break
            if not prompted and on_prompt is not None:
                on_prompt("Falcon LED red: pull the grip all the way out, then push it straight in")
                prompted = True
        # Green: homed. A few frames so the LED change lands before anyone else talks.
        final = report
        for _ in range(3):
            final = self.exchange(leds=LED_GREEN, timeout_s=0.05) or final
        self.homed = True
        position = self._kinematics.forward(list(final.encoder_ticks))
        return HomingReport(
            encoder_ticks=final.encoder_ticks,
            position_m=(float(position[0]), float(position[1]), float(position[2])),
            elapsed_s=time.monotonic() - start,
            frames=frames,
        )

    # -- the loop ----------------------------------------------------------------------------
    def start_loop(self, **loop_options: Any) -> Any:
        """Hand the port to the C++ render loop (a telehaptic.core.FalconLoop) and start it."""
        if not self.homed:
            raise FalconNotHomedError("home the Falcon before starting the loop (Falcon.home())")
        if self._loop is not None and self._loop.running:
            raise FalconError("the loop is already running")
        self._loop = FalconLoop.with_fd(self.port.fileno(), **loop_options)
        self._loop.start()
        return self._loop

    @property
    def loop(self) -> Any:
        return self._loop

    def stop_loop(self) -> None:
        if self._loop is not None:
            self._loop.stop()  # its last frame commands zero torque

    def close(self) -> None:
        self.stop_loop()
        self.port.close()

    def __enter__(self) -> Falcon:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
