"""The daemon's lifecycle: sessions under a supervisor, systemd notifications, safe states.

A `Service` owns a set of sessions. A session is anything with this small protocol (see
`Session`): `start()`, `stop()`, `safe_state()`, `status() -> dict`, `healthy() -> bool` and a
`name`. The service

- starts every session (each `start()` in a worker thread, so a slow device open never stalls the
  supervisor) and sends systemd READY=1 once every session has come up;
- polls every session each `supervise_period_s`: a fault (an exception from any call, a
  `status()["fault"]` entry such as device or link loss or an overrun storm, or `healthy()` false
  for longer than `unhealthy_fault_s`) makes the supervisor call `safe_state()`, log the fault,
  `stop()` the session and start it again after an exponential backoff, unless the fault says it
  cannot come back;
- sends WATCHDOG=1 at half of $WATCHDOG_USEC only while every running session is healthy and every
  faulted one was brought to its safe state, so a hung loop gets the whole daemon killed and
  restarted by systemd; a session that could not be made safe or stopped ("stuck") makes the
  service stop every other session in order and exit 1 (systemd restarts it);
- sends STATUS= lines when the summary changes, STOPPING=1 on shutdown;
- on SIGINT/SIGTERM (or `request_stop()`): `safe_state()` of every session first, then STOPPING=1,
  then an orderly `stop()` of each;
- writes structured log lines (key=value or JSON) on stdout for journald;
- caches every session's last `status()` so the status socket and the live display never call
  into a session from another thread.

sd_notify is spoken directly: a datagram to the unix socket named by $NOTIFY_SOCKET (a leading
'@' is the abstract namespace). There is no libsystemd dependency.
"""

from __future__ import annotations

import contextlib
import enum
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import IO, Any, Protocol, runtime_checkable

from telehaptic.config import ServiceSettings

__all__ = [
    "Fault",
    "FaultKind",
    "Notifier",
    "Service",
    "Session",
    "SessionFault",
    "SlotState",
    "StructuredLog",
]


# ---------------------------------------------------------------------------------------------
# the session protocol


@runtime_checkable
class Session(Protocol):
    """What the service needs from a session (guidance, grasp master, grasp slave, demo).

    - `name`: unique, stable; it keys status, logs and recordings.
    - `start()`: open the devices and start the loops; return once the devices are up. Raise
      `SessionFault` (or any exception) if they are not. It may be called again after `stop()`.
    - `stop()`: stop the loops, close the devices. Idempotent; leaves devices safe.
    - `safe_state()`: zero forces, stop effects and every motion NOW. Called from the supervisor
      thread at any moment (also while `start()` runs in another thread), possibly several times.
      It must be quick and must not raise merely because a device is gone (a device that is gone
      pushes nothing); it raises only if a present device could not be made safe.
    - `status() -> dict`: a JSON-serialisable snapshot, cheap (it is polled every supervisor
      period). Conventional keys, all optional: `state` (task state), `summary` (one line for
      the live display), `loops` ({name: {rate_hz, period_s, lateness_max_s, overruns, ...}}),
      `devices` ({name: state}), `link` ({rtt_s, loss, ...}), `done` (true once the session's
      task is complete: the supervisor then stops it, it is not restarted), and `fault` (set
      when the session has faulted: {"kind": one of FaultKind's values, "detail": text,
      "recoverable": bool}).
    - `healthy() -> bool`: every loop on time and every device answering, right now.
    """

    name: str

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def safe_state(self) -> None: ...

    def status(self) -> dict[str, Any]: ...

    def healthy(self) -> bool: ...


