"""A user-space UDP relay that impairs a link: delay, jitter, loss, duplication, reordering.

It sits between two endpoints A and B (e.g. the Falcon master and the BarrettHand slave)::

    A  <-->  relay.a_address [relay] relay.b_address  <-->  B

A sends to ``relay.a_address`` and B to ``relay.b_address``; each side configures the relay as
its peer. Every datagram from A is forwarded to B from the B-facing socket (so B sees one
stable source) after the A->B impairment, and the other way round. Datagrams from anyone else
are dropped and counted, as the endpoints themselves do.

The relay never looks inside a datagram: it impairs bytes, so it tests the link codec rather
than sharing it. Decisions come from one ``random.Random`` per direction seeded from ``seed``,
so a given sequence of datagrams meets the same fate on every run. Everything is bounded:
delays are capped at ``MAX_DELAY_S``, the queue at ``max_queue`` datagrams (overflow is dropped
and counted), the record of lost datagram ordinals at ``MAX_RECORDED_LOSSES`` entries.
"""

from __future__ import annotations

import heapq
import random
import selectors
import socket
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field

MAX_DELAY_S = 10.0
MAX_RECORDED_LOSSES = 100_000
_MAX_DATAGRAM_BYTES = 65_535
_IDLE_WAIT_S = 0.01  # longest the relay thread sleeps with nothing due (bounds stop() latency)

Address = tuple[str, int]


