"""An ARCOS robot emulator: a Pioneer 3-AT with the Pioneer Arm, served on a pty or TCP.

It plays the robot's side of the link the way the firmware does: SYNC0/1/2 echoes (robot name,
class, subclass), OPEN/CLOSE, SIPs every cycle, CONFIGpac, ENCODERpac, IOpac, the motion
commands with acceleration limits, odometry, battery drain, the 2 s watchdog, stall against the
scene, sonar ray-cast into the scene, and the Pioneer Arm server (power/init state machine, servo
motion one tick per step delay, joint limits, ARMpac and ARMINFOpac). Garbage and packets with
bad checksums are ignored, as firmware does.

Deliberately independent from the driver: this file parses commands and builds server packets
with its own code and never imports `codec.py`, so a codec bug cannot hide behind a matching
emulator bug. Over a pty it also honours the line rate: bytes sent at a baud rate other than the
robot's are garbled, and its own output is paced at the line rate.

Tests read the truth directly: `true_pose()`, `arm_joint_angles_rad()`, `arm_joint_ticks()`.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import math
import queue
import select
import socket
import struct
import termios
import threading
import time
from dataclasses import dataclass

from ..transport import PtyPort, TcpListener
from .params import ROBOT_PARAMS, RobotParams

# Command numbers, spelled out again here on purpose (the emulator shares nothing with codec).
_SYNC0, _SYNC1, _SYNC2 = 0, 1, 2
_PULSE, _OPEN, _CLOSE = 0, 1, 2
_ENABLE, _SETA, _SETV, _SETO, _MOVE, _ROTATE, _SETRV = 4, 5, 6, 7, 8, 9, 10
_VEL, _HEAD, _DHEAD, _CONFIG, _ENCODER, _RVEL, _SETRA = 11, 12, 13, 18, 19, 21, 23
_SONAR, _STOP, _VEL2, _IOREQUEST, _BUMPSTALL, _HOSTBAUD = 28, 29, 32, 40, 44, 50
_E_STOP, _E_STALL = 55, 56
_ARM_INFO, _ARM_STATUS, _ARM_INIT, _ARM_CHECK, _ARM_POWER, _ARM_HOME = 70, 71, 72, 73, 74, 75
_ARM_PARK, _ARM_POS, _ARM_SPEED, _ARM_STOP, _ARM_AUTOPARK, _ARM_GRIPPARK = 76, 77, 78, 79, 80, 81

_BAUD_BY_HOSTBAUD_CODE = {0: 9600, 1: 19200, 2: 38400, 3: 57600, 4: 115200}
_TERMIOS_SPEEDS = {
    getattr(termios, f"B{rate}"): rate
    for rate in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)
    if hasattr(termios, f"B{rate}")
}


# ---------------------------------------------------------------------------------------------
# Wire: the emulator's own packet parser and builder


def _arcos_checksum(body: bytes) -> int:
    # Independent formulation: unpack big-endian words in one go, then fold in an odd tail.
    words = struct.unpack(f">{len(body) // 2}H", body[: len(body) & ~1])
    total = sum(words) % 65536
    if len(body) & 1:
        total = total ^ body[-1]
    return total


def build_server_packet(packet_id: int, payload: bytes) -> bytes:
    body = bytes((packet_id,)) + payload
    return b"\xfa\xfb" + struct.pack(">B", len(body) + 2) + body + struct.pack(
        ">H", _arcos_checksum(body)
    )


@dataclass(frozen=True)
class ReceivedCommand:
    code: int
    argument: int | str | None
    received_at_s: float  # time.monotonic() when the bytes were read


class CommandParser:
    """Frames client commands out of a byte stream; ignores whatever is not a valid packet."""

    def __init__(self) -> None:
        self._pending = b""
        self.bad_checksums = 0
        self.ignored_bytes = 0

    def push(self, chunk: bytes) -> list[tuple[int, bytes]]:
        data = self._pending + chunk
        found: list[tuple[int, bytes]] = []
        i = 0
        n = len(data)
        while i < n:
            if data[i] != 0xFA:
                i += 1
                self.ignored_bytes += 1
                continue
            if i + 1 >= n:
                break
            if data[i + 1] != 0xFB:
                i += 1
                self.ignored_bytes += 1
                continue
            if i + 2 >= n:
                break
            count = data[i + 2]
            if count < 3 or count > 249:
                i += 1
                self.ignored_bytes += 1
                continue
            if i + 3 + count > n:
                break
            body = data[i + 3 : i + 1 + count]
            (sent,) = struct.unpack(">H", data[i + 1 + count : i + 3 + count])
            if _arcos_checksum(body) != sent:
                self.bad_checksums += 1
                i += 1
                continue
            found.append((body[0], body[1:]))
            i += 3 + count
        self._pending = data[i:]
        return found


def decode_argument(payload: bytes) -> int | str | None:
    """None (no argument), an int (0x3B / 0x1B) or a str (0x2B); anything else -> None."""
    if len(payload) >= 3 and payload[0] in (0x3B, 0x1B):
        magnitude = payload[1] + 256 * payload[2]
        return -magnitude if payload[0] == 0x1B else magnitude
    if len(payload) >= 2 and payload[0] == 0x2B:
        size = payload[1]
        return payload[2 : 2 + size].decode("latin-1", "replace")
    return None


# ---------------------------------------------------------------------------------------------
# Scene


@dataclass(frozen=True)
class Box:
    """An axis-aligned obstacle in world metres."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float

    def segments(self) -> list[tuple[float, float, float, float]]:
        a, b, c, d = self.x_min_m, self.y_min_m, self.x_max_m, self.y_max_m
        return [(a, b, c, b), (c, b, c, d), (c, d, a, d), (a, d, a, b)]

    def distance_to(self, x: float, y: float) -> float:
        dx = max(self.x_min_m - x, 0.0, x - self.x_max_m)
        dy = max(self.y_min_m - y, 0.0, y - self.y_max_m)
        return math.hypot(dx, dy)