class FaultKind(str, enum.Enum):
    EXCEPTION = "exception"
    DEVICE_LOST = "device_lost"
    LINK_LOST = "link_lost"
    OVERRUN_STORM = "overrun_storm"
    UNHEALTHY = "unhealthy"  # healthy() false for longer than unhealthy_fault_s
    START_FAILED = "start_failed"
    TIMEOUT = "timeout"  # start() did not return within start_timeout_s


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    detail: str
    recoverable: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "detail": self.detail, "recoverable": self.recoverable}

    @classmethod
    def from_status(cls, entry: Any) -> Fault:
        """A session's `status()["fault"]` (a dict, or a bare string) -> Fault."""
        if isinstance(entry, Mapping):
            try:
                kind = FaultKind(entry.get("kind", "exception"))
            except ValueError:
                kind = FaultKind.EXCEPTION
            return cls(kind, str(entry.get("detail", entry.get("kind", ""))),
                       bool(entry.get("recoverable", True)))
        return cls(FaultKind.EXCEPTION, str(entry))


class SessionFault(Exception):
    """Raised by a session (typically from `start()`) to describe a fault precisely."""

    def __init__(self, kind: FaultKind, detail: str, recoverable: bool = True) -> None:
        super().__init__(detail)
        self.fault = Fault(kind, detail, recoverable)


def _fault_from_exception(exc: BaseException, default: FaultKind) -> Fault:
    if isinstance(exc, SessionFault):
        return exc.fault
    return Fault(default, f"{type(exc).__name__}: {exc}")


# ---------------------------------------------------------------------------------------------
# structured logs


_LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40}
_SYSLOG_PRIORITY = {"debug": 7, "info": 6, "warning": 4, "error": 3}


def _stream_is_journal(stream: IO[str]) -> bool:
    """True when `stream` is the journald stream systemd connected (per $JOURNAL_STREAM)."""
    expected = os.environ.get("JOURNAL_STREAM")
    if not expected:
        return False
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return expected == f"{st.st_dev}:{st.st_ino}"


def _kv_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, separators=(",", ":"), default=str)
    text = str(value)
    if text == "" or any(c in text for c in " \"=\n\t\\"):
        return json.dumps(text)
    return text