@dataclass(frozen=True)
class Impairment:
    """What one direction of the relay does to each datagram.

    delay_s:          fixed added delay
    jitter_s:         an extra delay drawn uniformly from [0, jitter_s] per datagram (jitter
                      larger than the send interval reorders by itself)
    loss:             probability that a datagram is dropped
    duplicate:        probability that a datagram is delivered twice (the copy follows at once)
    reorder:          probability that a datagram is held back an extra ``reorder_extra_s`` so
                      that later ones overtake it
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_extra_s: float = 0.005

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"Impairment.{name} must be a probability in [0, 1], got {value}")
        for name in ("delay_s", "jitter_s", "reorder_extra_s"):
            value = getattr(self, name)
            if not 0.0 <= value <= MAX_DELAY_S:
                raise ValueError(f"Impairment.{name} must be in [0, {MAX_DELAY_S}] s, got {value}")
        worst = self.delay_s + self.jitter_s + self.reorder_extra_s
        if worst > MAX_DELAY_S:
            raise ValueError(
                f"Impairment: delay_s + jitter_s + reorder_extra_s = {worst} s exceeds "
                f"the {MAX_DELAY_S} s bound"
            )


@dataclass
class DirectionStats:
    """Counters of one direction (datagrams)."""

    received: int = 0  # from the expected source
    forwarded: int = 0  # sent on, copies included
    lost: int = 0  # dropped by the loss impairment
    duplicated: int = 0  # extra copies made
    reordered: int = 0  # held back to be overtaken
    overflowed: int = 0  # dropped because the queue was full
    foreign: int = 0  # from an unexpected source, dropped
    send_errors: int = 0
    # Ordinals (0-based, in arrival order from the source) of the datagrams the loss dropped.
    lost_ordinals: deque[int] = field(default_factory=lambda: deque(maxlen=MAX_RECORDED_LOSSES))


class _Direction:
    def __init__(self, name: str, impairment: Impairment, seed: int) -> None:
        self.name = name
        self.impairment = impairment
        # A string seed is hashed deterministically by random.Random (unlike hash()).
        self.rng = random.Random(f"{seed}:{name}")
        self.stats = DirectionStats()


class UdpRelay:
    """Relay between ``a_peer`` and ``b_peer`` with per-direction impairments.

    Use as a context manager, or call ``start()`` and ``stop()``. ``b_to_a`` defaults to the
    same impairment as ``a_to_b``.
    """

    def __init__(
        self,
        a_peer: Address,
        b_peer: Address,
        a_to_b: Impairment | None = None,
        b_to_a: Impairment | None = None,
        *,
        seed: int = 0,
        host: str = "127.0.0.1",
        max_queue: int = 10_000,
    ) -> None:
        if max_queue < 1:
            raise ValueError(f"UdpRelay: max_queue must be >= 1, got {max_queue}")
        a_to_b = a_to_b or Impairment()
        self._a_peer = (socket.gethostbyname(a_peer[0]), int(a_peer[1]))
        self._b_peer = (socket.gethostbyname(b_peer[0]), int(b_peer[1]))
        self._max_queue = max_queue
        self._a_socket = self._open(host)
        self._b_socket = self._open(host)
        self._a_to_b = _Direction("a_to_b", a_to_b, seed)
        self._b_to_a = _Direction("b_to_a", b_to_a or a_to_b, seed)
        self._queue: list[tuple[float, int, socket.socket, Address, bytes]] = []
        self._order = 0  # tie-breaker: equal due times leave in arrival order
        self._lock = threading.Lock()  # guards impairments and stats against other threads
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @staticmethod
    def _open(host: str) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, 0))
        sock.setblocking(False)
        return sock

    @property
    def a_address(self) -> Address:
        """Where side A sends (the relay's A-facing socket)."""
        return self._a_socket.getsockname()

    @property
    def b_address(self) -> Address:
        """Where side B sends (the relay's B-facing socket)."""
        return self._b_socket.getsockname()

    def set_impairment(self, direction: str, impairment: Impairment) -> None:
        """Change one direction ('a_to_b', 'b_to_a' or 'both') while running."""
        targets = {"a_to_b": [self._a_to_b], "b_to_a": [self._b_to_a]}
        targets["both"] = [self._a_to_b, self._b_to_a]
        if direction not in targets:
            raise ValueError(f"direction must be 'a_to_b', 'b_to_a' or 'both', got {direction!r}")
        with self._lock:
            for target in targets[direction]:
                target.impairment = impairment

    def stats(self) -> dict[str, dict[str, object]]:
        """A copy of both directions' counters (lost_ordinals as a list)."""
        with self._lock:
            result: dict[str, dict[str, object]] = {}
            for direction in (self._a_to_b, self._b_to_a):
                counters = asdict(direction.stats)
                counters["lost_ordinals"] = list(direction.stats.lost_ordinals)
                result[direction.name] = counters
            result["queued"] = {"datagrams": len(self._queue)}
            return result

    def start(self) -> UdpRelay:
        if self._thread is not None:
            raise RuntimeError("UdpRelay already started")
        self._thread = threading.Thread(target=self._run, name="udp-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the sockets; queued datagrams are discarded."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._a_socket.close()
        self._b_socket.close()
        if self._error is not None:
            raise RuntimeError("UdpRelay thread failed") from self._error

    def __enter__(self) -> UdpRelay:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ---- the relay thread ----

    def _run(self) -> None:
        try:
            with selectors.DefaultSelector() as selector:
                selector.register(self._a_socket, selectors.EVENT_READ, "a")
                selector.register(self._b_socket, selectors.EVENT_READ, "b")
                while not self._stop.is_set():
                    now = time.monotonic()
                    wait = _IDLE_WAIT_S
                    if self._queue:
                        wait = min(wait, max(0.0, self._queue[0][0] - now))
                    for key, _ in selector.select(timeout=wait):
                        if key.data == "a":
                            self._drain(self._a_socket, self._a_peer, self._a_to_b,
                                        self._b_socket, self._b_peer)
                        else:
                            self._drain(self._b_socket, self._b_peer, self._b_to_a,
                                        self._a_socket, self._a_peer)
                    self._release_due(time.monotonic())
        except BaseException as error:  # reported by stop()
            self._error = error

    def _drain(self, source: socket.socket, expected: Address, direction: _Direction,
               out: socket.socket, destination: Address) -> None:
        while True:
            try:
                data, sender = source.recvfrom(_MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable surfacing on Linux: nothing to relay
            arrival = time.monotonic()
            with self._lock:
                stats = direction.stats
                if sender != expected:
                    stats.foreign += 1
                    continue
                ordinal = stats.received
                stats.received += 1
                impairment = direction.impairment
                rng = direction.rng
                # Draw every random number for every datagram, in a fixed order, so that one
                # impairment's decision never shifts another's random stream.
                lose = rng.random() < impairment.loss
                duplicate = rng.random() < impairment.duplicate
                reorder = rng.random() < impairment.reorder
                jitter = rng.uniform(0.0, impairment.jitter_s) if impairment.jitter_s else 0.0
                if lose:
                    stats.lost += 1
                    stats.lost_ordinals.append(ordinal)
                    continue
                due = arrival + impairment.delay_s + jitter
                if reorder:
                    stats.reordered += 1
                    due += impairment.reorder_extra_s
                copies = 2 if duplicate else 1
                if duplicate:
                    stats.duplicated += 1
                for _ in range(copies):
                    if len(self._queue) >= self._max_queue:
                        stats.overflowed += 1
                        continue
                    self._order += 1
                    heapq.heappush(self._queue, (due, self._order, out, destination, data))
            self._release_due(time.monotonic())

    def _release_due(self, now: float) -> None:
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > now:
                    return
                _, _, out, destination, data = heapq.heappop(self._queue)
                direction = self._a_to_b if out is self._b_socket else self._b_to_a
            try:
                out.sendto(data, destination)
                sent = True
            except OSError:
                sent = False
            with self._lock:
                if sent:
                    direction.stats.forwarded += 1
                else:
                    direction.stats.send_errors += 1
