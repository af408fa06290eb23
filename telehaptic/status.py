"""The daemon's status socket and `telehaptic status [--json]`.

The running service listens on a local unix stream socket with owner-only permissions (0600; the
peer's uid is checked as well: only the daemon's own user and root get an answer). A client sends
one request line, `status`, and reads back one JSON document (`Service.snapshot()`): every
session's supervisor state, restarts, faults and its own last `status()` (loop timing, device
states, link figures), then the connection closes.

Where the socket lives (first that applies):
1. `[service] status_socket` in the config, or `--socket`;
2. `$RUNTIME_DIRECTORY/status.sock` (systemd's RuntimeDirectory=telehaptic);
3. `/run/telehaptic/status.sock` when that directory is ours to write (root);
4. `$XDG_RUNTIME_DIR/telehaptic/status.sock`, else `/tmp/telehaptic-<uid>/status.sock`
   (a 0700 directory that must belong to us).
The client tries the same places and takes the first socket that exists.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import stat
import struct
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "StatusServer",
    "StatusSocketError",
    "candidate_socket_paths",
    "format_status",
    "query_status",
    "server_socket_path",
    "session_line",
]

SOCKET_NAME = "status.sock"
SYSTEM_DIR = Path("/run/telehaptic")
MAX_REQUEST_BYTES = 256


class StatusSocketError(RuntimeError):
    pass


def _per_user_tmp() -> Path:
    return Path("/tmp") / f"telehaptic-{os.getuid()}"


def _per_user_dir(environ: Mapping[str, str]) -> Path:
    xdg = environ.get("XDG_RUNTIME_DIR")
    if xdg and Path(xdg).is_dir():
        return Path(xdg) / "telehaptic"
    return _per_user_tmp()


def _runtime_directory(environ: Mapping[str, str]) -> Path | None:
    value = environ.get("RUNTIME_DIRECTORY", "")
    first = value.split(":")[0] if value else ""  # systemd lists several dirs with ':'
    return Path(first) if first else None


def server_socket_path(configured: str = "", environ: Mapping[str, str] | None = None) -> Path:
    """Where the daemon binds its status socket (see the module doc)."""
    env = os.environ if environ is None else environ
    if configured:
        return Path(configured)
    runtime = _runtime_directory(env)
    if runtime is not None:
        return runtime / SOCKET_NAME
    if (SYSTEM_DIR.is_dir() and os.access(SYSTEM_DIR, os.W_OK)) or (
        not SYSTEM_DIR.exists() and SYSTEM_DIR.parent.is_dir()
        and os.access(SYSTEM_DIR.parent, os.W_OK)
    ):
        return SYSTEM_DIR / SOCKET_NAME
    return _per_user_dir(env) / SOCKET_NAME


def candidate_socket_paths(configured: str = "",
                           environ: Mapping[str, str] | None = None) -> list[Path]:
    """Where a client looks for the daemon, most specific first."""
    env = os.environ if environ is None else environ
    if configured:
        return [Path(configured)]
    paths = []
    runtime = _runtime_directory(env)
    if runtime is not None:
        paths.append(runtime / SOCKET_NAME)
    paths.append(SYSTEM_DIR / SOCKET_NAME)
    paths.append(_per_user_dir(env) / SOCKET_NAME)
    return list(dict.fromkeys(paths))


def _prepare_directory(directory: Path) -> None:
    """Create the socket's directory (0700) if needed; refuse the per-user /tmp fallback when it
    is not ours or is open to others (anyone can create it first in /tmp and plant things)."""
    if not directory.exists():
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = directory.lstat()
    if not stat.S_ISDIR(st.st_mode):
        raise StatusSocketError(f"{directory} is not a directory")
    if directory == _per_user_tmp() and (st.st_uid != os.getuid() or st.st_mode & 0o077):
        raise StatusSocketError(
            f"{directory} must belong to uid {os.getuid()} with mode 0700 "
            f"(found uid {st.st_uid}, mode {stat.S_IMODE(st.st_mode):04o})"
        )


def _remove_stale(path: Path) -> None:
    """A socket file left by a daemon that died: remove it. A live one or a non-socket: refuse."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise StatusSocketError(f"{path} exists and is not a socket; not touching it")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(1.0)
    try:
        probe.connect(str(path))
    except (ConnectionRefusedError, FileNotFoundError):
        path.unlink(missing_ok=True)
        return
    except OSError as exc:
        raise StatusSocketError(f"{path}: cannot tell whether a daemon is there ({exc})") from exc
    finally:
        probe.close()
    raise StatusSocketError(f"another telehaptic daemon is answering on {path}")


