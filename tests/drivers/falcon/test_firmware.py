"""Firmware loading: the user's file, the loader dialogue over a pty against the cold
emulator, the retries, and each failure's message."""

from __future__ import annotations

from pathlib import Path

import pytest
from telehaptic.drivers.falcon import (
    Falcon,
    FirmwareEchoMismatchError,
    FirmwareFileError,
    FirmwareLoadError,
    SimFalconPty,
    load_firmware,
    read_firmware_image,
)
from telehaptic.drivers.falcon.firmware import FIRMWARE_BYTES

IMAGE = bytes((i * 37 + 11) % 256 for i in range(FIRMWARE_BYTES))


@pytest.fixture
def image_file(tmp_path: Path) -> Path:
    path = tmp_path / "nvent.bin"
    path.write_bytes(IMAGE)
    return path


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FirmwareFileError, match=r"not found.*8492 bytes"):
        read_firmware_image(tmp_path / "nope.bin")


def test_wrong_size_file(tmp_path: Path) -> None:
    path = tmp_path / "short.bin"
    path.write_bytes(b"\x00" * 100)
    with pytest.raises(FirmwareFileError, match=r"is 100 bytes; the nVent firmware is 8492"):
        read_firmware_image(path)
    with pytest.raises(FirmwareFileError, match=r"directory"):
        read_firmware_image(tmp_path)


def test_load_over_a_pty_then_frames_flow(image_file: Path) -> None:
    with SimFalconPty(cold=True, operator=False) as emulator, Falcon.open(emulator.path) as falcon:
        assert not falcon.firmware_loaded()
        report = falcon.load_firmware(image_file)
        assert report.attempts == 1 and report.bytes_loaded == FIRMWARE_BYTES
        state = emulator.sim.state()
        assert state["mode"] == "running"
        assert state["firmware_checksum"] == report.checksum == sum(IMAGE) & 0xFFFFFFFF
        assert falcon.firmware_loaded()
        assert falcon.port.baudrate == 1456312
        assert not falcon.port.modem_lines_supported  # a pty: DTR/RTS skipped, noted


def test_flaky_hellos_are_retried(image_file: Path) -> None:
    with SimFalconPty(cold=True, operator=False, ignore_hellos=5) as emulator, \
            Falcon.open(emulator.path) as falcon:
        report = falcon.load_firmware(image_file)
        assert report.attempts == 1 and report.hello_tries == 6


def test_an_echo_mismatch_retries_the_whole_sequence(image_file: Path) -> None:
    with SimFalconPty(cold=True, operator=False, corrupt_echo_at=1000) as emulator, \
            Falcon.open(emulator.path) as falcon:
        report = falcon.load_firmware(image_file)
        # The corrupted echo costs exactly one attempt; a loaded machine can cost another (a
        # host stalled over 50 ms mid-image restarts the emulated loader, as a real one does).
        assert report.attempts >= 2
        assert "echo mismatch at image byte 1000" in report.failures[0]
        assert all("image byte 1000" not in failure for failure in report.failures[1:])
        assert emulator.sim.state()["firmware_loads"] == 1


def test_a_loader_that_never_answers(image_file: Path) -> None:
    # A warm Falcon runs nVent, not the loader: hellos go unanswered.
    with SimFalconPty(cold=False, operator=False) as emulator, \
            Falcon.open(emulator.path) as falcon, \
            pytest.raises(FirmwareLoadError, match=r"failed 2 times.*did not answer 3 hellos"):
        load_firmware(falcon.port, IMAGE, attempts=2, hello_tries=3, reply_timeout_s=0.02,
                      retry_pause_s=0.0)


class AlwaysCorruptingLoader:
    """A port whose loader answers but mangles the third byte of every block echo."""

    def __init__(self) -> None:
        self.pending = b""
        self.writes = 0

    def purge(self) -> None:
        self.pending = b""

    def set_baudrate(self, baudrate: int) -> None: ...
    def set_dtr(self, level: bool) -> bool: return True
    def set_rts(self, level: bool) -> bool: return True
    def set_latency_timer(self, milliseconds: int) -> bool: return True

    def write(self, data: bytes) -> None:
        self.writes += 1
        if data == bytes([0x0A, 0x43, 0x0D]):
            self.pending = bytes([0x0A, 0x44, 0x2C, 0x0D])
        elif data == b"\x41":
            self.pending = b"\x41"
        else:
            self.pending = data[:2] + bytes([data[2] ^ 0x01]) + data[3:]

    def read_up_to(self, size: int, timeout_s: float) -> bytes:
        out, self.pending = self.pending[:size], self.pending[size:]
        return out


def test_echo_mismatch_on_every_attempt_names_the_byte() -> None:
    port = AlwaysCorruptingLoader()
    with pytest.raises(FirmwareEchoMismatchError, match=r"failed 3 times.*image byte 2") as caught:
        load_firmware(port, IMAGE, attempts=3, retry_pause_s=0.0)
    assert caught.value.offset == 2
    with pytest.raises(FirmwareFileError, match=r"8492"):
        load_firmware(port, IMAGE[:-1])