@dataclass(frozen=True)
class Scene:
    """A rectangular room (walls) with boxes in it; the robot starts at the origin."""

    room_half_size_m: float = 5.0
    boxes: tuple[Box, ...] = ()

    def segments(self) -> list[tuple[float, float, float, float]]:
        h = self.room_half_size_m
        walls = Box(-h, -h, h, h).segments()
        return walls + [s for box in self.boxes for s in box.segments()]

    def clearance_m(self, x: float, y: float) -> float:
        h = self.room_half_size_m
        wall = min(h - x, x + h, h - y, y + h)
        return min([wall] + [box.distance_to(x, y) for box in self.boxes])


def _ray_distance(x, y, heading, segments, max_range):
    dx, dy = math.cos(heading), math.sin(heading)
    best = max_range
    for x1, y1, x2, y2 in segments:
        ex, ey = x2 - x1, y2 - y1
        denom = dx * ey - dy * ex
        if abs(denom) < 1e-12:
            continue
        t = ((x1 - x) * ey - (y1 - y) * ex) / denom
        u = ((x1 - x) * dy - (y1 - y) * dx) / denom
        if 0.0 <= u <= 1.0 and 0.0 <= t < best:
            best = t
    return best


# ---------------------------------------------------------------------------------------------
# Configuration


@dataclass
class EmulatorTiming:
    sip_period_s: float = 0.1
    watchdog_s: float = 2.0
    arm_power_settle_s: float = 2.0
    arm_init_s: float = 0.7
    arm_check_s: float = 0.2


@dataclass(frozen=True)
class JointInfo:
    speed_ms: int  # default step delay
    home: int
    minimum: int
    center: int
    maximum: int
    ticks_per_90: int


# Servo table of the emulated arm. Zero degrees (center) is the arm stretched straight forward;
# home puts the gripper camera looking straight down in front of the robot.
DEFAULT_ARM_JOINTS: tuple[JointInfo, ...] = (
    JointInfo(20, 128, 10, 128, 245, 80),  # 1 base yaw, +-132 deg
    JointInfo(20, 101, 40, 128, 220, 80),  # 2 shoulder, home +30 deg (up)
    JointInfo(20, 181, 40, 128, 220, 80),  # 3 elbow, home -60 deg
    JointInfo(20, 128, 10, 128, 245, 80),  # 4 wrist rotate
    JointInfo(20, 75, 30, 128, 225, 80),  # 5 wrist pitch, home -60 deg
    JointInfo(20, 100, 60, 100, 180, 80),  # 6 gripper, raw ticks
)