class StructuredLog:
    """One event per line: `ts=... level=info event=session_started session=demo` or JSON.

    Under systemd the line gets a `<N>` syslog priority prefix, which journald turns into the
    entry's priority (only when stdout really is the journal stream).
    """

    def __init__(self, stream: IO[str] | None = None, fmt: str = "kv", level: str = "info",
                 priority_prefix: bool | None = None) -> None:
        if fmt not in ("kv", "json"):
            raise ValueError(f"log format must be 'kv' or 'json', got {fmt!r}")
        self.stream = stream if stream is not None else sys.stdout
        self.fmt = fmt
        self.threshold = _LEVELS[level]
        self.priority_prefix = (_stream_is_journal(self.stream) if priority_prefix is None
                                else priority_prefix)
        self._lock = threading.Lock()

    def log(self, level: str, event: str, **fields: Any) -> None:
        if _LEVELS[level] < self.threshold:
            return
        ts = datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        record = {"ts": ts, "level": level, "event": event, **fields}
        if self.fmt == "json":
            line = json.dumps(record, separators=(",", ":"), default=str)
        else:
            line = " ".join(f"{k}={_kv_value(v)}" for k, v in record.items())
        if self.priority_prefix:
            line = f"<{_SYSLOG_PRIORITY[level]}>{line}"
        with self._lock:
            try:
                self.stream.write(line + "\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass  # a closed stdout must not take the supervisor down

    def debug(self, event: str, **fields: Any) -> None:
        self.log("debug", event, **fields)

    def info(self, event: str, **fields: Any) -> None:
        self.log("info", event, **fields)

    def warning(self, event: str, **fields: Any) -> None:
        self.log("warning", event, **fields)

    def error(self, event: str, **fields: Any) -> None:
        self.log("error", event, **fields)


# ---------------------------------------------------------------------------------------------
# sd_notify


class Notifier:
    """sd_notify(3) without libsystemd: datagrams to $NOTIFY_SOCKET.

    Disabled (every call a no-op returning False) when the variable is unset, as outside systemd.
    """

    def __init__(self, address: str | None = None, environ: Mapping[str, str] | None = None):
        env = os.environ if environ is None else environ
        self.address = address if address is not None else env.get("NOTIFY_SOCKET", "")
        self._environ = env
        self._socket: socket.socket | None = None
        self._lock = threading.Lock()
        self.sent: int = 0
        self.errors: int = 0

    @property
    def enabled(self) -> bool:
        return bool(self.address) and self.address[0] in "/@"

    def _target(self) -> str | bytes:
        if self.address.startswith("@"):
            return b"\0" + self.address[1:].encode()  # Linux abstract namespace
        return self.address

    def send(self, *assignments: str) -> bool:
        """Send `READY=1`, `STATUS=...`, ... in one datagram. Never raises."""
        if not self.enabled or not assignments:
            return False
        payload = "\n".join(assignments).encode("utf-8", "replace")
        with self._lock:
            try:
                if self._socket is None:
                    self._socket = socket.socket(
                        socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._socket.sendto(payload, self._target())
            except OSError:
                self.errors += 1
                return False
            self.sent += 1
            return True

    def watchdog_interval_s(self) -> float | None:
        """Half the watchdog timeout systemd asked for (sd_watchdog_enabled), or None."""
        usec = self._environ.get("WATCHDOG_USEC", "")
        pid = self._environ.get("WATCHDOG_PID", "")
        if not usec.isdigit() or int(usec) == 0:
            return None
        if pid and (not pid.isdigit() or int(pid) != os.getpid()):
            return None  # meant for another process (e.g. our parent)
        return int(usec) / 2e6

    def close(self) -> None:
        with self._lock:
            if self._socket is not None:
                self._socket.close()
                self._socket = None


# ---------------------------------------------------------------------------------------------
# the supervisor


class SlotState(str, enum.Enum):
    PENDING = "pending"  # not started yet
    STARTING = "starting"  # start() running in its worker
    RUNNING = "running"
    BACKOFF = "backoff"  # faulted, made safe, stopped; restarts at restart_at
    DONE = "done"  # its task completed; stopped, not restarted
    FAILED = "failed"  # given up: unrecoverable fault or too many failed restarts
    STUCK = "stuck"  # safe_state() raised or stop() hung: safety unconfirmed, watchdog stops
    STOPPED = "stopped"  # after the service shut down


_TERMINAL = {SlotState.DONE, SlotState.FAILED, SlotState.STUCK, SlotState.STOPPED}


@dataclass
class _Slot:
    session: Session
    state: SlotState = SlotState.PENDING
    started_once: bool = False
    attempts: int = 0  # consecutive failed starts/faults since the last healthy stretch
    restarts: int = 0
    restart_at: float = 0.0
    running_since: float = 0.0
    unhealthy_since: float | None = None
    healthy: bool = False
    last_status: dict[str, Any] = field(default_factory=dict)
    faults: list[dict[str, Any]] = field(default_factory=list)
    worker: threading.Thread | None = None
    worker_error: BaseException | None = None
    worker_deadline: float = 0.0
    generation: int = 0

    @property
    def name(self) -> str:
        return self.session.name


def _call_with_timeout(fn: Callable[[], Any], timeout_s: float, name: str) -> BaseException | None:
    """Run fn in a daemon thread; return its exception, TimeoutError if it hangs, else None."""
    box: list[BaseException | None] = [None]

    def target() -> None:
        try:
            fn()
        except BaseException as exc:  # reported to the caller
            box[0] = exc

    thread = threading.Thread(target=target, name=name, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        return TimeoutError(f"{name} did not return within {timeout_s:g} s")
    return box[0]


class Service:
    """Runs sessions under the supervisor until stopped; see the module doc."""

    def __init__(
        self,
        sessions: Iterable[Session],
        settings: ServiceSettings | None = None,
        log: StructuredLog | None = None,
        notifier: Notifier | None = None,
        recorders: Mapping[str, Any] | None = None,
        snapshot_period_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.settings = settings or ServiceSettings()
        self.log = log or StructuredLog(fmt=self.settings.log_format,
                                        level=self.settings.log_level)
        self.notifier = notifier if notifier is not None else Notifier()
        self.recorders = dict(recorders or {})
        self.snapshot_period_s = snapshot_period_s
        self._clock = clock
        self._slots: list[_Slot] = []
        names = set()
        for session in sessions:
            if session.name in names:
                raise ValueError(f"two sessions are named {session.name!r}")
            names.add(session.name)
            self._slots.append(_Slot(session))
        if not self._slots:
            raise ValueError("a service needs at least one session")
        self._stop = threading.Event()
        self._stop_reason = ""
        self._lock = threading.Lock()  # guards slot fields read by snapshot()
        self._ready_sent = False
        self._last_status_line = ""
        self._watchdog_interval_s: float | None = None
        self._watchdog_next = 0.0
        self.watchdog_pings = 0
        self.watchdog_withheld = 0
        self._started_at = 0.0
        self._next_snapshot = 0.0
        self.exit_code = 0

    # ---- public -----------------------------------------------------------------------------

    @property
    def session_names(self) -> list[str]:
        return [slot.name for slot in self._slots]

    def request_stop(self, reason: str = "requested") -> None:
        """Ask the supervisor to shut down (thread- and signal-safe)."""
        if not self._stop.is_set():
            self._stop_reason = reason
        self._stop.set()

    @contextlib.contextmanager
    def signal_handlers(self):
        """SIGINT/SIGTERM -> request_stop (the main loop then makes everything safe)."""
        previous = {}

        def handler(signum: int, _frame: Any) -> None:
            self.request_stop(signal.Signals(signum).name)

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
        try:
            yield
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)

    def run(
        self,
        duration_s: float | None = None,
        observers: Iterable[tuple[float, Callable[[dict[str, Any]], None]]] = (),
    ) -> int:
        """Supervise until stopped, `duration_s` passes, or every session is done or failed.

        `observers` are (period_s, callback(snapshot)) pairs, called from this thread (the live
        display of `telehaptic run`). Returns the exit code: 0 after an orderly stop, 1 if a
        session failed or could not be made safe.
        """
        self._started_at = self._clock()
        deadline = None if duration_s is None else self._started_at + duration_s
        watchdog = self.notifier.watchdog_interval_s() if self.settings.watchdog else None
        self._watchdog_interval_s = watchdog
        self._watchdog_next = self._started_at
        observer_list = [[period, callback, self._started_at + period]
                         for period, callback in observers]
        self.log.info("service_starting", sessions=",".join(self.session_names),
                      watchdog_interval_s=watchdog if watchdog else 0.0)
        try:
            while not self._stop.is_set():
                now = self._clock()
                for slot in self._slots:
                    self._supervise(slot, now)
                self._update_notifications(now)
                self._record_snapshots(now)
                for entry in observer_list:
                    if now >= entry[2]:
                        entry[2] = now + entry[0]
                        self._safely(entry[1], self.snapshot())
                stuck = [slot.name for slot in self._slots if slot.state == SlotState.STUCK]
                if stuck:
                    # Not recoverable in this process: make everything else safe, stop in order
                    # and exit 1, so that systemd restarts us cleanly (better than the watchdog
                    # killing us with the other sessions' devices as they are).
                    self.request_stop(f"session {', '.join(stuck)} could not be made safe "
                                      "or stopped")
                    break
                if all(slot.state in _TERMINAL for slot in self._slots):
                    self.request_stop("all sessions finished")
                    break
                if deadline is not None and now >= deadline:
                    self.request_stop(f"duration {duration_s:g} s elapsed")
                    break
                self._stop.wait(self.settings.supervise_period_s)
        except BaseException as exc:  # the supervisor itself failed: still make things safe
            self.log.error("supervisor_exception", error=f"{type(exc).__name__}: {exc}")
            self._stop_reason = "supervisor exception"
            self.exit_code = 1
            self._shutdown()
            raise
        self._shutdown()
        return self.exit_code

    def snapshot(self) -> dict[str, Any]:
        """Everything `telehaptic status` shows: the service and every session's last status."""
        now = self._clock()
        with self._lock:
            sessions = {}
            for slot in self._slots:
                entry: dict[str, Any] = {
                    "state": slot.state.value,
                    "healthy": slot.healthy,
                    "restarts": slot.restarts,
                    "faults": list(slot.faults[-10:]),
                    "status": slot.last_status,
                }
                if slot.state == SlotState.BACKOFF:
                    entry["restart_in_s"] = max(0.0, slot.restart_at - now)
                if slot.state == SlotState.RUNNING:
                    entry["running_for_s"] = now - slot.running_since
                sessions[slot.name] = entry
            return {
                "service": {
                    "pid": os.getpid(),
                    "uptime_s": now - self._started_at if self._started_at else 0.0,
                    "ready": self._ready_sent,
                    "stopping": self._stop.is_set(),
                    "watchdog_interval_s": self._watchdog_interval_s,
                    "watchdog_pings": self.watchdog_pings,
                    "watchdog_withheld": self.watchdog_withheld,
                },
                "sessions": sessions,
            }

    # ---- supervision ------------------------------------------------------------------------

    def _set_state(self, slot: _Slot, state: SlotState, **fields: Any) -> None:
        with self._lock:
            old = slot.state
            slot.state = state
        if old != state:
            self.log.info("session_state", session=slot.name, old=old.value, new=state.value,
                          **fields)
            self._record_event(slot, "state", old=old.value, new=state.value, **fields)

    def _supervise(self, slot: _Slot, now: float) -> None:
        state = slot.state
        if state in (SlotState.PENDING, SlotState.BACKOFF) and now >= slot.restart_at:
            self._begin_start(slot, now)
        elif state == SlotState.STARTING:
            self._check_start(slot, now)
        elif state == SlotState.RUNNING:
            self._check_running(slot, now)

    def _begin_start(self, slot: _Slot, now: float) -> None:
        slot.generation += 1
        generation = slot.generation
        slot.worker_error = None

        def target() -> None:
            try:
                slot.session.start()
            except BaseException as exc:
                if slot.generation == generation:
                    slot.worker_error = exc

        slot.worker = threading.Thread(target=target, name=f"start-{slot.name}", daemon=True)
        slot.worker_deadline = now + self.settings.start_timeout_s
        if slot.started_once:
            slot.restarts += 1
        self._set_state(slot, SlotState.STARTING, attempt=slot.attempts + 1)
        slot.worker.start()

    def _check_start(self, slot: _Slot, now: float) -> None:
        worker = slot.worker
        if worker is not None and worker.is_alive():
            if now >= slot.worker_deadline:
                self._fault(slot, Fault(FaultKind.TIMEOUT, f"start() did not return within "
                                        f"{self.settings.start_timeout_s:g} s"), now)
            return
        if slot.worker_error is not None:
            self._fault(slot, _fault_from_exception(slot.worker_error, FaultKind.START_FAILED),
                        now)
            return
        slot.started_once = True
        slot.running_since = now
        slot.unhealthy_since = None
        self._set_state(slot, SlotState.RUNNING)
        self._check_running(slot, now)

    def _check_running(self, slot: _Slot, now: float) -> None:
        try:
            status = slot.session.status()
            if not isinstance(status, dict):
                raise TypeError(f"status() returned {type(status).__name__}, not dict")
            healthy = bool(slot.session.healthy())
        except BaseException as exc:
            self._fault(slot, _fault_from_exception(exc, FaultKind.EXCEPTION), now)
            return
        with self._lock:
            slot.last_status = status
            slot.healthy = healthy
        if status.get("fault"):
            self._fault(slot, Fault.from_status(status["fault"]), now)
            return
        if status.get("done"):
            self.log.info("session_done", session=slot.name)
            if self._stop_session(slot):
                self._set_state(slot, SlotState.DONE)
            else:
                self._set_state(slot, SlotState.STUCK, reason="stop() failed to return")
            return
        if healthy:
            slot.unhealthy_since = None
            if (slot.attempts and now - slot.running_since >=
                    self.settings.restart_backoff_reset_s):
                slot.attempts = 0
        else:
            if slot.unhealthy_since is None:
                slot.unhealthy_since = now
                self.log.warning("session_unhealthy", session=slot.name)
            elif now - slot.unhealthy_since >= self.settings.unhealthy_fault_s:
                self._fault(slot, Fault(FaultKind.UNHEALTHY, f"unhealthy for "
                                        f"{now - slot.unhealthy_since:.2f} s"), now)

    def _fault(self, slot: _Slot, fault: Fault, now: float) -> None:
        """Safe state first, then report, stop, and schedule the restart."""
        safe_error = self._safe_state(slot)
        record = {**fault.to_dict(), "at_s": now - self._started_at, "safe": safe_error is None}
        with self._lock:
            slot.faults.append(record)
            slot.healthy = False
        self.log.error("session_fault", session=slot.name, kind=fault.kind.value,
                       detail=fault.detail, recoverable=fault.recoverable,
                       safe=safe_error is None)
        self._record_event(slot, "fault", fault_kind=fault.kind.value, detail=fault.detail,
                           recoverable=fault.recoverable, safe=safe_error is None)
        slot.generation += 1  # a start() still running in the old worker is now ignored
        stop_ok = self._stop_session(slot)
        if safe_error is not None or not stop_ok:
            self._set_state(slot, SlotState.STUCK, reason="safe state not confirmed"
                            if safe_error is not None else "the session could not be stopped")
            return
        slot.attempts += 1
        limit = self.settings.restart_max_attempts
        if not fault.recoverable or (limit and slot.attempts > limit):
            why = "unrecoverable fault" if not fault.recoverable else f"{limit} failed restarts"
            self._set_state(slot, SlotState.FAILED, reason=why)
            return
        delay = min(self.settings.restart_backoff_max_s,
                    self.settings.restart_backoff_initial_s * 2 ** (slot.attempts - 1))
        slot.restart_at = now + delay
        self._set_state(slot, SlotState.BACKOFF, restart_in_s=delay)

    def _safe_state(self, slot: _Slot) -> BaseException | None:
        error = _call_with_timeout(slot.session.safe_state, self.settings.stop_timeout_s,
                                   f"safe_state-{slot.name}")
        if error is not None:
            self.log.error("safe_state_failed", session=slot.name,
                           error=f"{type(error).__name__}: {error}")
        return error

    def _stop_session(self, slot: _Slot) -> bool:
        """stop() with a timeout; False if the session could not be stopped for sure.

        A raise is only logged (devices were already made safe). A hang is fatal for the slot.
        A start() still running in its worker must end once stop() has run (stop is how it is
        aborted); if it then returned after all, whatever it opened is stopped again. A start()
        that outlives stop() is fatal too: it could bring a device up unsupervised.
        """
        worker = slot.worker
        starting = worker is not None and worker.is_alive()
        ok = self._call_stop(slot)
        if worker is not None and starting:
            worker.join(self.settings.stop_timeout_s)
            if worker.is_alive():
                self.log.error("start_hung", session=slot.name,
                               error=f"start() still running {self.settings.stop_timeout_s:g} s "
                               "after stop()")
                return False
            ok = self._call_stop(slot) and ok
        return ok

    def _call_stop(self, slot: _Slot) -> bool:
        error = _call_with_timeout(slot.session.stop, self.settings.stop_timeout_s,
                                   f"stop-{slot.name}")
        if error is None:
            return True
        self.log.error("stop_failed", session=slot.name, error=f"{type(error).__name__}: {error}")
        return not isinstance(error, TimeoutError)

    # ---- systemd ----------------------------------------------------------------------------

    def _status_line(self) -> str:
        parts = []
        for slot in self._slots:
            text = f"{slot.name} {slot.state.value}"
            summary = slot.last_status.get("state") if slot.state == SlotState.RUNNING else None
            if summary:
                text += f" ({summary})"
            if slot.state == SlotState.BACKOFF and slot.faults:
                text += f" after {slot.faults[-1]['kind']}"
            parts.append(text)
        return "; ".join(parts)

    def _all_safe_and_healthy(self) -> bool:
        for slot in self._slots:
            if slot.state == SlotState.STUCK:
                return False
            if slot.state == SlotState.RUNNING and not slot.healthy:
                return False
        return True

    def _update_notifications(self, now: float) -> None:
        if not self._ready_sent and all(
            slot.started_once or slot.state in _TERMINAL for slot in self._slots
        ):
            self._ready_sent = True
            self.notifier.send("READY=1", f"STATUS={self._status_line()}")
            self._last_status_line = self._status_line()
            self.log.info("service_ready")
        line = self._status_line()
        if line != self._last_status_line:
            self._last_status_line = line
            self.notifier.send(f"STATUS={line}")
        interval = self._watchdog_interval_s
        if interval and now >= self._watchdog_next:
            self._watchdog_next = now + interval
            if self._all_safe_and_healthy():
                self.notifier.send("WATCHDOG=1")
                self.watchdog_pings += 1
            else:
                self.watchdog_withheld += 1
                self.log.warning("watchdog_withheld", status=line)

    # ---- shutdown ---------------------------------------------------------------------------

    def _shutdown(self) -> None:
        reason = self._stop_reason or "stopped"
        self.log.info("service_stopping", reason=reason)
        # Safety first: every session, whatever its state, gets its safe state before anything
        # else happens (a BACKOFF session's devices are closed; safe_state is then a no-op).
        unsafe = [slot.name for slot in self._slots
                  if slot.state not in (SlotState.DONE, SlotState.FAILED)
                  and self._safe_state(slot) is not None]
        self.notifier.send("STOPPING=1", f"STATUS=stopping: {reason}")
        for slot in self._slots:
            if slot.state in (SlotState.RUNNING, SlotState.STARTING, SlotState.BACKOFF,
                              SlotState.PENDING, SlotState.STUCK):
                slot.generation += 1
                if not self._stop_session(slot):
                    unsafe.append(slot.name)
        failed = [slot.name for slot in self._slots
                  if slot.state in (SlotState.FAILED, SlotState.STUCK)]
        for slot in self._slots:
            if slot.state not in (SlotState.DONE, SlotState.FAILED, SlotState.STUCK):
                self._set_state(slot, SlotState.STOPPED)
        if unsafe or failed:
            self.exit_code = 1
        self.log.info("service_stopped", exit_code=self.exit_code,
                      failed=",".join(sorted(set(failed + unsafe))))
        self.notifier.close()

    # ---- recording --------------------------------------------------------------------------

    def _record_event(self, slot: _Slot, event_kind: str, **fields: Any) -> None:
        recorder = self.recorders.get(slot.name)
        if recorder is not None:
            self._safely(recorder.event, event_kind, source="supervisor", **fields)

    def _record_snapshots(self, now: float) -> None:
        if not self.recorders or now < self._next_snapshot:
            return
        self._next_snapshot = now + self.snapshot_period_s
        for slot in self._slots:
            recorder = self.recorders.get(slot.name)
            if recorder is not None and slot.state == SlotState.RUNNING:
                self._safely(recorder.status_snapshot, {
                    "state": slot.state.value, "healthy": slot.healthy,
                    "restarts": slot.restarts, "status": slot.last_status,
                })

    def _safely(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        try:
            fn(*args, **kwargs)
        except Exception as exc:
            self.log.warning("callback_failed", callback=getattr(fn, "__qualname__", str(fn)),
                             error=f"{type(exc).__name__}: {exc}")


def backoff_delays(initial_s: float, max_s: float, count: int) -> list[float]:
    """The restart delays the supervisor uses, for docs and tests."""
    return [min(max_s, initial_s * 2 ** i) for i in range(count)]

