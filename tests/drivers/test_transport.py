import pytest
from telehaptic.drivers.transport import (
    PtyPort,
    SerialTransport,
    TcpListener,
    TcpTransport,
    TransportClosedError,
    open_transport,
    parse_transport_url,
)


def test_parse_urls():
    assert parse_transport_url("/dev/ttyS0").path == "/dev/ttyS0"
    url = parse_transport_url("serial:///dev/ttyUSB0?baud=38400")
    assert (url.scheme, url.path, url.baudrate) == ("serial", "/dev/ttyUSB0", 38400)
    url = parse_transport_url("tcp://127.0.0.1:8101")
    assert (url.scheme, url.host, url.port) == ("tcp", "127.0.0.1", 8101)


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("udp://x:1", "unknown scheme"),
        ("tcp://host", "tcp://HOST:PORT"),
        ("serial:///dev/x?baud=fast", "baud must be an integer"),
        ("serial:///dev/x?baud=0", "baud must be positive"),
    ],
)
def test_bad_urls_name_the_problem(url, message):
    with pytest.raises(ValueError, match=message):
        parse_transport_url(url)


def test_pty_round_trip_and_hangup():
    with PtyPort() as pty:
        transport = open_transport(pty.path, baudrate=9600)
        assert isinstance(transport, SerialTransport)
        assert transport.baudrate == 9600
        transport.write(b"\xfa\xfb\x03")
        assert pty.read(16, 1.0) == b"\xfa\xfb\x03"
        pty.write(b"hello")
        assert transport.read_exactly(5, 1.0) == b"hello"
        with pytest.raises(TimeoutError, match="wanted 1 bytes"):
            transport.read_exactly(1, 0.05)
        transport.close()
        # A closed driver end reads as silence on the emulator side, and the pty can be reopened.
        assert pty.read(16, 0.05) == b""
        with open_transport(f"serial://{pty.path}?baud=38400") as again:
            assert again.baudrate == 38400


def test_missing_serial_port_is_named():
    with pytest.raises(OSError, match="/dev/does-not-exist"):
        open_transport("/dev/does-not-exist")


def test_tcp_round_trip_and_peer_close():
    listener = TcpListener()
    try:
        client = open_transport(listener.url)
        assert isinstance(client, TcpTransport)
        server = listener.accept(1.0)
        assert server is not None
        client.write(b"abc")
        server.setblocking(True)
        assert server.recv(3) == b"abc"
        server.sendall(b"xyz")
        assert client.read_exactly(3, 1.0) == b"xyz"
        server.close()
        with pytest.raises(TransportClosedError, match="peer closed"):
            client.read(16, 1.0)
        client.close()
    finally:
        listener.close()
