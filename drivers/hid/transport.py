"""HID transports: whole reports in and out, opened from a URL.

HID is report-based: an output report, a feature report set or got, an input report read.
That is why HID devices do not use the byte-stream `drivers.transport`.

URLs:
    hid://045e:001b        the first device with that vendor:product ID (hex), through hidapi
    hid:///dev/hidraw3     a hidraw node (or any hidapi path) directly
    hid+udp://HOST:PORT    an emulator served by `telehaptic sim sidewinder --serve` (udp.py)

Reports always travel with the report ID as their first byte (as hidapi and hidraw want them,
for devices with numbered reports).

`MockHidTransport` connects a driver to an in-process `VirtualHidDevice` (an emulator) with
the same calls, so driver code runs unchanged against hardware or emulator.
"""

from __future__ import annotations

import errno
import math
import os
import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol
from urllib.parse import urlparse

__all__ = [
    "HidClosedError",
    "HidDeviceNotFoundError",
    "HidError",
    "HidPermissionError",
    "HidTransport",
    "HidUrl",
    "HidapiTransport",
    "MockHidTransport",
    "VirtualHidDevice",
    "open_hid",
    "parse_hid_url",
]

UDEV_HINT = (
    "install tools/system/udev/70-telehaptic-sidewinder.rules into /etc/udev/rules.d/, "
    "run `udevadm control --reload && udevadm trigger`, and replug the device"
)


class HidError(OSError):
    """A HID device could not be opened or used; the message names the device."""


class HidDeviceNotFoundError(HidError):
    """No device matches the URL (unplugged, wrong VID:PID or path)."""


class HidPermissionError(HidError):
    """The device exists but its hidraw node is not readable and writable by us."""


class HidClosedError(HidError):
    """The transport was closed or the device went away."""


@dataclass(frozen=True)
class HidUrl:
    vendor_id: int | None = None
    product_id: int | None = None
    path: str | None = None

    def __str__(self) -> str:
        if self.path is not None:
            return f"hid://{self.path}"
        return f"hid://{self.vendor_id:04x}:{self.product_id:04x}"


def parse_hid_url(url: str) -> HidUrl:
    """Parse `hid://VID:PID` (hex) or `hid:///dev/hidrawN`; ValueError names what is wrong."""
    parsed = urlparse(url)
    if parsed.scheme != "hid":
        raise ValueError(f"HID URL {url!r}: expected hid://VID:PID or hid:///dev/hidrawN")
    if parsed.path and not parsed.netloc:
        return HidUrl(path=parsed.path)
    parts = parsed.netloc.split(":")
    if len(parts) != 2 or parsed.path:
        raise ValueError(f"HID URL {url!r}: expected hid://VID:PID with hex IDs, e.g. hid://045e:001b")
    try:
        vendor_id, product_id = int(parts[0], 16), int(parts[1], 16)
    except ValueError:
        raise ValueError(f"HID URL {url!r}: vendor and product IDs must be hex") from None
    if not (0 <= vendor_id <= 0xFFFF and 0 <= product_id <= 0xFFFF):
        raise ValueError(f"HID URL {url!r}: vendor and product IDs must be 16-bit")
    return HidUrl(vendor_id, product_id)