def _peer_uid(conn: socket.socket) -> int | None:
    try:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (OSError, AttributeError):
        return None
    _pid, uid, _gid = struct.unpack("3i", creds)
    return uid


class StatusServer:
    """Answers status requests from `snapshot()` on a 0600 unix socket, in its own thread."""

    def __init__(self, path: str | Path, snapshot: Callable[[], dict[str, Any]]) -> None:
        self.path = Path(path)
        self._snapshot = snapshot
        self._socket: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self.answered = 0
        self.refused = 0

    def start(self) -> StatusServer:
        _prepare_directory(self.path.parent)
        _remove_stale(self.path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old_umask = os.umask(0o177)  # the socket file is born 0600: no window where it is not
        try:
            sock.bind(str(self.path))
        except OSError as exc:
            sock.close()
            raise StatusSocketError(f"cannot bind the status socket {self.path}: {exc}") from exc
        finally:
            os.umask(old_umask)
        os.chmod(self.path, 0o600)
        sock.listen(8)
        sock.settimeout(0.2)  # lets the accept loop see close() promptly
        self._socket = sock
        self._thread = threading.Thread(target=self._serve, name="status-socket", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        assert self._socket is not None
        while not self._closing.is_set():
            try:
                conn, _ = self._socket.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._closing.is_set():
                    return
                continue
            with conn:
                self._answer(conn)

    def _answer(self, conn: socket.socket) -> None:
        conn.settimeout(2.0)
        uid = _peer_uid(conn)
        if uid is not None and uid not in (os.getuid(), 0):
            self.refused += 1
            self._send(conn, {"error": f"uid {uid} may not query this daemon"})
            return
        try:
            request = b""
            while b"\n" not in request and len(request) < MAX_REQUEST_BYTES:
                chunk = conn.recv(MAX_REQUEST_BYTES)
                if not chunk:
                    break
                request += chunk
        except OSError:
            return
        command = request.split(b"\n", 1)[0].strip().decode("ascii", "replace")
        if command != "status":
            self._send(conn, {"error": f"unknown request {command!r}; expected 'status'"})
            return
        try:
            document = self._snapshot()
        except Exception as exc:
            document = {"error": f"snapshot failed: {type(exc).__name__}: {exc}"}
        self._send(conn, document)
        self.answered += 1

    @staticmethod
    def _send(conn: socket.socket, document: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):
            conn.sendall(json.dumps(document, default=str).encode() + b"\n")

    def close(self) -> None:
        self._closing.set()
        if self._socket is not None:
            self._socket.close()
            self._socket = None
        if self._thread is not None:
            self._thread.join(2.0)
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def __enter__(self) -> StatusServer:
        return self.start() if self._socket is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()


def query_status(path: str | Path, timeout_s: float = 5.0) -> dict[str, Any]:
    """Ask the daemon at `path`; raises StatusSocketError when nobody answers sensibly."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout_s)
    try:
        sock.connect(str(path))
        sock.sendall(b"status\n")
        chunks = []
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                break
            chunks.append(chunk)
    except OSError as exc:
        raise StatusSocketError(f"{path}: {exc}") from exc
    finally:
        sock.close()
    try:
        document = json.loads(b"".join(chunks))
    except ValueError as exc:
        raise StatusSocketError(f"{path}: the answer is not JSON ({exc})") from exc
    if not isinstance(document, dict):
        raise StatusSocketError(f"{path}: the answer is not a JSON object")
    if "error" in document and "sessions" not in document:
        raise StatusSocketError(f"{path}: the daemon refused: {document['error']}")
    return document


# ---------------------------------------------------------------------------------------------
# text rendering


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={_fmt(v)}" for k, v in value.items()) + "}"
    return str(value)


def session_line(name: str, entry: Mapping[str, Any]) -> str:
    """One line per session: supervisor state, then the session's own summary or scalars."""
    status = entry.get("status") or {}
    head = f"{name}: {entry.get('state', '?')}"
    if entry.get("state") == "running" and not entry.get("healthy", True):
        head += " (UNHEALTHY)"
    if entry.get("restarts"):
        head += f", {entry['restarts']} restarts"
    if "restart_in_s" in entry:
        head += f", restart in {entry['restart_in_s']:.1f} s"
    summary = status.get("summary")
    if not summary:
        scalars = [f"{k}={_fmt(v)}" for k, v in status.items()
                   if not isinstance(v, (dict, list)) and k not in ("done", "fault")]
        summary = " ".join(scalars)
    if summary:
        head += f" | {summary}"
    faults = entry.get("faults") or []
    if faults and entry.get("state") != "running":
        last = faults[-1]
        head += f" | last fault {last.get('kind')}: {last.get('detail')}"
    return head


def format_status(document: Mapping[str, Any]) -> str:
    service = document.get("service", {})
    watchdog = service.get("watchdog_interval_s")
    lines = [
        f"telehaptic pid {service.get('pid')}, up {service.get('uptime_s', 0.0):.1f} s, "
        f"{'ready' if service.get('ready') else 'not ready'}"
        + (", stopping" if service.get("stopping") else "")
        + (f", watchdog every {watchdog:.2f} s (sent {service.get('watchdog_pings', 0)}, "
           f"withheld {service.get('watchdog_withheld', 0)})" if watchdog else ", no watchdog")
    ]
    for name, entry in document.get("sessions", {}).items():
        lines.append(session_line(name, entry))
        status = entry.get("status") or {}
        for key, value in status.items():
            if isinstance(value, dict):
                if all(isinstance(v, dict) for v in value.values()) and value:
                    for sub, figures in value.items():
                        lines.append(f"    {key}.{sub}: {_fmt(figures)[1:-1]}")
                elif key != "fault":
                    lines.append(f"    {key}: {_fmt(value)[1:-1]}")
        for fault in (entry.get("faults") or [])[-3:]:
            lines.append(f"    fault at {fault.get('at_s', 0.0):.2f} s: {fault.get('kind')}: "
                         f"{fault.get('detail')}" + ("" if fault.get("safe", True)
                                                     else " (SAFE STATE NOT CONFIRMED)"))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# `telehaptic status`


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the raw JSON document")
    parser.add_argument("--socket", metavar="PATH", default="",
                        help="status socket of the daemon (default: see docs/service.md)")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="take the socket path from this config's [service] status_socket")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="give up after S seconds (default 5)")


def main(args: argparse.Namespace) -> int:
    configured = args.socket
    if not configured and args.config:
        from telehaptic.config import ConfigError, load_settings

        try:
            configured = load_settings(args.config).service.status_socket
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            return 1
    tried = []
    for path in candidate_socket_paths(configured):
        if not configured and not path.exists():
            tried.append(f"{path} (absent)")
            continue
        try:
            document = query_status(path, args.timeout)
        except StatusSocketError as exc:
            tried.append(str(exc))
            continue
        if args.json:
            json.dump(document, sys.stdout, indent=2)
            print()
        else:
            print(format_status(document))
        return 0
    print("no telehaptic daemon answered; tried:\n  " + "\n  ".join(tried), file=sys.stderr)
    return 2
