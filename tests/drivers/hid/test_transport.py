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
