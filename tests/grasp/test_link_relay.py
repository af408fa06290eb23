"""The impairing UDP relay itself (telehaptic/grasp/relay.py), with plain sockets: validation,
forwarding, foreign sources, seeded loss, duplication, reordering, delay as a lower bound."""

from __future__ import annotations

import socket
import time

import pytest

from telehaptic.grasp.relay import MAX_DELAY_S, Impairment, UdpRelay

LOCAL = "127.0.0.1"


def udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LOCAL, 0))
    s.settimeout(5.0)
    return s


def wait_for(condition, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.002)
    assert condition()


def receive_all(sock: socket.socket, count: int, quiet_s: float = 0.3) -> list[bytes]:
    """Read until `count` datagrams came, or none came for `quiet_s` after the first wait."""
    got: list[bytes] = []
    sock.settimeout(5.0)
    while len(got) < count:
        try:
            got.append(sock.recv(2048))
        except TimeoutError:
            break
        sock.settimeout(quiet_s)
    return got


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"loss": 1.5}, "loss must be a probability"),
        ({"duplicate": -0.1}, "duplicate must be a probability"),
        ({"delay_s": -1.0}, "delay_s must be in"),
        ({"jitter_s": MAX_DELAY_S + 1}, "jitter_s must be in"),
        ({"delay_s": MAX_DELAY_S, "jitter_s": 1.0}, "exceeds"),
    ],
)
def test_impairments_are_validated(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        Impairment(**kwargs)


def test_forwards_both_ways_and_drops_foreign_sources() -> None:
    a, b, stranger = udp(), udp(), udp()
    with UdpRelay(a.getsockname(), b.getsockname()) as relay:
        for i in range(5):
            a.sendto(b"a%d" % i, relay.a_address)
            b.sendto(b"b%d" % i, relay.b_address)
        stranger.sendto(b"intruder", relay.a_address)
        assert receive_all(b, 5) == [b"a%d" % i for i in range(5)]
        assert receive_all(a, 5) == [b"b%d" % i for i in range(5)]
        # B sees the relay's B-facing socket as the one source (what B configures as its peer).
        b.sendto(b"x", relay.b_address)
        _, source = a.recvfrom(100)
        assert source == relay.a_address
        wait_for(lambda: relay.stats()["b_to_a"]["forwarded"] == 6)
        stats = relay.stats()
    assert stats["a_to_b"]["forwarded"] == 5 and stats["b_to_a"]["forwarded"] == 6
    assert stats["a_to_b"]["foreign"] == 1
    for s in (a, b, stranger):
        s.close()


def lost_ordinals(seed: int, loss: float, count: int) -> list[int]:
    a, b = udp(), udp()
    with UdpRelay(a.getsockname(), b.getsockname(), Impairment(loss=loss), seed=seed) as relay:
        for i in range(count):
            a.sendto(i.to_bytes(4, "little"), relay.a_address)
        received = receive_all(b, count)
        stats = relay.stats()["a_to_b"]
    a.close()
    b.close()
    delivered = {int.from_bytes(d, "little") for d in received}
    assert stats["received"] == count
    assert sorted(set(range(count)) - delivered) == stats["lost_ordinals"]
    return stats["lost_ordinals"]


def test_loss_is_seeded_and_recorded_exactly() -> None:
    first = lost_ordinals(seed=5, loss=0.2, count=200)
    assert first == lost_ordinals(seed=5, loss=0.2, count=200)
    assert first != lost_ordinals(seed=6, loss=0.2, count=200)
    assert 15 <= len(first) <= 70


def test_duplication_and_reordering() -> None:
    a, b = udp(), udp()
    impairment = Impairment(duplicate=1.0)
    with UdpRelay(a.getsockname(), b.getsockname(), impairment) as relay:
        for i in range(4):
            a.sendto(bytes([i]), relay.a_address)
        got = receive_all(b, 8)
        assert sorted(got) == sorted([bytes([i]) for i in range(4)] * 2)
        assert relay.stats()["a_to_b"]["duplicated"] == 4
        # Hold every other datagram back: the one sent second arrives first.
        relay.set_impairment("a_to_b", Impairment(reorder=1.0, reorder_extra_s=0.2))
        a.sendto(b"held", relay.a_address)
        wait_for(lambda: relay.stats()["a_to_b"]["reordered"] == 1)
        relay.set_impairment("a_to_b", Impairment())
        a.sendto(b"overtakes", relay.a_address)
        assert receive_all(b, 2) == [b"overtakes", b"held"]
        assert relay.stats()["a_to_b"]["reordered"] == 1
        with pytest.raises(ValueError, match="direction"):
            relay.set_impairment("sideways", Impairment())
    a.close()
    b.close()


def test_delay_is_never_shorter_than_configured() -> None:
    a, b = udp(), udp()
    with UdpRelay(a.getsockname(), b.getsockname(), Impairment(delay_s=0.03, jitter_s=0.01)) as r:
        sent = time.monotonic()
        a.sendto(b"late", r.a_address)
        assert b.recv(100) == b"late"
        assert time.monotonic() - sent >= 0.03  # a lower bound the relay guarantees
    a.close()
    b.close()


def test_queue_is_bounded() -> None:
    a, b = udp(), udp()
    relay = UdpRelay(a.getsockname(), b.getsockname(), Impairment(delay_s=1.0), max_queue=3)
    with relay:
        for i in range(6):
            a.sendto(bytes([i]), relay.a_address)
        wait_for(lambda: relay.stats()["a_to_b"]["received"] == 6)
        stats = relay.stats()
    assert stats["a_to_b"]["overflowed"] == 3
    with pytest.raises(ValueError, match="max_queue"):
        UdpRelay(a.getsockname(), b.getsockname(), max_queue=0)
    a.close()
    b.close()