class HidTransport(ABC):
    """A report-level link to one HID device."""

    url: str

    @abstractmethod
    def write_output(self, report: bytes) -> None:
        """Send an output report (ID first) on the interrupt OUT pipe."""

    @abstractmethod
    def send_feature(self, report: bytes) -> None:
        """SET_REPORT(feature) with `report` (ID first)."""

    @abstractmethod
    def get_feature(self, report_id: int, size: int) -> bytes:
        """GET_REPORT(feature) for `report_id`; returns the report, ID first, up to `size` bytes."""

    @abstractmethod
    def read_input(self, timeout_s: float = 0.0) -> bytes | None:
        """One input report (ID first), waiting up to `timeout_s`; None on timeout."""

    def report_descriptor(self) -> bytes | None:
        """The device's report descriptor when the transport can read it, else None."""
        return None

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self) -> HidTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class HidapiTransport(HidTransport):
    """A real device through hidapi (the `hid` module of the `hidapi` package)."""

    def __init__(self, target: HidUrl) -> None:
        import hid  # imported here so emulator-only use needs no native library

        self.url = str(target)
        self._device = hid.device()
        path = target.path
        if path is None:
            matches = hid.enumerate(target.vendor_id, target.product_id)
            if not matches:
                raise HidDeviceNotFoundError(
                    errno.ENODEV,
                    f"{self.url}: no HID device with this vendor:product ID is attached",
                )
            raw_path = matches[0]["path"]
            path = raw_path.decode() if isinstance(raw_path, bytes) else str(raw_path)
        if path.startswith("/dev/") and not os.path.exists(path):
            raise HidDeviceNotFoundError(errno.ENODEV, f"{self.url}: {path} does not exist")
        self.path = path
        if path.startswith("/dev/") and not os.access(path, os.R_OK | os.W_OK):
            raise HidPermissionError(
                errno.EACCES, f"{self.url}: permission denied on {path}; {UDEV_HINT}"
            )
        try:
            self._device.open_path(path.encode())
            # hidapi's read() without a timeout would block otherwise.
            self._device.set_nonblocking(1)
        except OSError as error:
            raise HidError(errno.EIO, f"{self.url}: cannot open {path}: {error}") from error
        self._closed = False
        # hidapi handles are not safe for concurrent calls of the same kind; a reader waiting
        # for input must not hold up writers, so reads have their own lock.
        self._lock = threading.Lock()
        self._read_lock = threading.Lock()

    def _check_open(self) -> None:
        if self._closed:
            raise HidClosedError(errno.EBADF, f"{self.url}: transport is closed")

    def write_output(self, report: bytes) -> None:
        self._check_open()
        try:
            with self._lock:
                written = self._device.write(bytes(report))
        except (OSError, ValueError) as error:
            raise HidClosedError(errno.EIO, f"{self.url}: output report write failed: {error}") \
                from error
        if written < 0:
            raise HidClosedError(errno.EIO, f"{self.url}: output report write failed")

    def send_feature(self, report: bytes) -> None:
        self._check_open()
        try:
            with self._lock:
                written = self._device.send_feature_report(bytes(report))
        except (OSError, ValueError) as error:
            raise HidError(errno.EIO, f"{self.url}: SET_REPORT feature {report[0]} failed: "
                           f"{error}") from error
        if written < 0:
            raise HidError(errno.EIO, f"{self.url}: SET_REPORT feature {report[0]} failed")

    def get_feature(self, report_id: int, size: int) -> bytes:
        self._check_open()
        try:
            with self._lock:
                data = self._device.get_feature_report(report_id, size)
        except (OSError, ValueError) as error:
            raise HidError(errno.EIO, f"{self.url}: GET_REPORT feature {report_id} failed: "
                           f"{error}") from error
        if not data:
            raise HidError(errno.EIO, f"{self.url}: GET_REPORT feature {report_id} failed")
        return bytes(data)

    def read_input(self, timeout_s: float = 0.0) -> bytes | None:
        self._check_open()
        # hidapi takes whole milliseconds; round a short wait up rather than to "no wait".
        timeout_ms = math.ceil(timeout_s * 1000) if timeout_s > 0 else 0
        try:
            with self._read_lock:
                data = self._device.read(64, timeout_ms)
        except (OSError, ValueError) as error:
            raise HidClosedError(errno.EIO, f"{self.url}: read failed: {error}") from error
        return bytes(data) if data else None

    def report_descriptor(self) -> bytes | None:
        getter = getattr(self._device, "get_report_descriptor", None)
        if getter is None:
            return None
        try:
            with self._lock:
                return bytes(getter(4096))
        except (OSError, ValueError):
            return None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._device.close()


class VirtualHidDevice(Protocol):
    """What an in-process emulator offers a `MockHidTransport`."""

    report_descriptor: bytes

    def handle_output(self, report: bytes) -> None: ...

    def handle_set_feature(self, report: bytes) -> None: ...

    def handle_get_feature(self, report_id: int) -> bytes: ...

    def next_input(self, timeout_s: float) -> bytes | None: ...


class MockHidTransport(HidTransport):
    """A transport into an in-process `VirtualHidDevice`; records what was sent."""

    def __init__(self, device: VirtualHidDevice, url: str = "hid://mock") -> None:
        self.device = device
        self.url = url
        self.sent: list[tuple[str, bytes]] = []  # ("output" | "feature", report) in order
        self.record = True
        self._closed = False
        self._unplugged = False

    def unplug(self) -> None:
        """Simulate the device going away: every later call raises HidClosedError."""
        self._unplugged = True

    def _check_open(self) -> None:
        if self._closed:
            raise HidClosedError(errno.EBADF, f"{self.url}: transport is closed")
        if self._unplugged:
            raise HidClosedError(errno.ENODEV, f"{self.url}: device disconnected")

    def write_output(self, report: bytes) -> None:
        self._check_open()
        report = bytes(report)
        if self.record:
            self.sent.append(("output", report))
        self.device.handle_output(report)

    def send_feature(self, report: bytes) -> None:
        self._check_open()
        report = bytes(report)
        if self.record:
            self.sent.append(("feature", report))
        self.device.handle_set_feature(report)

    def get_feature(self, report_id: int, size: int) -> bytes:
        self._check_open()
        return bytes(self.device.handle_get_feature(report_id))[:size]

    def read_input(self, timeout_s: float = 0.0) -> bytes | None:
        self._check_open()
        return self.device.next_input(timeout_s)

    def report_descriptor(self) -> bytes | None:
        return bytes(self.device.report_descriptor)

    def close(self) -> None:
        self._closed = True


def open_hid(url: str) -> HidTransport:
    """Open a transport from `hid://VID:PID`, `hid:///dev/hidrawN` or `hid+udp://HOST:PORT`."""
    if url.startswith("hid+udp:"):
        from .udp import UdpHidTransport, parse_udp_url

        host, port = parse_udp_url(url)
        return UdpHidTransport(host, port)
    return HidapiTransport(parse_hid_url(url))