@dataclass
class RobotTruth:
    """World pose and motion of the emulated robot, SI units."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0
    v_m_s: float = 0.0
    omega_rad_s: float = 0.0


@dataclass
class EmulatorCounters:
    bad_checksums: int = 0
    ignored_bytes: int = 0
    line_errors: int = 0  # chunks garbled by a baud-rate mismatch
    commands: int = 0
    sips_sent: int = 0
    watchdog_trips: int = 0
    connections: int = 0


# ---------------------------------------------------------------------------------------------
# The arm


class EmulatedArm:
    """Pioneer Arm server state machine; times are time.monotonic() seconds."""

    def __init__(
        self,
        present: bool,
        joints: tuple[JointInfo, ...],
        timing: EmulatorTiming,
        status_layout: str,
        version: str,
    ) -> None:
        self.present = present
        self.joints = joints
        self.timing = timing
        self.status_layout = status_layout  # "aria" or "manual"
        self.version = version
        self.ticks = [float(j.home) for j in joints]
        self.targets = [j.home for j in joints]
        self.step_delay_ms = [j.speed_ms for j in joints]
        self._next_step_at = [0.0] * len(joints)
        self.powered = False
        self.power_ready_at = 0.0
        self.inited = False
        self.init_done_at: float | None = None
        self.good = False
        self.check_done_at: float | None = None
        self.homing = False
        self.park_pending = False
        self.status_mode = 0
        self.autopark_s = 600.0
        self.grippark_s = 0.0
        self.last_command_at = time.monotonic()

    def ready(self, now: float) -> bool:
        return self.powered and now >= self.power_ready_at and self.inited

    def handle(self, code: int, arg: int | str | None, now: float) -> list[bytes]:
        """Apply one arm command; return packets to send."""
        if code == _ARM_INFO:
            return [self.info_packet()]
        if not self.present:
            return []  # no arm server behind the port: only ARM_INFO answers ("No arm")
        self.last_command_at = now
        iarg = arg if isinstance(arg, int) else None
        if code == _ARM_STATUS:
            mode = iarg or 0
            self.status_mode = 2 if mode >= 2 else mode
            if mode == 1:
                self.status_mode = 0
                return [self.status_packet()]
        elif code == _ARM_POWER:
            if iarg:
                if not self.powered:
                    self.powered = True
                    self.power_ready_at = now + self.timing.arm_power_settle_s
            else:
                self.powered = self.inited = self.good = self.homing = False
                self.targets = [round(t) for t in self.ticks]
        elif code == _ARM_INIT:
            if self.powered:
                self.init_done_at = now + self.timing.arm_init_s
        elif code == _ARM_CHECK:
            if self.powered:
                self.check_done_at = now + self.timing.arm_check_s
        elif not self.ready(now):
            return []  # motion commands are ignored until powered, settled and initialised
        elif code == _ARM_HOME:
            self._home(iarg if iarg is not None else 255)
        elif code == _ARM_PARK:
            self._home(255)
            self.park_pending = True
        elif code == _ARM_POS and iarg is not None and iarg >= 0:
            joint, position = iarg >> 8, iarg & 0xFF
            if 1 <= joint <= len(self.joints):
                info = self.joints[joint - 1]
                self.targets[joint - 1] = min(max(position, info.minimum), info.maximum)
        elif code == _ARM_SPEED and iarg is not None and iarg >= 0:
            joint, delay = iarg >> 8, iarg & 0xFF
            if 1 <= joint <= len(self.joints) and 1 <= delay <= 127:
                self.step_delay_ms[joint - 1] = delay
        elif code == _ARM_STOP:
            which = iarg if iarg is not None else 255
            for j in range(len(self.joints)):
                if which > len(self.joints) or which == j + 1:
                    self.targets[j] = round(self.ticks[j])
            self.homing = False
        elif code == _ARM_AUTOPARK and iarg is not None:
            self.autopark_s = float(max(iarg, 0))
        elif code == _ARM_GRIPPARK and iarg is not None:
            self.grippark_s = float(max(iarg, 0))
        return []

    def _home(self, which: int) -> None:
        for j, info in enumerate(self.joints):
            if which > len(self.joints) or which == j + 1:
                self.targets[j] = info.home
        self.homing = True

    def step(self, now: float) -> None:
        if not self.present:
            return
        if self.init_done_at is not None and now >= self.init_done_at:
            self.inited, self.init_done_at = self.powered, None
        if self.check_done_at is not None and now >= self.check_done_at:
            self.good, self.check_done_at = self.powered, None
        if self.powered and self.autopark_s > 0 and now - self.last_command_at > self.autopark_s:
            self.last_command_at = now
            if self.ready(now):
                self._home(255)
                self.park_pending = True
        if not self.ready(now):
            return
        for j in range(len(self.joints)):
            target = self.targets[j]
            if round(self.ticks[j]) == target:
                self._next_step_at[j] = now
                continue
            delay_s = self.step_delay_ms[j] / 1000.0
            # Servo steps one tick per step delay; catch up if the loop ran late.
            while self._next_step_at[j] <= now and round(self.ticks[j]) != target:
                self.ticks[j] += 1.0 if target > self.ticks[j] else -1.0
                self._next_step_at[j] += delay_s
            if self._next_step_at[j] < now - delay_s:
                self._next_step_at[j] = now
        if self.homing and not self.any_moving():
            self.homing = False
            if self.park_pending:
                self.park_pending = False
                self.powered = self.inited = self.good = False

    def any_moving(self) -> bool:
        return any(round(t) != g for t, g in zip(self.ticks, self.targets, strict=True))

    def status_packet(self) -> bytes:
        moving = 0
        for j, (t, g) in enumerate(zip(self.ticks, self.targets, strict=True)):
            if round(t) != g:
                moving |= 1 << j
        state = 0
        now = time.monotonic()
        if self.good:
            state |= 0x01
        if self.inited:
            state |= 0x02
        if self.powered and now >= self.power_ready_at:
            state |= 0x04
        if self.homing:
            state |= 0x08
        pair = (moving, state) if self.status_layout == "aria" else (state, moving)
        positions = bytes(round(t) for t in self.ticks)
        return build_server_packet(0xA0, bytes(pair) + positions)

    def info_packet(self) -> bytes:
        if not self.present:
            return build_server_packet(0xA1, b"No arm\x00")
        payload = self.version.encode("latin-1") + b"\x00" + bytes((len(self.joints),))
        for j in self.joints:
            payload += bytes(
                (j.speed_ms, j.home, j.minimum, j.center, j.maximum, j.ticks_per_90)
            )
        return build_server_packet(0xA1, payload)

    def angles_rad(self) -> list[float]:
        """True joint angles 1..5 in radians, and joint 6 (gripper) in raw ticks."""
        out: list[float] = []
        for j, info in enumerate(self.joints[:5]):
            degrees = (self.ticks[j] - info.center) * 90.0 / info.ticks_per_90
            if j < 3:  # joints 1-3 count ticks the other way
                degrees = -degrees
            out.append(math.radians(degrees))
        return out


# ---------------------------------------------------------------------------------------------
# Links (what the emulator talks through)


class _PtyLink:
    def __init__(self, port: PtyPort) -> None:
        self.port = port
        self.url = port.path
        self._lock = threading.Lock()  # write vs close: never write to a recycled fd number
        self.closed = False

    def line_baud(self) -> int | None:
        try:
            attributes = termios.tcgetattr(self.port.master_fd)
        except (termios.error, OSError):
            return None
        return _TERMIOS_SPEEDS.get(attributes[5])

    def read(self, timeout_s: float) -> bytes | None:
        return self.port.read(4096, timeout_s)

    def write(self, data: bytes) -> None:
        with self._lock:
            if not self.closed:
                self.port.write(data)

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self.port.close()


class _TcpClientLink:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._lock = threading.Lock()
        self.closed = False

    def line_baud(self) -> int | None:
        return None

    def read(self, timeout_s: float) -> bytes | None:
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return b""
        try:
            data = self.sock.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            return None
        return data or None  # None: the client went away

    def write(self, data: bytes) -> None:
        with self._lock:
            if not self.closed:
                self._write_locked(data)

    def _write_locked(self, data: bytes) -> None:
        try:
            self.sock.setblocking(True)
            self.sock.sendall(data)
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                self.sock.setblocking(False)

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self.sock.close()


# ---------------------------------------------------------------------------------------------
# The robot


class Emulator:
    """An ARCOS robot; call `serve_pty()` or `serve_tcp()`, then `close()`.

    All physics and protocol run in one background thread. Methods that read state take the
    lock, so tests may call them at any time.
    """

    def __init__(
        self,
        *,
        robot_name: str = "Emulated",
        robot_class: str = "Pioneer",
        subclass: str = "p3at-sh",
        params: RobotParams | None = None,
        arm: bool = True,
        arm_joints: tuple[JointInfo, ...] = DEFAULT_ARM_JOINTS,
        arm_status_layout: str = "aria",
        arm_version: str = "P2ArmEmu 1.0",
        timing: EmulatorTiming | None = None,
        scene: Scene | None = None,
        serial_baud: int = 9600,
        pace_output: bool = True,
        battery_v: float = 13.0,
        trans_accel_mm_s2: float = 300.0,
        rot_accel_deg_s2: float = 100.0,
        trans_vel_max_mm_s: float = 750.0,
        rot_vel_max_deg_s: float = 100.0,
        sonar_per_cycle: int = 4,
        max_sonar_range_mm: int = 5000,
        ignore_sync: bool = False,
        refuse_close: bool = False,
    ) -> None:
        if arm_status_layout not in ("aria", "manual"):
            raise ValueError(
                f"arm_status_layout must be 'aria' or 'manual', got {arm_status_layout!r}"
            )
        self.robot_name, self.robot_class, self.subclass = robot_name, robot_class, subclass
        self.params = params or ROBOT_PARAMS.get(subclass.lower()) or ROBOT_PARAMS["p3at-sh"]
        self.timing = timing or EmulatorTiming()
        self.scene = scene or Scene()
        self._segments = self.scene.segments()
        self.serial_baud = serial_baud
        self.pace_output = pace_output
        self.ignore_sync = ignore_sync  # play a dead robot (for "no reply to sync" tests)
        self.refuse_close = refuse_close  # play a robot another client keeps open
        self.mute_sips = False  # stop the SIP stream (a link that silently died one way)
        self._injected: list[bytes] = []
        self.arm = EmulatedArm(arm, arm_joints, self.timing, arm_status_layout, arm_version)
        self.counters = EmulatorCounters()
        self.command_log: collections.deque[ReceivedCommand] = collections.deque(maxlen=4096)

        self._lock = threading.RLock()
        self._truth = RobotTruth()
        self._odo_x_mm = self._odo_y_mm = 0.0
        self._odo_theta_rad = 0.0
        self._encoder_left = self._encoder_right = 0.0
        self.battery_v = battery_v
        self.trans_accel_mm_s2 = trans_accel_mm_s2
        self.trans_decel_mm_s2 = trans_accel_mm_s2
        self.rot_accel_deg_s2 = rot_accel_deg_s2
        self.rot_decel_deg_s2 = rot_accel_deg_s2
        self.trans_vel_max_mm_s = trans_vel_max_mm_s
        self.rot_vel_max_deg_s = rot_vel_max_deg_s
        self.sonar_per_cycle = sonar_per_cycle
        self.max_sonar_range_mm = max_sonar_range_mm
        self._reset_protocol()

        self._parser = CommandParser()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._link: _PtyLink | _TcpClientLink | None = None
        self._pty: PtyPort | None = None
        self._listener: TcpListener | None = None
        self._line_free_at = 0.0
        # Output goes through a writer thread, so a paced (slow) line never delays reading
        # commands: a UART receives while it transmits.
        self._outbox: queue.Queue[tuple[_PtyLink | _TcpClientLink, bytes] | None] = queue.Queue()
        self._writer: threading.Thread | None = None
        self.url: str | None = None

    # -- protocol state ---------------------------------------------------------------------

    def _reset_protocol(self) -> None:
        """Back to the power-on state: not synced, not open, motors off, nothing moving."""
        self.sync_step = 0  # next SYNC expected
        self.is_open = False
        self.motors_enabled = False
        self._trans_mode = "vel"  # "vel" | "move" | "wheels"
        self._rot_mode = "vel"  # "vel" | "head"
        self._vel_set_mm_s = 0.0
        self._rvel_set_deg_s = 0.0
        self._move_remaining_mm = 0.0
        self._head_target_rad = self._odo_theta_rad if hasattr(self, "_odo_theta_rad") else 0.0
        self._wheel_set_mm_s = (0.0, 0.0)
        self._v_mm_s = 0.0
        self._w_deg_s = 0.0
        self.watchdog_tripped = False
        self._last_command_at = time.monotonic()
        self._next_sip_at = 0.0
        self.sonar_enabled = True
        self._sonar_next = 0
        self._sonar_ranges_mm = [self.max_sonar_range_mm] * 32
        self.encoder_mode = 0
        self.io_mode = 0
        self.stall_left = self.stall_right = False
        self.bumpstall_mode = 0
        self.e_stall_enabled = False

    # -- serving ----------------------------------------------------------------------------

    def serve_pty(self) -> str:
        """Serve on a new pseudo-terminal in a background thread; return its slave path."""
        self._check_not_serving()
        self._pty = PtyPort()
        self._link = _PtyLink(self._pty)
        self.counters.connections += 1
        self.url = self._pty.path
        self._start()
        return self._pty.path

    def serve_tcp(self, host: str = "127.0.0.1", port: int = 0) -> str:
        """Serve on TCP (one client at a time, like MobileSim); return tcp://host:port."""
        self._check_not_serving()
        self._listener = TcpListener(host, port)
        self.url = self._listener.url
        self._start()
        return self._listener.url

    def _check_not_serving(self) -> None:
        if self._thread is not None:
            raise RuntimeError(f"emulator already serving on {self.url}")

    def _start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="arcos-emulator", daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name="arcos-emulator-tx",
                                        daemon=True)
        self._writer.start()
        self._thread.start()

    def _write_loop(self) -> None:
        while True:
            item = self._outbox.get()
            if item is None:
                return
            link, packet = item
            self._send(link, packet)

    def unplug(self) -> None:
        """Pull the cable: close our end of the pty (or the TCP client) while running."""
        with self._lock:
            if self._link is not None:
                self._link.close()
                self._link = None
            if self._pty is not None:
                self._pty = None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._writer is not None:
            self._outbox.put(None)
            self._writer.join(timeout=5.0)
        with self._lock:
            if self._link is not None:
                self._link.close()
                self._link = None
            if self._listener is not None:
                self._listener.close()
                self._listener = None

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- truth for tests ----------------------------------------------------------------------

    def true_pose(self) -> tuple[float, float, float]:
        """World pose (x_m, y_m, theta_rad) of the robot, not its odometry."""
        with self._lock:
            return (self._truth.x_m, self._truth.y_m, self._truth.theta_rad)

    def true_velocity(self) -> tuple[float, float]:
        with self._lock:
            return (self._v_mm_s / 1000.0, math.radians(self._w_deg_s))

    def arm_joint_angles_rad(self) -> list[float]:
        with self._lock:
            return self.arm.angles_rad()

    def arm_joint_ticks(self) -> list[int]:
        with self._lock:
            return [round(t) for t in self.arm.ticks]

    def is_moving(self) -> bool:
        with self._lock:
            return abs(self._v_mm_s) > 0.5 or abs(self._w_deg_s) > 0.05

    def commands_received(self) -> list[ReceivedCommand]:
        with self._lock:
            return list(self.command_log)

    def inject(self, raw: bytes) -> None:
        """Send these bytes to the client as they are (line noise, corrupted packets)."""
        with self._lock:
            self._injected.append(bytes(raw))

    def set_pose(self, x_m: float, y_m: float, theta_rad: float) -> None:
        """Teleport the robot in the world (odometry is not told, as on a real robot)."""
        with self._lock:
            self._truth.x_m, self._truth.y_m, self._truth.theta_rad = x_m, y_m, theta_rad

    # -- main loop ------------------------------------------------------------------------------

    def _run(self) -> None:
        last = time.monotonic()
        tick_s = min(0.01, self.timing.sip_period_s / 4)
        while not self._stop.is_set():
            link = self._current_link(tick_s)
            if link is None:
                continue
            try:
                data = link.read(tick_s)
            except OSError:
                data = None
            if data and self.pace_output and isinstance(link, _PtyLink):
                # The client's bytes took their line time to arrive, too.
                time.sleep(len(data) * 10 / self.serial_baud)
            now = time.monotonic()
            outgoing: list[bytes] = []
            with self._lock:
                if data is None:
                    self._client_gone()
                elif data:
                    outgoing += self._receive(link, data, now)
                self._physics(now - last, now)
                last = now
                self.arm.step(now)
                outgoing += self._periodic(now)
            for packet in outgoing:
                self._outbox.put((link, packet))

    def _current_link(self, tick_s: float) -> _PtyLink | _TcpClientLink | None:
        with self._lock:
            link = self._link
        if link is not None:
            return link
        if self._listener is not None:
            sock = self._listener.accept(tick_s)
            if sock is None:
                self._idle_step()
                return None
            with self._lock:
                self._link = _TcpClientLink(sock)
                self.counters.connections += 1
                return self._link
        # Unplugged pty: the robot keeps living (its watchdog will stop it).
        time.sleep(tick_s)
        self._idle_step()
        return None

    def _idle_step(self) -> None:
        now = time.monotonic()
        with self._lock:
            self._physics(min(0.05, self.timing.sip_period_s), now)
            self.arm.step(now)

    def _client_gone(self) -> None:
        # A TCP client hung up: like MobileSim, stop the robot and wait for the next one.
        if isinstance(self._link, _TcpClientLink):
            self._link.close()
            self._link = None
            self._reset_protocol()

    def _send(self, link: _PtyLink | _TcpClientLink, packet: bytes) -> None:
        baud = link.line_baud() if isinstance(link, _PtyLink) else None
        if baud is not None and baud != self.serial_baud:
            # The client listens at another rate: it receives framing garbage.
            packet = bytes(b ^ 0x5A for b in packet)
        if self.pace_output and baud is not None:
            # A UART at serial_baud needs 10 bits per byte: the packet's last byte reaches the
            # client only after the line was free and the whole packet went out.
            now = time.monotonic()
            delivered_at = max(now, self._line_free_at) + len(packet) * 10 / self.serial_baud
            time.sleep(max(0.0, delivered_at - now))
            self._line_free_at = delivered_at
        try:
            link.write(packet)
        except OSError as error:
            if error.errno not in (errno.EIO, errno.EBADF):
                raise

    def _receive(self, link, data: bytes, now: float) -> list[bytes]:
        baud = link.line_baud() if isinstance(link, _PtyLink) else None
        if baud is not None and baud != self.serial_baud:
            self.counters.line_errors += 1
            return []  # sent at the wrong rate: nothing but framing errors arrives
        replies: list[bytes] = []
        for code, payload in self._parser.push(data):
            argument = decode_argument(payload)
            self.counters.commands += 1
            self.command_log.append(ReceivedCommand(code, argument, now))
            replies += self._command(code, argument, now)
        self.counters.bad_checksums = self._parser.bad_checksums
        self.counters.ignored_bytes = self._parser.ignored_bytes
        return replies

    # -- commands -------------------------------------------------------------------------------

    def _command(self, code: int, arg: int | str | None, now: float) -> list[bytes]:
        if not self.is_open:
            return self._sync_or_open(code, arg, now)
        self._last_command_at = now
        if self.watchdog_tripped:
            self.watchdog_tripped = False  # commands are back: the firmware resumes
        iarg = arg if isinstance(arg, int) else 0
        if code == _PULSE:
            return []
        if code == _CLOSE:
            if not self.refuse_close:
                self._reset_protocol()
            return []
        if code == _ENABLE:
            self.motors_enabled = bool(iarg)
            if not self.motors_enabled:
                self._halt_setpoints()
        elif code == _SETA:
            if iarg > 0:
                self.trans_accel_mm_s2 = float(iarg)
            elif iarg < 0:
                self.trans_decel_mm_s2 = float(-iarg)
        elif code == _SETV:
            self.trans_vel_max_mm_s = float(min(abs(iarg), self.params.max_velocity_mm_s))
        elif code == _SETO:
            self._odo_x_mm = self._odo_y_mm = 0.0
            self._odo_theta_rad = 0.0
            self._head_target_rad = 0.0
        elif code == _MOVE:
            self._trans_mode = "move"
            self._move_remaining_mm = float(iarg)
        elif code in (_ROTATE, _RVEL):
            self._rot_mode = "vel"
            if self._trans_mode == "wheels":
                self._trans_mode, self._vel_set_mm_s = "vel", 0.0
            self._rvel_set_deg_s = float(iarg)
        elif code == _SETRV:
            self.rot_vel_max_deg_s = float(min(abs(iarg), self.params.max_rot_velocity_deg_s))
        elif code == _VEL:
            if self._trans_mode == "wheels":
                self._rot_mode, self._rvel_set_deg_s = "vel", 0.0
            self._trans_mode = "vel"
            self._vel_set_mm_s = float(iarg)
        elif code == _HEAD:
            self._rot_mode = "head"
            self._head_target_rad = math.radians(iarg)
        elif code == _DHEAD:
            self._rot_mode = "head"
            self._head_target_rad = self._odo_theta_rad + math.radians(iarg)
        elif code == _CONFIG:
            return [self._config_packet()]
        elif code == _ENCODER:
            self.encoder_mode = iarg
            if iarg == 1:
                self.encoder_mode = 0
                return [self._encoder_packet()]
        elif code == _SETRA:
            if iarg > 0:
                self.rot_accel_deg_s2 = float(iarg)
            elif iarg < 0:
                self.rot_decel_deg_s2 = float(-iarg)
        elif code == _SONAR:
            self.sonar_enabled = bool(iarg)
        elif code == _STOP:
            self._halt_setpoints()
        elif code == _VEL2:
            word = iarg & 0xFFFF  # the receiver rebuilds the 16-bit value from sign + magnitude
            left, right = struct.unpack(">bb", struct.pack(">H", word))
            divisor = self.params.vel2_divisor
            self._trans_mode, self._rot_mode = "wheels", "vel"
            self._wheel_set_mm_s = (left * divisor, right * divisor)
        elif code == _IOREQUEST:
            self.io_mode = iarg
            if iarg == 1:
                self.io_mode = 0
                return [self._io_packet()]
        elif code == _BUMPSTALL:
            self.bumpstall_mode = iarg
        elif code == _HOSTBAUD:
            if iarg in _BAUD_BY_HOSTBAUD_CODE:
                self.serial_baud = _BAUD_BY_HOSTBAUD_CODE[iarg]
        elif code == _E_STALL:
            self.e_stall_enabled = bool(iarg)
        elif code == _E_STOP:
            self._halt_setpoints()
            self._v_mm_s = self._w_deg_s = 0.0  # no deceleration ramp
        elif _ARM_INFO <= code <= _ARM_GRIPPARK:
            return self.arm.handle(code, arg, now)
        return []

    def _sync_or_open(self, code: int, arg, now: float) -> list[bytes]:
        if self.ignore_sync:
            return []
        if code == _SYNC0:
            self.sync_step = 1
            return [build_server_packet(0, b"")]
        if code == _OPEN and self.sync_step >= 3:  # after SYNC2, command 1 means OPEN
            self.is_open = True
            self._last_command_at = now
            self._next_sip_at = now
            return []
        if code == _SYNC1 and self.sync_step >= 1:
            self.sync_step = 2
            return [build_server_packet(1, b"")]
        if code == _SYNC2 and self.sync_step >= 2:
            self.sync_step = 3
            names = b"\x00".join(
                s.encode("latin-1") for s in (self.robot_name, self.robot_class, self.subclass)
            )
            return [build_server_packet(2, names + b"\x00")]
        if code in (_SYNC1, _SYNC2):
            self.sync_step = 0  # out of sequence: start again
        return []

    def _halt_setpoints(self) -> None:
        self._trans_mode, self._rot_mode = "vel", "vel"
        self._vel_set_mm_s = self._rvel_set_deg_s = 0.0
        self._wheel_set_mm_s = (0.0, 0.0)
        self._move_remaining_mm = 0.0

    # -- physics --------------------------------------------------------------------------------

    def _physics(self, dt: float, now: float) -> None:
        if dt <= 0:
            return
        dt = min(dt, 0.2)
        if self.is_open and not self.watchdog_tripped and (
            now - self._last_command_at > self.timing.watchdog_s
        ):
            self.watchdog_tripped = True
            self.counters.watchdog_trips += 1
        halted = (not self.is_open) or (not self.motors_enabled) or self.watchdog_tripped
        track_mm = self.params.effective_track_mm
        if halted:
            v_goal, w_goal = 0.0, 0.0
        elif self._trans_mode == "wheels":
            left, right = self._wheel_set_mm_s
            v_goal = (left + right) / 2.0
            w_goal = math.degrees((right - left) / track_mm)
        else:
            if self._trans_mode == "move":
                remaining = self._move_remaining_mm
                speed = min(self.trans_vel_max_mm_s,
                            math.sqrt(2 * self.trans_decel_mm_s2 * abs(remaining)))
                v_goal = math.copysign(speed, remaining) if abs(remaining) > 1.0 else 0.0
            else:
                v_goal = max(-self.trans_vel_max_mm_s,
                             min(self.trans_vel_max_mm_s, self._vel_set_mm_s))
            if self._rot_mode == "head":
                error = math.degrees(_wrap(self._head_target_rad - self._odo_theta_rad))
                speed = min(self.rot_vel_max_deg_s,
                            math.sqrt(2 * self.rot_decel_deg_s2 * abs(error)))
                w_goal = math.copysign(speed, error) if abs(error) > 0.2 else 0.0
            else:
                w_goal = max(-self.rot_vel_max_deg_s,
                             min(self.rot_vel_max_deg_s, self._rvel_set_deg_s))
        self._v_mm_s = _approach(self._v_mm_s, v_goal, self.trans_accel_mm_s2,
                                 self.trans_decel_mm_s2, dt)
        self._w_deg_s = _approach(self._w_deg_s, w_goal, self.rot_accel_deg_s2,
                                  self.rot_decel_deg_s2, dt)
        v_m_s = self._v_mm_s / 1000.0
        w_rad_s = math.radians(self._w_deg_s)
        t = self._truth
        heading = t.theta_rad + w_rad_s * dt / 2
        new_x = t.x_m + v_m_s * dt * math.cos(heading)
        new_y = t.y_m + v_m_s * dt * math.sin(heading)
        body_radius_m = self.params.robot_width_mm / 2000.0
        blocked = (
            abs(v_m_s) > 1e-6
            and self.scene.clearance_m(new_x, new_y) < body_radius_m
            and self.scene.clearance_m(new_x, new_y) <= self.scene.clearance_m(t.x_m, t.y_m)
        )
        left_mm_s = self._v_mm_s - math.radians(self._w_deg_s) * track_mm / 2
        right_mm_s = self._v_mm_s + math.radians(self._w_deg_s) * track_mm / 2
        if blocked:
            # Pushing against something: the wheels stall, nothing moves, odometry stands.
            self.stall_left = abs(left_mm_s) > 1.0
            self.stall_right = abs(right_mm_s) > 1.0
            self._v_mm_s = 0.0
            v_m_s = 0.0
            if self.bumpstall_mode:
                self._halt_setpoints()
        else:
            self.stall_left = self.stall_right = False
            t.x_m, t.y_m = new_x, new_y
        t.theta_rad = _wrap(t.theta_rad + w_rad_s * dt)
        t.v_m_s, t.omega_rad_s = v_m_s, w_rad_s
        # Odometry integrates what the wheels did (perfect encoders).
        odo_heading = self._odo_theta_rad + w_rad_s * dt / 2
        self._odo_x_mm += v_m_s * 1000.0 * dt * math.cos(odo_heading)
        self._odo_y_mm += v_m_s * 1000.0 * dt * math.sin(odo_heading)
        self._odo_theta_rad = _wrap(self._odo_theta_rad + w_rad_s * dt)
        if self._trans_mode == "move" and not halted:
            step = v_m_s * 1000.0 * dt
            remaining = self._move_remaining_mm - step
            if self._move_remaining_mm != 0 and math.copysign(1, remaining) != math.copysign(
                1, self._move_remaining_mm
            ):
                remaining = 0.0
            self._move_remaining_mm = remaining
        ticks_per_mm = 128.0 / 1000.0 * 33.0  # emulated encoder resolution
        if not blocked:
            self._encoder_left += (v_m_s * 1000.0 - w_rad_s * track_mm / 2) * dt * ticks_per_mm
            self._encoder_right += (v_m_s * 1000.0 + w_rad_s * track_mm / 2) * dt * ticks_per_mm
        # Battery: a slow idle drain plus a load term while driving.
        self.battery_v = max(10.0, self.battery_v - dt * (2e-5 + 2e-4 * abs(v_m_s)))

    def _periodic(self, now: float) -> list[bytes]:
        injected, self._injected = self._injected, []
        if not self.is_open or now < self._next_sip_at or self.mute_sips:
            return injected
        self._next_sip_at = max(self._next_sip_at + self.timing.sip_period_s, now)
        if self._outbox.qsize() > 3:
            return injected  # the line is saturated (SIP period too short for the baud rate)
        packets = [*injected, self._sip_packet()]
        self.counters.sips_sent += 1
        if self.encoder_mode == 2:
            packets.append(self._encoder_packet())
        if self.io_mode == 2:
            packets.append(self._io_packet())
        if self.arm.present and self.arm.status_mode == 2:
            packets.append(self.arm.status_packet())
        return packets

    # -- server packets -------------------------------------------------------------------------

    def _fire_sonar(self) -> list[tuple[int, int]]:
        units = self.params.sonar_units
        if not self.sonar_enabled or not units:
            return []
        t = self._truth
        fired = []
        for _ in range(min(self.sonar_per_cycle, len(units))):
            unit = units[self._sonar_next]
            self._sonar_next = (self._sonar_next + 1) % len(units)
            c, s = math.cos(t.theta_rad), math.sin(t.theta_rad)
            sx = t.x_m + (unit.x_mm * c - unit.y_mm * s) / 1000.0
            sy = t.y_m + (unit.x_mm * s + unit.y_mm * c) / 1000.0
            heading = t.theta_rad + math.radians(unit.heading_deg)
            distance_m = _ray_distance(sx, sy, heading, self._segments,
                                       self.max_sonar_range_mm / 1000.0)
            range_units = round(distance_m * 1000.0 / self.params.range_conv)
            fired.append((unit.number, min(range_units, 0xFFFF)))
        return fired

    def _sip_packet(self) -> bytes:
        p = self.params
        x_units = round(self._odo_x_mm / p.dist_conv) & 0xFFFF
        y_units = round(self._odo_y_mm / p.dist_conv) & 0xFFFF
        theta_units = round(self._odo_theta_rad / p.angle_conv_rad) % 4096
        track_mm = p.effective_track_mm
        w_rad = math.radians(self._w_deg_s)
        left = round((self._v_mm_s - w_rad * track_mm / 2) / p.vel_conv)
        right = round((self._v_mm_s + w_rad * track_mm / 2) / p.vel_conv)
        stall = (0x01 if self.stall_left else 0) | (0x100 if self.stall_right else 0)
        flags = 0x01 if self.motors_enabled else 0
        if self.sonar_enabled:
            flags |= 0x02
        if self._rot_mode == "head":
            control = round(self._head_target_rad / p.angle_conv_rad) % 4096
        else:
            control = theta_units
        battery_dv = round(self.battery_v * 10)
        sonar = self._fire_sonar()
        payload = struct.pack(
            "<HHhhhBHhHB",
            x_units, y_units, _clamp16(theta_units), _clamp16(left), _clamp16(right),
            min(battery_dv, 255), stall, _clamp16(control), flags, 0,
        )
        payload += bytes((len(sonar),))
        for number, range_units in sonar:
            payload += struct.pack("<BH", number, range_units)
        payload += struct.pack(
            "<BBBBBHBhHhbB",
            0, 0, 0, 0, 0,  # grip state, anport, analog, digin, digout
            battery_dv, 0,  # BATTERYX10, charge state
            _clamp16(round(self._w_deg_s * 10)), 0, 0,  # ROTVEL, FAULTFLAGS, LATVEL
            -128, min(100, max(0, round((self.battery_v - 11.0) / 2.0 * 100))),  # TEMP, SOC
        )
        packet_id = 0x33 if self.is_moving_unlocked() else 0x32
        return build_server_packet(packet_id, payload)

    def is_moving_unlocked(self) -> bool:
        return abs(self._v_mm_s) > 0.5 or abs(self._w_deg_s) > 0.05

    def _config_packet(self) -> bytes:
        p = self.params

        def text(s: str) -> bytes:
            return s.encode("latin-1") + b"\x00"

        host_code = {v: k for k, v in _BAUD_BY_HOSTBAUD_CODE.items()}.get(self.serial_baud, 0)
        payload = text(self.robot_class) + text(self.subclass) + text("EMU0001") + b"\x01"
        payload += struct.pack(
            "<HHHHH", round(p.max_rot_velocity_deg_s), round(p.max_velocity_mm_s), 300, 1000, 1000
        )
        payload += text(self.robot_name)
        payload += struct.pack(
            "<BBBHHBHHHB",
            round(self.timing.sip_period_s * 1000) & 0xFF, host_code, 0,
            0, 1, 0,  # gripper, front sonar, rear sonar
            110, 16570, round(self.timing.watchdog_s * 1000) & 0xFFFF, 0,
        )
        payload += struct.pack(
            "<16H",
            100, 200, 0, 0,  # stall value, stall count, joy vel, joy rot vel
            round(self.rot_vel_max_deg_s), round(self.trans_vel_max_mm_s),
            round(self.rot_accel_deg_s2), round(self.rot_decel_deg_s2), 40, 20, 0,
            round(self.trans_accel_mm_s2), round(self.trans_decel_mm_s2), 40, 30, 0,
        )
        return build_server_packet(0x20, payload)

    def _encoder_packet(self) -> bytes:
        left = int(self._encoder_left) & 0xFFFFFFFF
        right = int(self._encoder_right) & 0xFFFFFFFF
        return build_server_packet(0x90, struct.pack("<II", left, right))

    def _io_packet(self) -> bytes:
        # 1 digital-in byte, 1 digital-out byte, 2 analog channels (battery-scaled, 10 bits).
        analog = min(1023, round(self.battery_v / 15.0 * 1023))
        payload = bytes((1, 0xFF, 1, 0x00, 2)) + struct.pack("<HH", analog, 0)
        return build_server_packet(0xF0, payload)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _approach(current: float, goal: float, accel: float, decel: float, dt: float) -> float:
    # Speeding up (away from zero) uses accel, slowing down (toward zero) uses decel.
    rate = accel if abs(goal) > abs(current) and goal * current >= 0 else decel
    step = rate * dt
    if abs(goal - current) <= step:
        return goal
    return current + math.copysign(step, goal - current)


def _clamp16(value: int) -> int:
    return max(-32768, min(32767, int(value)))


__all__ = [
    "DEFAULT_ARM_JOINTS",
    "Box",
    "CommandParser",
    "Emulator",
    "EmulatorTiming",
    "JointInfo",
    "ReceivedCommand",
    "Scene",
    "build_server_packet",
    "decode_argument",
]

