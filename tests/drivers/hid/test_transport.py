"""HID transports: URL parsing, the hidapi transport's error paths, the mock transport."""

import pytest
from telehaptic.drivers.hid import transport as hid_transport
from telehaptic.drivers.hid.transport import (
    HidClosedError,
    HidDeviceNotFoundError,
    HidPermissionError,
    HidUrl,
    MockHidTransport,
    open_hid,
    parse_hid_url,
)


def test_parse_hid_urls():
    assert parse_hid_url("hid://045e:001b") == HidUrl(0x045E, 0x001B)
    assert parse_hid_url("hid://045E:001B") == HidUrl(0x045E, 0x001B)
    assert parse_hid_url("hid:///dev/hidraw3") == HidUrl(path="/dev/hidraw3")
    assert str(HidUrl(0x045E, 0x001B)) == "hid://045e:001b"


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("usb://045e:001b", "expected hid://VID:PID"),
        ("hid://045e", "expected hid://VID:PID with hex IDs"),
        ("hid://xyz:001b", "must be hex"),
        ("hid://12345:1", "must be 16-bit"),
    ],
)
def test_bad_hid_urls_name_the_problem(url, message):
    with pytest.raises(ValueError, match=message):
        parse_hid_url(url)


def test_absent_device_is_reported(monkeypatch):
    import hid

    monkeypatch.setattr(hid, "enumerate", lambda vid=0, pid=0: [])
    with pytest.raises(HidDeviceNotFoundError, match="no HID device with this vendor:product ID"):
        open_hid("hid://045e:001b")
    with pytest.raises(HidDeviceNotFoundError, match="/dev/hidraw99 does not exist"):
        open_hid("hid:///dev/hidraw99")


def test_permission_denied_points_to_the_udev_rule(monkeypatch, tmp_path):
    node = tmp_path / "hidraw0"
    node.write_bytes(b"")
    monkeypatch.setattr(hid_transport.os, "access", lambda path, mode: False)
    # A /dev/ path is what triggers the access check; fake one that "exists".
    monkeypatch.setattr(hid_transport.os.path, "exists", lambda path: True)
    with pytest.raises(HidPermissionError, match=r"70-telehaptic-sidewinder\.rules"):
        open_hid("hid:///dev/hidraw0")


class _Recorder:
    report_descriptor = b"\x05\x01"

    def __init__(self):
        self.outputs, self.features, self.queue = [], [], [b"\x01\x02"]

    def handle_output(self, report):
        self.outputs.append(report)

    def handle_set_feature(self, report):
        self.features.append(report)

    def handle_get_feature(self, report_id):
        return bytes([report_id, 9, 9, 9])

    def next_input(self, timeout_s):
        return self.queue.pop(0) if self.queue else None


def test_mock_transport_routes_and_records():
    device = _Recorder()
    transport = MockHidTransport(device)
    transport.write_output(b"\x0c\x04")
    transport.send_feature(b"\x01\x08\x00\x00")
    assert transport.get_feature(2, 3) == b"\x02\x09\x09"  # trimmed to the asked size
    assert transport.read_input(0.0) == b"\x01\x02"
    assert transport.read_input(0.0) is None
    assert transport.report_descriptor() == b"\x05\x01"
    assert device.outputs == [b"\x0c\x04"] and device.features == [b"\x01\x08\x00\x00"]
    assert transport.sent == [("output", b"\x0c\x04"), ("feature", b"\x01\x08\x00\x00")]


def test_mock_transport_unplug_and_close():
    transport = MockHidTransport(_Recorder())
    transport.unplug()
    with pytest.raises(HidClosedError, match="device disconnected"):
        transport.write_output(b"\x0c\x04")
    transport = MockHidTransport(_Recorder())
    with transport:
        pass
    with pytest.raises(HidClosedError, match="transport is closed"):
        transport.read_input(0.0)


class _FakeHidapiDevice:
    """Stands in for hidapi's `hid.device`, backed by the SideWinder emulator."""

    def __init__(self, emulator):
        self.emulator = emulator
        self.calls = []
        self.fail_writes = False

    def open_path(self, path):
        self.calls.append(("open_path", path))

    def set_nonblocking(self, flag):
        self.calls.append(("set_nonblocking", flag))

    def write(self, data):
        if self.fail_writes:
            return -1
        self.emulator.handle_output(bytes(data))
        return len(data)

    def send_feature_report(self, data):
        self.emulator.handle_set_feature(bytes(data))
        return len(data)

    def get_feature_report(self, report_id, max_length):
        if report_id == 99:
            raise OSError("read error")
        return list(self.emulator.handle_get_feature(report_id)[:max_length])

    def read(self, max_length, timeout_ms=0):
        self.calls.append(("read", timeout_ms))
        report = self.emulator.next_input(0.0)
        return list(report) if report else []

    def get_report_descriptor(self, max_length=4096):
        return list(self.emulator.report_descriptor)

    def close(self):
        self.calls.append(("close",))


@pytest.fixture
def fake_hidapi(monkeypatch):
    import sys
    import types

    from telehaptic.drivers.sidewinder import SidewinderEmulator

    emulator = SidewinderEmulator()
    device = _FakeHidapiDevice(emulator)
    module = types.SimpleNamespace(
        enumerate=lambda vid=0, pid=0: [{"path": b"/dev/hidraw7"}] if (vid, pid) == (
            0x045E, 0x001B) else [],
        device=lambda: device,
    )
    monkeypatch.setitem(sys.modules, "hid", module)
    monkeypatch.setattr(hid_transport.os.path, "exists", lambda path: True)
    monkeypatch.setattr(hid_transport.os, "access", lambda path, mode: True)
    return emulator, device


def test_hidapi_transport_drives_the_joystick(fake_hidapi):
    from telehaptic.drivers import sidewinder

    emulator, device = fake_hidapi
    with sidewinder.open("hid://045e:001b") as joystick:
        assert joystick.transport.path == "/dev/hidraw7"
        assert ("open_path", b"/dev/hidraw7") in device.calls
        assert ("set_nonblocking", 1) in device.calls
        joystick.set_spring_walls(sidewinder.Condition(2000, 9000, 9000, 10000, 10000, 100),
                                  sidewinder.Condition())
        assert emulator.playing == [joystick.wall.block_index]
        emulator.step(0.01)
        assert joystick.read_state(timeout_s=0.0004).x == pytest.approx(
            emulator.position[0], abs=2 / 511)
        assert ("read", 0) in device.calls
        joystick.transport.read_input(0.0004)
        assert device.calls[-1] == ("read", 1)  # a short wait rounds up to 1 ms, not 0
        with pytest.raises(hid_transport.HidError, match="GET_REPORT feature 99 failed"):
            joystick.transport.get_feature(99, 5)
        device.fail_writes = True
        with pytest.raises(HidClosedError, match="output report write failed"):
            joystick.set_spring_wall(0, sidewinder.Condition())
        device.fail_writes = False
    assert emulator.effects == {} and device.calls[-1] == ("close",)
